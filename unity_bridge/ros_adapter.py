"""The rospy side of the bridge: a RosGraph (protocol/graph.py) on rospy, rosgraph and roslib.

The only bridge module that imports rospy. Call ``rospy.init_node`` before constructing it.
"""
import collections
import concurrent.futures
import io
import logging
import select
import threading
import time
import warnings

import roslib.message
import rosgraph
import rospy
import rospy.msg

from .protocol.graph import RosGraph

log = logging.getLogger("unity_bridge")


class _Replay(rospy.SubscribeListener):
    """A new publisher's first ``window_s``: what it publishes is kept (serialized, the newest ``maxlen``)
    and written to each ROS subscriber that connects within the window before anything newer, so that
    what a client publishes right after it advertises is not lost while subscribers connect.

    rospy adds a subscriber's connection to the publisher first and tells the listeners (``peer_subscribe``)
    after, so a plain publish in between would reach the new subscriber before the replay. So in the window
    every message is written only to the connections that have been caught up (``caught_up``); a connection
    is caught up by ``peer_subscribe`` (through ``_Publisher._peer_connected``, which holds the publisher's
    write turn, so no write runs beside it). After the window the publisher writes through rospy as usual.
    Everything here runs under rospy's per-topic lock (``publock``), as rospy's own publish does."""

    def __init__(self, pub, window_s, maxlen, on_peer):
        self._impl = pub.impl
        self._t0 = time.monotonic()
        self._until = self._t0 + window_s
        self._on_peer = on_peer
        self.history = collections.deque(maxlen=maxlen)
        self.open = True
        self._caught_up = set()
        self._impl.add_subscriber_listener(self)
        with self._impl.publock:  # connected before the listener was in place: they need no replay
            self._caught_up.update(self._impl.connections)

    def peer_subscribe(self, topic_name, topic_publish, peer_publish):
        if self.open:
            self._on_peer()

    def expired(self):
        return time.monotonic() >= self._until

    def close(self):
        self.open = False
        lock = self._impl.publock
        if lock is None:  # rospy has closed the topic already (unregistered)
            return
        with lock:
            self.history.clear()
            self._caught_up.clear()

    def write(self, msg):
        """Publish ``msg`` to the caught-up subscribers and keep it for the ones still to come."""
        impl = self._impl
        with impl.publock:
            impl.seq += 1
            b = io.BytesIO()
            rospy.msg.serialize_message(b, impl.seq, msg)
            data = b.getvalue()
            self.history.append(data)
            if impl.is_latch:
                impl.latch = msg
            self._send(data, [c for c in impl.connections if c in self._caught_up])

    def catch_up(self):
        """Write the history to every connection not caught up yet. For a latched topic the newest message
        is left to rospy, which sends its latch to each new subscriber right after this."""
        impl = self._impl
        with impl.publock:
            if not self.open:
                return 0
            live = impl.connections
            self._caught_up.intersection_update(live)
            history = list(self.history)
            if impl.is_latch and history:
                history.pop()
            n = 0
            for c in live:
                if c not in self._caught_up:
                    self._caught_up.add(c)
                    for data in history:
                        if not self._send(data, [c]):
                            break
                    n += 1
            if n:
                log.debug("%s: %d message(s) replayed to %d new subscriber(s), %.0f ms after the advertise",
                          impl.resolved_name, len(history), n, (time.monotonic() - self._t0) * 1e3)
            return n

    def _send(self, data, conns):
        """rospy's write of one serialized message (``_PublisherImpl.publish``) to ``conns``; a connection
        that fails is closed (rospy then drops it). False if one failed."""
        impl, ok = self._impl, True
        for c in conns:
            try:
                if not rospy.is_shutdown():
                    c.write_data(data)
                    impl.message_data_sent += len(data)
            except Exception:
                ok = False
                try:
                    c.close()
                except Exception:
                    pass
        return ok


