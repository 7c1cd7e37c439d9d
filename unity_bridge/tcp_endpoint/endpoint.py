"""ROS-TCP-Connector system commands and per-connection state, on a RosGraph (protocol/graph.py). No
sockets, no rospy, no event loop: the server (server.py) feeds frames in and drains each connection's
Outbox; blocking work runs on the injected ``spawn``.

``Endpoint`` holds what connections share: one ROS subscriber and one publisher per topic, the services
Unity provides. ``Connection`` is one Unity instance: its own send queue, its own service ids, its
registrations, all removed when it leaves (ROS callers waiting for it fail at once).

Frames of one connection are handled in arrival order. A message on a registered topic and a service
payload are handled inline (on the event loop); registrations, removals and the topic list may block on the
master, so they and every frame behind them go to the connection's serial worker. A ROS service call Unity
makes runs on its own worker, so a slow service never holds up the connection's other frames.
"""
import io
import itertools
import logging
import threading

from ..protocol.clients import ClientRegistry, begin_close
from ..protocol.names import GlobList, resolve_name, ros1_type
from ..protocol.serial import SerialQueue
from . import frames

log = logging.getLogger("unity_bridge")

VERSION = "v0.7.0"  # the connector accepts any v0.7.x endpoint
HANDSHAKE = {"version": VERSION, "metadata": '{"protocol": "ROS1"}'}  # metadata is itself JSON text


def serialize(msg):
    buf = io.BytesIO()
    msg.serialize(buf)
    return buf.getvalue()


def deserialize(cls, payload, what):
    """``payload`` as a ``cls`` message; ValueError naming ``what`` when it does not parse."""
    try:
        return cls().deserialize(payload)
    except Exception as e:  # genpy raises DeserializationError, struct.error, UnicodeDecodeError, ...
        raise ValueError(f"{what}: {len(payload)} bytes are not a serialized {cls._type} "
                         f"({type(e).__name__}: {e})") from None


class CommandError(Exception):
    """A system command or message that cannot be done: its text goes to Unity as ``__error``."""


class _Sub:
    """One ROS subscriber shared by every connection subscribed to ``topic``."""

    def __init__(self, topic, type_name, cls):
        self.topic, self.type, self.cls = topic, type_name, cls
        self.handle = None
        self.conns = {}      # connection id -> Connection
        self.latched = None  # payload of the last latched message, for connections that subscribe later

    def on_message(self, msg, latched=False):
        """From a rospy thread: serialize once, queue on every subscribed connection."""
        try:
            payload = serialize(msg)
        except Exception:
            log.exception("tcp endpoint: cannot serialize a %s message on %s", self.type, self.topic)
            return
        if latched:
            self.latched = payload
        for conn in list(self.conns.values()):
            conn.deliver(self.topic, payload)


class _Pub:
    def __init__(self, topic, type_name, cls, handle):
        self.topic, self.type, self.cls, self.handle = topic, type_name, cls, handle
        self.conns = set()


class _UnityService:
    """A ROS service whose calls go to the connection that registered it (the newest, if several did)."""

    def __init__(self, service, type_name, cls):
        self.service, self.type, self.cls = service, type_name, cls
        self.owner = None
        self.handle = None

    def handle_call(self, request):  # a rospy service thread
        owner = self.owner
        if owner is None:
            raise RuntimeError(f"the Unity connection providing {self.service} is gone")
        return owner.call_unity(self, request)


class _Waiter:
    __slots__ = ("service", "event", "payload", "error")

    def __init__(self, service):
        self.service = service
        self.event = threading.Event()
        self.payload = None
        self.error = None


