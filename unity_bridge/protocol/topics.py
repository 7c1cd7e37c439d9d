"""Topic ops: advertise, unadvertise, publish (client -> ROS), subscribe, unsubscribe, and the fan-out of ROS
messages to subscribed clients (docs/rosbridge-protocol.md "Ops").

One ROS publisher and one ROS subscriber per topic, shared by all clients. A client's several
subscriptions to one topic (different ids) are merged, as rosbridge does: one message per client, the
smallest throttle_rate, the largest queue_length, the smallest fragment_size.
"""
import itertools
import logging

from . import frames
from .convert import DEFAULT_VARIANT
from .fields import OpError, optional, require
from .names import resolve_name, ros1_type

log = logging.getLogger("unity_bridge")
_fragment_ids = itertools.count(1)


class PubEntry:
    __slots__ = ("topic", "type", "cls", "handle", "regs")

    def __init__(self, topic, type_name, cls, handle):
        self.topic, self.type, self.cls, self.handle = topic, type_name, cls, handle
        self.regs = set()  # (session id, registration id)


class SubEntry:
    __slots__ = ("topic", "type", "cls", "handle", "clients", "latched", "bridge")

    def __init__(self, bridge, topic, type_name, cls):
        self.bridge, self.topic, self.type, self.cls = bridge, topic, type_name, cls
        self.handle = None
        self.clients = {}     # session id -> ClientSub
        self.latched = None   # last message if the publisher latches (late subscribers get it)

    def on_message(self, msg, latched=False):
        """From a rospy thread: convert once per variant the subscribed clients want (almost always one),
        hand the text to every subscribed client's outbox."""
        if latched:
            self.latched = msg
        texts = {}
        for sub in list(self.clients.values()):
            text = texts.get(sub.variant)
            if text is None:
                text = texts[sub.variant] = self.text(msg, sub.variant)
                if text is None:
                    return
            sub.deliver(text)

    def text(self, msg, variant):
        try:
            enc = frames.encode_literal if variant[1] == "literal" else frames.encode
            return enc(self.bridge.converters.to_json(msg, variant))
        except Exception:
            log.exception("cannot convert a %s message on %s", self.type, self.topic)
            return None


class ClientSub:
    """One client's (merged) subscription to one topic. ``echo`` is the topic exactly as the client wrote
    it (ROS# routes incoming publish frames on that string)."""

    def __init__(self, session, topic, echo, stamps="ros1"):
        self.session, self.topic, self.echo = session, topic, echo
        # (stamp form, nonfinite choice): ROS 2 stamps for a client that named the type pkg/msg/Type
        self.variant = (stamps, session.nonfinite)
        if self.variant == DEFAULT_VARIANT:
            self.variant = DEFAULT_VARIANT  # the converters' fast path tests identity
        self.ids = {}   # subscription id -> (throttle_s, queue_length, fragment_size)
        self.prefix = '{"op":"publish","topic":' + frames.encode(echo) + ',"msg":'
        self.fragment_size = None
        self.key = ("sub", topic)

    def merge(self):
        vals = list(self.ids.values())
        throttle_s = min(v[0] for v in vals)
        qlens = [v[1] for v in vals]
        qlen = 0 if 0 in qlens else max(qlens)
        sizes = [v[2] for v in vals if v[2]]
        self.fragment_size = min(sizes) if sizes else None
        self.session.outbox.configure_lane(self.key, qlen, throttle_s)

    def deliver(self, msg_text):
        frame = self.prefix + msg_text + "}"
        if self.fragment_size is not None and len(frame) > self.fragment_size:
            sid = next(iter(self.ids), None)
            fid = f"{sid or 'publish:' + self.echo}:{next(_fragment_ids)}"
            frame = frames.split(frame, self.fragment_size, fid)
        self.session.outbox.push(self.key, frame)