class _Publisher:
    """A rospy publisher with our own bounded queue and writer thread.

    rospy's own queued publisher (queue_size=N) calls time.sleep(0) on every publish to yield the GIL,
    which cost ~0.1 ms per message on the bridge's event loop (measured: half of the loop's time under
    load). Here the rospy publisher is synchronous (queue_size=None) and:
    - when nothing is queued and every subscriber socket has room (select says writable), the message is
      written at once by the caller (no thread hand-off: the lowest latency);
    - otherwise it goes into a deque (bounded, newest wins) that this topic's writer thread drains, so a
      ROS subscriber that stops reading blocks only that thread, never the event loop.

    For its first ``replay_window_s`` it also replays its messages to subscribers that connect (_Replay);
    then ``_write`` is rebound to the plain rospy publish, so later messages cost what they did without it."""

    def __init__(self, topic, msg_class, latch, queue_size, replay_window_s=0.0):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SyntaxWarning)  # "explicit queue_size": we queue ourselves
            self.pub = rospy.Publisher(topic, msg_class, latch=latch, queue_size=None)
        self.queue = collections.deque(maxlen=max(1, queue_size))
        self.dropped = 0
        self._cv = threading.Condition()
        self._busy = False   # a write is in progress (inline or by the thread): keeps the order
        self._closed = False
        self._replay = None
        if replay_window_s > 0:
            self._write = self._write_in_window
            self._replay = _Replay(self.pub, replay_window_s, max(1, queue_size), self._peer_connected)
        self._thread = threading.Thread(target=self._run, name=f"pub{topic}", daemon=True)
        self._thread.start()

    def _writable(self):
        socks = []
        for c in self.pub.impl.connections:
            sock = getattr(c, "socket", None)
            if sock is None:
                return False
            socks.append(sock)
        if not socks:
            return True
        try:
            return len(select.select([], socks, [], 0)[1]) == len(socks)
        except (OSError, ValueError):
            return False

    def publish(self, msg):
        with self._cv:
            if self.queue or self._busy or self._closed or not self._writable():
                if len(self.queue) == self.queue.maxlen:
                    self.dropped += 1
                self.queue.append(msg)
                self._cv.notify()
                return
            self._busy = True
        try:
            self._write(msg)
        finally:
            with self._cv:
                self._busy = False
                if self.queue:
                    self._cv.notify()

    def _write(self, m):
        try:
            self.pub.publish(m)
        except Exception as e:  # a closed connection, a serialization error: log, keep going
            rospy.logwarn_throttle(5.0, f"unity_bridge: publishing on {self.pub.resolved_name}: {e}")

    def _write_in_window(self, m):
        r = self._replay
        if r.open and not r.expired():
            try:
                r.write(m)
            except Exception as e:
                rospy.logwarn_throttle(5.0, f"unity_bridge: publishing on {self.pub.resolved_name}: {e}")
            return
        self._end_window()
        self._write(m)

    def _end_window(self):
        """The window is over: drop the history; from now on every write is rospy's plain publish."""
        self._replay.close()
        self.__dict__.pop("_write", None)  # the class's _write again (the instance's one was the window's)

    def _peer_connected(self):
        """A subscriber connected (rospy's connection thread): take the write turn (publishes meanwhile
        queue for the writer thread, so the event loop never waits for a replay), catch it up, give the
        turn back."""
        with self._cv:
            while self._busy and not self._closed:
                self._cv.wait(0.005)  # a poll: the turn's holders notify the writer thread, not us
            if self._closed:
                return
            self._busy = True
        try:
            if self._replay.expired():
                self._end_window()
            else:
                self._replay.catch_up()
        except Exception:
            log.exception("replaying the first messages of %s", self.pub.resolved_name)
        finally:
            with self._cv:
                self._busy = False
                if self.queue:
                    self._cv.notify()

    def _run(self):
        while True:
            with self._cv:
                while (not self.queue or self._busy) and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                batch = list(self.queue)
                self.queue.clear()
                self._busy = True
            try:
                for m in batch:
                    self._write(m)
            finally:
                with self._cv:
                    self._busy = False

    def unregister(self):
        with self._cv:
            self._closed = True
            self._cv.notify()
        if self._replay is not None:
            self._replay.close()
        self.pub.unregister()


def _cached_class(cache, load, kind, type_name):
    """The genpy class of ``type_name`` from cache, else loaded by ``load`` (roslib's getter) and cached.
    LookupError naming the type when it is unknown or its package is not built/sourced."""
    cls = cache.get(type_name)
    if cls is None:
        try:
            cls = load(type_name)
        except (ValueError, ImportError, AttributeError):
            cls = None
        if cls is None:
            raise LookupError(f"unknown {kind} type {type_name} (is its package built and sourced?)")
        cache[type_name] = cls
    return cls