class Endpoint:
    def __init__(self, graph, config, spawn=None):
        self.graph = graph
        self.config = config
        self.spawn = spawn or (lambda fn: threading.Thread(target=fn, daemon=True).start())
        self.topics_glob = GlobList(config.topics_glob)
        self.services_glob = GlobList(config.services_glob)
        self.lock = threading.RLock()
        self.subscribers = {}     # topic -> _Sub
        self.publishers = {}      # topic -> _Pub
        self.unity_services = {}  # service -> _UnityService
        self._clients = ClientRegistry(self.lock)
        self.connections = self._clients.by_id   # id -> Connection

    def open(self, outbox, peer="?"):
        """A new Unity connection; its first frame out is the handshake."""
        conn = Connection(self, self._clients.new_id(), outbox, peer)
        n = self._clients.add(conn)
        conn.send_command("__handshake", HANDSHAKE)
        log.info("tcp endpoint: Unity %d connected from %s (%d connected)", conn.id, peer, n)
        return conn

    def close(self, conn):
        """The connection is gone: everything it registered goes. Blocking (master calls)."""
        n = self._clients.remove(conn)
        log.info("tcp endpoint: Unity %d (%s) left (%d connected; %d frames dropped for it)", conn.id,
                 conn.peer, n, conn.outbox.dropped)

    def count(self):
        return self._clients.count()

    # ----------------------------------------------------------------- names and types
    def topic_name(self, raw, what):
        try:
            name = resolve_name(raw)
        except ValueError as e:
            raise CommandError(f"{what}: {e}") from None
        if not self.topics_glob.allows(name):
            raise CommandError(f"{what}: topic {name} is not allowed (topics_glob)")
        return name

    def service_name(self, raw, what):
        try:
            name = resolve_name(raw)
        except ValueError as e:
            raise CommandError(f"{what}: {e}") from None
        if not self.services_glob.allows(name):
            raise CommandError(f"{what}: service {name} is not allowed (services_glob)")
        return name

    def message_class(self, raw, what, service=False):
        try:
            type_name = ros1_type(raw)
            cls = (self.graph.service_class if service else self.graph.message_class)(type_name)
        except (ValueError, LookupError) as e:
            raise CommandError(f"{what}: {e.args[0] if e.args else e}") from None
        return type_name, cls