def _topic(session, frame):
    raw = require(frame, "topic", str)
    try:
        topic = resolve_name(raw)
    except ValueError as e:
        raise OpError(f"{frame['op']}: {e}") from None
    if not session.bridge.topics_glob.allows(topic):
        raise OpError(f"{frame['op']}: topic {topic} is not allowed by topics_glob")
    return raw, topic


def _type(frame, key="type"):
    try:
        return ros1_type(frame[key])
    except ValueError as e:
        raise OpError(f"{frame['op']}: {e}") from None


# ------------------------------------------------------------------------- advertise / publish
def op_advertise(session, frame):
    raw, topic = _topic(session, frame)
    require(frame, "type", str)
    type_name = _type(frame)
    latch = optional(frame, "latch", bool, False)
    queue_size = optional(frame, "queue_size", int, 100)
    if queue_size <= 0:
        queue_size = 100  # an unbounded rospy queue is never what a websocket client wants
    _register_publisher(session, topic, type_name, latch, min(queue_size, 10000), frame.get("id"))


def _register_publisher(session, topic, type_name, latch, queue_size, reg_id):
    bridge = session.bridge
    with bridge.lock:
        entry = bridge.publishers.get(topic)
        if entry is not None and entry.type != type_name:
            raise OpError(f"advertise: {topic} is already advertised through this bridge as {entry.type}, "
                          f"not {type_name}")
        if entry is None:
            known = bridge.graph.topic_type(topic)
            if known and known != "*" and known != type_name:
                raise OpError(f"advertise: {topic} already has type {known} on the master, not {type_name}")
            cls = bridge.graph.message_class(type_name)
            entry = PubEntry(topic, type_name, cls, bridge.graph.advertise(topic, cls, latch, queue_size))
            bridge.publishers[topic] = entry
        entry.regs.add((session.id, _hashable(reg_id)))
        session.pub_regs.setdefault(topic, set()).add(_hashable(reg_id))
    return entry


def _hashable(reg_id):
    return reg_id if isinstance(reg_id, (str, int, float, type(None))) else repr(reg_id)


def op_unadvertise(session, frame):
    raw, topic = _topic(session, frame)
    regs = session.pub_regs.get(topic)
    if not regs:
        raise OpError(f"unadvertise: {raw} is not advertised by this client")
    rid = frame.get("id")
    drop = set(regs) if rid is None else ({_hashable(rid)} & regs)
    if not drop:
        raise OpError(f"unadvertise: {raw} has no advertisement with id {rid!r} from this client")
    _release_publisher(session, topic, drop)


def _release_publisher(session, topic, reg_ids):
    bridge = session.bridge
    with bridge.lock:
        regs = session.pub_regs.get(topic, set())
        regs -= reg_ids
        if not regs:
            session.pub_regs.pop(topic, None)
        entry = bridge.publishers.get(topic)
        if entry is None:
            return
        entry.regs -= {(session.id, r) for r in reg_ids}
        if not entry.regs:
            del bridge.publishers[topic]
            entry.handle.unregister()


def publish_is_inline(session, frame):
    t = frame.get("topic")
    if not isinstance(t, str):
        return True  # rejected at once
    if not t.startswith("/"):
        t = "/" + t
    return t in session.bridge.publishers


def op_publish(session, frame):
    raw, topic = _topic(session, frame)
    bridge = session.bridge
    entry = bridge.publishers.get(topic)
    if entry is None:
        # Implicit advertise, for a topic whose type the frame or the master gives
        # (docs/rosbridge-protocol.md "Ops", publish).
        type_name = _type(frame) if frame.get("type") else bridge.graph.topic_type(topic)
        if not type_name:
            raise OpError(f"publish: {raw} is not advertised and its type is unknown; send 'advertise' first")
        entry = _register_publisher(session, topic, type_name, optional(frame, "latch", bool, False), 100, None)
    elif (session.id, None) not in entry.regs and topic not in session.pub_regs:
        with bridge.lock:  # this client publishes on a topic someone else advertised: it holds it too
            entry.regs.add((session.id, None))
            session.pub_regs.setdefault(topic, set()).add(None)
    msg = frame.get("msg")
    if msg is None:
        msg = {}
    entry.handle.publish(bridge.converters.from_json(entry.cls, msg))