class RospyGraph(RosGraph):
    def __init__(self, call_threads=16, replay_window_s=1.0):
        self._replay_window_s = replay_window_s   # _Publisher / _Replay
        self._local = threading.local()  # xmlrpc's ServerProxy is not thread-safe ("Request-sent" errors)
        self._msg_classes = {}
        self._srv_classes = {}
        self._service_types = {}   # (service, provider uri) -> type; one node serves many services on one uri
        self._lock = threading.Lock()
        # ServiceProxy has no call timeout: calls run here and the caller waits at most timeout_s.
        self._calls = concurrent.futures.ThreadPoolExecutor(call_threads, thread_name_prefix="bridge-call")

    @property
    def _master(self):
        m = getattr(self._local, "master", None)
        if m is None:
            m = self._local.master = rosgraph.Master(rospy.get_name())
        return m

    # ----------------------------------------------------------------- types
    def message_class(self, type_name):
        return _cached_class(self._msg_classes, roslib.message.get_message_class, "message", type_name)

    def service_class(self, type_name):
        return _cached_class(self._srv_classes, roslib.message.get_service_class, "service", type_name)

    def now(self):
        return rospy.get_rostime()

    # ----------------------------------------------------------------- master
    def topic_type(self, topic):
        for name, type_name in self._master.getTopicTypes():
            if name == topic:
                return type_name
        return None

    def service_type(self, service):
        try:
            uri = self._master.lookupService(service)
        except rosgraph.MasterError:
            return None
        t = self._service_types.get((service, uri))
        if t is None:
            import rosservice  # probes the provider's connection header for its type
            try:
                t = rosservice.get_service_type(service)
            except rosservice.ROSServiceIOException:
                t = None
            if t:
                with self._lock:
                    self._service_types[(service, uri)] = t
        return t

    def topics(self):
        return [tuple(x) for x in self._master.getTopicTypes()]

    def system_state(self):
        return self._master.getSystemState()

    def services(self):
        return [name for name, _ in self._master.getSystemState()[2]]

    def nodes(self):
        nodes = set()
        for group in self._master.getSystemState():
            for _, ns in group:
                nodes.update(ns)
        return sorted(nodes)

    # ----------------------------------------------------------------- topics
    def advertise(self, topic, msg_class, latch, queue_size):
        return _Publisher(topic, msg_class, latch, queue_size, self._replay_window_s)

    def subscribe(self, topic, msg_class, callback):
        def on_msg(msg):
            hdr = getattr(msg, "_connection_header", None) or {}
            callback(msg, hdr.get("latching") == "1")
        # tcp_nodelay: small messages go out at once (Nagle would add up to 40 ms to a ping-pong).
        # queue_size: rospy drops all but the newest N of one socket read; our per-client lanes do the
        # bounding, so this only has to exceed a burst (a 64 KiB read holds ~1000 small messages).
        return rospy.Subscriber(topic, msg_class, on_msg, queue_size=2000, tcp_nodelay=True)

    # ----------------------------------------------------------------- services
    def call_service(self, service, srv_class, request, timeout_s):
        proxy = rospy.ServiceProxy(service, srv_class)
        fut = self._calls.submit(proxy.call, request)
        try:
            return fut.result(timeout=timeout_s)
        except concurrent.futures.TimeoutError:
            raise TimeoutError(f"service {service} did not answer within {timeout_s:g} s") from None
        except rospy.ServiceException as e:
            raise RuntimeError(f"service {service} failed: {e}") from None
        finally:
            if fut.done():
                proxy.close()

    def advertise_service(self, service, srv_class, handler):
        def failed(e, exc_type, exc_value, tb):
            # The handler's failure is the caller's error text; rospy's default also logs a traceback for
            # what is an expected outcome here (the client left, did not answer, answered false).
            rospy.logwarn("unity_bridge: %s failed for its ROS caller: %s", service, e)
        return rospy.Service(service, srv_class, handler, error_handler=failed)

    # ----------------------------------------------------------------- params
    def get_param(self, name):
        return rospy.get_param(name)

    def set_param(self, name, value):
        rospy.set_param(name, value)

    def has_param(self, name):
        return rospy.has_param(name)

    def delete_param(self, name):
        rospy.delete_param(name)

    def param_names(self):
        return rospy.get_param_names()


class ClientCountPublisher:
    """/client_count (std_msgs/Int32, latched), as rosbridge publishes it."""

    def __init__(self, topic):
        from std_msgs.msg import Int32
        self._msg = Int32
        self._pub = rospy.Publisher(topic, Int32, queue_size=10, latch=True) if topic else None

    def __call__(self, n):
        if self._pub is not None:
            self._pub.publish(self._msg(n))