class Connection:
    def __init__(self, endpoint, conn_id, outbox, peer):
        self.endpoint = endpoint
        self.id = conn_id
        self.outbox = outbox
        self.peer = peer
        self.closed = False
        self.lock = threading.RLock()
        self.subs = {}            # topic -> the name as Unity wrote it (messages go out under that name)
        self.pubs = {}            # name as Unity writes it -> _Pub
        self.ros_services = {}    # name as Unity writes it -> (service, type, cls): Unity calls these
        self.unity_services = {}  # service -> the name as Unity wrote it: ROS calls these
        self.waiting = {}         # srv_id -> _Waiter: ROS callers waiting for this connection
        self._srv_ids = itertools.count(1)  # this connection's own ids for calls into Unity
        self.pending = None       # ("request" | "response", srv_id): the next frame is that payload
        self.calls_in_flight = 0
        self._serial = SerialQueue(lambda fn: self.endpoint.spawn(fn), lambda item: self._run(*item),
                                   lambda: self.closed, self.lock)
        self.frames_in = 0
        self.errors = 0

    # ----------------------------------------------------------------- output
    def send_command(self, name, params):
        self.outbox.push_control(frames.command(name, params))

    def error(self, text):
        self.errors += 1
        log.debug("tcp endpoint: Unity %d: %s", self.id, text)
        self.send_command("__error", {"text": text})

    def warn(self, text):
        self.send_command("__warn", {"text": text})

    def deliver(self, topic, payload):
        name = self.subs.get(topic)
        if name is not None:
            self.outbox.push(("sub", topic), frames.encode(name, payload))

    # ----------------------------------------------------------------- input
    def backlog(self):
        """Frames waiting for the serial worker (the server stops reading above a limit)."""
        return len(self._serial)

    def receive(self, dest, payload):
        """One frame from Unity (``dest`` None: not UTF-8). Never raises for bad input."""
        if self.closed:
            return
        self.frames_in += 1
        if dest == "" and not payload:
            return  # keepalive
        if dest is None:
            self.error(f"a frame's destination is not UTF-8 text; skipped its {len(payload)} bytes")
            return
        if self._serial.busy:
            self._serial.push((dest, payload))
            return
        if self.pending is None and dest.startswith("__") and dest not in INLINE_COMMANDS:
            self._serial.push((dest, payload))
            return
        self._run(dest, payload)

    def _run(self, dest, payload):
        try:
            if self.pending is not None:
                kind, srv_id = self.pending
                self.pending = None
                if kind == "request":
                    self._ros_call(srv_id, dest, payload)
                else:
                    self._unity_response(srv_id, dest, payload)
            elif dest.startswith("__"):
                handler = COMMANDS.get(dest)
                if handler is None:
                    raise CommandError(f"unknown system command {dest!r} (known: {', '.join(sorted(COMMANDS))})")
                try:
                    params = frames.parse_command(payload)
                except ValueError as e:
                    raise CommandError(f"{dest}: {e}") from None
                handler(self, params)
            else:
                self._publish(dest, payload)
        except CommandError as e:
            self.error(str(e))
        except Exception as e:  # a bug or a ROS failure: tell Unity, keep serving
            log.exception("tcp endpoint: Unity %d: %s failed", self.id, dest)
            self.error(f"{dest}: internal error: {type(e).__name__}: {e}")

    # ----------------------------------------------------------------- messages Unity publishes
    def _publish(self, dest, payload):
        pub = self.pubs.get(dest)
        if pub is None:
            raise CommandError(f"not registered to publish {dest!r}: send __publish first "
                               f"(registered: {', '.join(sorted(self.pubs)) or 'none'})")
        try:
            msg = deserialize(pub.cls, payload, dest)
        except ValueError as e:
            raise CommandError(str(e)) from None
        pub.handle.publish(msg)

    # ----------------------------------------------------------------- services Unity calls (ROS provides)
    def _ros_call(self, srv_id, dest, payload):
        entry = self.ros_services.get(dest)
        if entry is None:
            self._fail_call(srv_id, dest, f"service {dest!r} is not registered: send __ros_service first")
            return
        service, _, cls = entry
        try:
            request = deserialize(cls._request_class, payload, f"request for {service}")
        except ValueError as e:
            self._fail_call(srv_id, dest, str(e))
            return
        cfg = self.endpoint.config
        with self.lock:
            if self.calls_in_flight >= cfg.max_pending_calls:
                full = True
            else:
                full = False
                self.calls_in_flight += 1
        if full:
            self._fail_call(srv_id, dest, f"{service}: {cfg.max_pending_calls} calls already in flight "
                                          "(max_pending_calls)")
            return

        def run():
            try:
                response = self.endpoint.graph.call_service(service, cls, request, cfg.service_call_timeout_s)
                reply = serialize(response)
            except Exception as e:
                self._fail_call(srv_id, dest, f"{service}: {e}")
                return
            finally:
                with self.lock:
                    self.calls_in_flight -= 1
            self.outbox.push_control(frames.command("__response", {"srv_id": srv_id}) +
                                     frames.encode(dest, reply))
        self.endpoint.spawn(run)

    def _fail_call(self, srv_id, dest, text):
        """Unity waits for an answer to every srv_id: an __error saying why, then a response with an empty
        payload (for any response with fields, reading it fails on the Unity side: the call fails)."""
        self.error(text)
        self.outbox.push_control(frames.command("__response", {"srv_id": srv_id}) + frames.encode(dest, b""))

    # ----------------------------------------------------------------- services ROS calls (Unity provides)
    def call_unity(self, svc, request):
        """A ROS caller's request (rospy's service thread): to Unity, wait for its __response."""
        cfg = self.endpoint.config
        waiter = _Waiter(svc.service)
        with self.lock:
            if self.closed:
                raise RuntimeError(f"the Unity connection providing {svc.service} is gone")
            srv_id = next(self._srv_ids)
            self.waiting[srv_id] = waiter
        name = self.unity_services.get(svc.service, svc.service)
        try:
            self.outbox.push_control(frames.command("__request", {"srv_id": srv_id}) +
                                     frames.encode(name, serialize(request)))
            if not waiter.event.wait(cfg.client_service_timeout_s):
                raise RuntimeError(f"Unity ({self.peer}) did not answer {svc.service} within "
                                   f"{cfg.client_service_timeout_s:g} s")
        finally:
            with self.lock:
                self.waiting.pop(srv_id, None)
        if waiter.error:
            raise RuntimeError(waiter.error)
        try:
            return deserialize(svc.cls._response_class, waiter.payload, f"Unity's response for {svc.service}")
        except ValueError as e:
            self.error(str(e))
            raise RuntimeError(str(e)) from None

    def _unity_response(self, srv_id, dest, payload):
        with self.lock:
            waiter = self.waiting.get(srv_id)
        if waiter is None:
            self.warn(f"__response srv_id {srv_id} ({dest}): no ROS call is waiting for it (timed out?)")
            return
        waiter.payload = payload
        waiter.event.set()

    def fail_waiting(self, why, service=None):
        """ROS callers waiting for this connection (for ``service``, or all) fail with ``why``."""
        with self.lock:
            waiters = [(k, w) for k, w in self.waiting.items() if service is None or w.service == service]
            for k, _ in waiters:
                del self.waiting[k]
            waiters = [w for _, w in waiters]
        for w in waiters:
            w.error = why
            w.event.set()

    # ----------------------------------------------------------------- lifecycle
    def close(self):
        if not begin_close(self):
            return
        self.fail_waiting(f"the Unity connection {self.peer} disconnected")
        for topic in list(self.subs):
            _remove_subscriber(self, topic)
        for name in list(self.pubs):
            _remove_publisher(self, name)
        for service in list(self.unity_services):
            _remove_unity_service(self, service)
        self.ros_services.clear()