# ------------------------------------------------------------------------- subscribe
def op_subscribe(session, frame):
    raw, topic = _topic(session, frame)
    bridge = session.bridge
    throttle_ms = optional(frame, "throttle_rate", (int, float), 0, "a number of milliseconds")
    queue_length = optional(frame, "queue_length", int, 0)
    fragment_size = optional(frame, "fragment_size", int, None)
    compression = optional(frame, "compression", str, "none")
    if throttle_ms < 0 or queue_length < 0:
        raise OpError("subscribe: throttle_rate and queue_length must be >= 0")
    if fragment_size is not None and fragment_size <= 0:
        fragment_size = None
    if frame.get("type"):
        type_name = _type(frame)
    else:
        type_name = bridge.graph.topic_type(topic)
        if not type_name:
            raise OpError(f"subscribe: cannot infer the type of {raw}: nobody publishes it yet; give 'type'")
    if compression not in ("none", ""):
        session.status("warning", f"subscribe {raw}: compression {compression!r} is not supported; sending "
                                  "plain JSON", frame.get("id"))
    sub_id = _hashable(frame.get("id"))
    with bridge.lock:
        entry = bridge.subscribers.get(topic)
        if entry is not None and entry.type != type_name:
            raise OpError(f"subscribe: {topic} is subscribed through this bridge as {entry.type}, "
                          f"not {type_name}")
        new_entry = entry is None
        if new_entry:
            known = bridge.graph.topic_type(topic)
            if known and known != "*" and known != type_name:
                raise OpError(f"subscribe: {topic} has type {known} on the master, not {type_name}")
            cls = bridge.graph.message_class(type_name)
            entry = SubEntry(bridge, topic, type_name, cls)
        sub = session.subs.get(topic)
        if sub is None:
            stamps = "ros2" if "/msg/" in str(frame.get("type") or "") else "ros1"
            sub = session.subs[topic] = ClientSub(session, topic, raw, stamps)
        sub.echo = raw
        sub.ids[sub_id] = (throttle_ms / 1000.0, queue_length, fragment_size)
        sub.merge()
        entry.clients[session.id] = sub
        if new_entry:
            entry.handle = bridge.graph.subscribe(topic, entry.cls, entry.on_message)
            bridge.subscribers[topic] = entry
        elif entry.latched is not None:
            text = entry.text(entry.latched, sub.variant)
            if text is not None:
                sub.deliver(text)


def op_unsubscribe(session, frame):
    raw, topic = _topic(session, frame)
    sub = session.subs.get(topic)
    if sub is None:
        session.status("warning", f"unsubscribe: {raw} is not subscribed by this client", frame.get("id"))
        return
    if "id" in frame and frame["id"] is not None:
        sid = _hashable(frame["id"])
        if sid not in sub.ids:
            session.status("warning", f"unsubscribe: {raw} has no subscription with id {sid!r}", sid)
            return
        del sub.ids[sid]
    else:
        sub.ids.clear()
    if sub.ids:
        sub.merge()
    else:
        _drop_subscription(session, topic)


def _drop_subscription(session, topic):
    bridge = session.bridge
    with bridge.lock:
        sub = session.subs.pop(topic, None)
        session.outbox.remove_lane(("sub", topic))
        entry = bridge.subscribers.get(topic)
        if entry is None or sub is None:
            return
        entry.clients.pop(session.id, None)
        if not entry.clients:
            del bridge.subscribers[topic]
            entry.handle.unregister()


def close_session(session):
    for topic in list(session.subs):
        try:
            _drop_subscription(session, topic)
        except Exception:
            log.exception("client %d: unsubscribing %s on close", session.id, topic)
    for topic, regs in list(session.pub_regs.items()):
        try:
            _release_publisher(session, topic, set(regs))
        except Exception:
            log.exception("client %d: unadvertising %s on close", session.id, topic)