# ------------------------------------------------------------------------- system commands
def _require(params, key, cmd, typ=str):
    v = params.get(key)
    if not isinstance(v, typ) or isinstance(v, bool) and typ is not bool or (typ is str and not v):
        raise CommandError(f"{cmd}: '{key}' must be a non-empty {typ.__name__}, got {v!r}")
    return v


def cmd_subscribe(conn, params):
    ep = conn.endpoint
    raw = _require(params, "topic", "__subscribe")
    topic = ep.topic_name(raw, "__subscribe")
    type_name, cls = ep.message_class(_require(params, "message_name", "__subscribe"), f"__subscribe {raw}")
    with ep.lock:
        sub = ep.subscribers.get(topic)
        if sub is not None and sub.type != type_name:
            raise CommandError(f"__subscribe {raw}: already subscribed as {sub.type}, not {type_name}")
        if sub is None:
            sub = ep.subscribers[topic] = _Sub(topic, type_name, cls)
            new = True
        else:
            new = False
        conn.outbox.configure_lane(("sub", topic), ep.config.default_queue_length, 0.0)
        conn.subs[topic] = raw
        sub.conns[conn.id] = conn
        latched = sub.latched
    if new:
        try:
            sub.handle = ep.graph.subscribe(topic, cls, sub.on_message)
        except Exception as e:
            with ep.lock:
                ep.subscribers.pop(topic, None)
                conn.subs.pop(topic, None)
            conn.outbox.remove_lane(("sub", topic))
            raise CommandError(f"__subscribe {raw}: {e}") from None
    elif latched is not None:
        conn.deliver(topic, latched)
    log.info("tcp endpoint: Unity %d subscribed to %s (%s)", conn.id, topic, type_name)


def _remove_subscriber(conn, topic):
    ep = conn.endpoint
    handle = None
    with ep.lock:
        conn.subs.pop(topic, None)
        sub = ep.subscribers.get(topic)
        if sub is not None:
            sub.conns.pop(conn.id, None)
            if not sub.conns:
                ep.subscribers.pop(topic, None)
                handle = sub.handle
    conn.outbox.remove_lane(("sub", topic))
    if handle is not None:
        handle.unregister()


def cmd_remove_subscriber(conn, params):
    raw = _require(params, "topic", "__remove_subscriber")
    topic = conn.endpoint.topic_name(raw, "__remove_subscriber")
    if topic not in conn.subs:
        conn.warn(f"__remove_subscriber {raw}: not subscribed")
        return
    _remove_subscriber(conn, topic)


def cmd_publish(conn, params):
    ep = conn.endpoint
    raw = _require(params, "topic", "__publish")
    topic = ep.topic_name(raw, "__publish")
    type_name, cls = ep.message_class(_require(params, "message_name", "__publish"), f"__publish {raw}")
    queue_size = params.get("queue_size", 10)
    latch = params.get("latch", False)
    if not isinstance(queue_size, int) or isinstance(queue_size, bool) or queue_size < 0:
        raise CommandError(f"__publish {raw}: 'queue_size' must be an integer >= 0, got {queue_size!r}")
    if not isinstance(latch, bool):
        raise CommandError(f"__publish {raw}: 'latch' must be true or false, got {latch!r}")
    old = conn.pubs.get(raw)
    if old is not None:
        if old.type == type_name:
            return  # the connector registers again after a reconnect; nothing changes
        _remove_publisher(conn, raw)
    with ep.lock:
        pub = ep.publishers.get(topic)
        if pub is not None and pub.type != type_name:
            raise CommandError(f"__publish {raw}: already published as {pub.type}, not {type_name}")
    if pub is None:
        try:
            handle = ep.graph.advertise(topic, cls, latch, queue_size or 10)
        except Exception as e:
            raise CommandError(f"__publish {raw}: {e}") from None
        with ep.lock:
            pub = ep.publishers.get(topic)
            if pub is None:
                pub = ep.publishers[topic] = _Pub(topic, type_name, cls, handle)
                handle = None
        if handle is not None:  # another connection advertised it meanwhile
            handle.unregister()
    with ep.lock:
        pub.conns.add(conn.id)
        conn.pubs[raw] = pub
    log.info("tcp endpoint: Unity %d publishes %s (%s)", conn.id, topic, type_name)


def _remove_publisher(conn, raw):
    ep = conn.endpoint
    handle = None
    with ep.lock:
        pub = conn.pubs.pop(raw, None)
        if pub is None or any(p is pub for p in conn.pubs.values()):
            return  # the same topic under another spelling is still registered
        pub.conns.discard(conn.id)
        if not pub.conns and ep.publishers.get(pub.topic) is pub:
            ep.publishers.pop(pub.topic)
            handle = pub.handle
    if handle is not None:
        handle.unregister()


def cmd_remove_publisher(conn, params):
    raw = _require(params, "topic", "__remove_publisher")
    if raw not in conn.pubs:
        conn.warn(f"__remove_publisher {raw}: not registered")
        return
    _remove_publisher(conn, raw)


def cmd_ros_service(conn, params):
    ep = conn.endpoint
    raw = _require(params, "topic", "__ros_service")
    service = ep.service_name(raw, "__ros_service")
    type_name, cls = ep.message_class(_require(params, "message_name", "__ros_service"),
                                      f"__ros_service {raw}", service=True)
    conn.ros_services[raw] = (service, type_name, cls)


def cmd_remove_ros_service(conn, params):
    raw = _require(params, "topic", "__remove_ros_service")
    if conn.ros_services.pop(raw, None) is None:
        conn.warn(f"__remove_ros_service {raw}: not registered")


def cmd_unity_service(conn, params):
    ep = conn.endpoint
    raw = _require(params, "topic", "__unity_service")
    service = ep.service_name(raw, "__unity_service")
    type_name, cls = ep.message_class(_require(params, "message_name", "__unity_service"),
                                      f"__unity_service {raw}", service=True)
    with ep.lock:
        svc = ep.unity_services.get(service)
        previous = svc.owner if svc is not None else None
        if svc is not None and svc.type == type_name:
            svc.owner = conn  # the newest registration wins
            conn.unity_services[service] = raw
    if svc is not None and svc.type == type_name:
        if previous is not None and previous is not conn:
            with previous.lock:
                previous.unity_services.pop(service, None)
            previous.warn(f"{service}: another Unity connection ({conn.peer}) now provides this service")
            previous.fail_waiting(f"{service} was taken over by another Unity connection", service)
        return
    if svc is not None:  # another type: the old one goes
        if previous is not None:
            previous.fail_waiting(f"{service} was registered again as {type_name}", service)
            _remove_unity_service(previous, service)
            if previous is not conn:
                previous.warn(f"{service}: another Unity connection registered it as {type_name}")
    elif ep.graph.service_type(service):
        raise CommandError(f"__unity_service {raw}: {service} is already provided by a ROS node")
    svc = _UnityService(service, type_name, cls)
    svc.owner = conn
    try:
        svc.handle = ep.graph.advertise_service(service, cls, svc.handle_call)
    except Exception as e:
        raise CommandError(f"__unity_service {raw}: {e}") from None
    with ep.lock:
        ep.unity_services[service] = svc
        conn.unity_services[service] = raw
    log.info("tcp endpoint: Unity %d provides service %s (%s)", conn.id, service, type_name)


def _remove_unity_service(conn, service):
    ep = conn.endpoint
    handle = None
    with ep.lock:
        conn.unity_services.pop(service, None)
        svc = ep.unity_services.get(service)
        if svc is not None and svc.owner is conn:
            ep.unity_services.pop(service)
            svc.owner = None
            handle = svc.handle
    if handle is not None:
        handle.shutdown()


def cmd_remove_unity_service(conn, params):
    raw = _require(params, "topic", "__remove_unity_service")
    service = conn.endpoint.service_name(raw, "__remove_unity_service")
    if service not in conn.unity_services:
        conn.warn(f"__remove_unity_service {raw}: not provided by this connection")
        return
    conn.fail_waiting(f"{service} was removed by Unity", service)
    _remove_unity_service(conn, service)


def _srv_id(params, cmd):
    v = params.get("srv_id")
    if not isinstance(v, int) or isinstance(v, bool):
        raise CommandError(f"{cmd}: 'srv_id' must be an integer, got {v!r}")
    return v


def cmd_request(conn, params):
    conn.pending = ("request", _srv_id(params, "__request"))


def cmd_response(conn, params):
    conn.pending = ("response", _srv_id(params, "__response"))


def cmd_topic_list(conn, params):
    ep = conn.endpoint
    pairs = sorted((t, ty) for t, ty in ep.graph.topics() if ep.topics_glob.allows(t))
    conn.send_command("__topic_list", {"topics": [t for t, _ in pairs], "types": [ty for _, ty in pairs]})


def _log_command(level):
    def handler(conn, params):
        text = params.get("text")
        log.log(level, "Unity %d (%s): %s", conn.id, conn.peer, text if isinstance(text, str) else params)
    return handler


def cmd_handshake(conn, params):
    pass  # an endpoint's handshake echoed back: nothing to do


COMMANDS = {
    "__subscribe": cmd_subscribe,
    "__publish": cmd_publish,
    "__ros_service": cmd_ros_service,
    "__unity_service": cmd_unity_service,
    "__request": cmd_request,
    "__response": cmd_response,
    "__topic_list": cmd_topic_list,
    "__log": _log_command(logging.INFO),
    "__warn": _log_command(logging.WARNING),
    "__error": _log_command(logging.ERROR),
    "__remove_subscriber": cmd_remove_subscriber,
    "__remove_publisher": cmd_remove_publisher,
    "__remove_ros_service": cmd_remove_ros_service,
    "__remove_unity_service": cmd_remove_unity_service,
    "__handshake": cmd_handshake,
}
# Commands that never block on the master: handled inline when nothing of this connection is queued.
INLINE_COMMANDS = {"__request", "__response", "__log", "__warn", "__error", "__remove_ros_service",
                   "__handshake"}
