"""The protocol core: frames in -> ROS actions (through a RosGraph) and frames out (into each client's
Outbox). No sockets, no rospy, no event loop; threads only through the injected ``spawn``.

``Bridge`` holds what clients share (one rospy publisher/subscriber per topic, client-advertised services);
``ClientSession`` is one client: it parses and dispatches its frames (ops in topics.py, services.py, rosapi.py),
reassembles its fragments, and owns its registrations so that ``close()`` removes every one of them.

Threading: a session's frames are handled in arrival order. Cheap ops (publish to an advertised topic,
service_response, status, fragment) run inline on the caller's thread (the transport's event loop); ops
that may block on the master (advertise, subscribe, ...) and every frame behind them go to a per-session
serial worker (``spawn``), so one client's slow registration never stalls another client.
"""
import hashlib
import hmac
import itertools
import logging
import threading
import time

from . import frames, rosapi, services, topics
from .clients import ClientRegistry, begin_close
from .convert import NONFINITE_CHOICES, ConversionError, Converters
from .fields import OpError, require
from .frames import FrameError
from .names import GlobList
from .outbox import Outbox
from .serial import SerialQueue

log = logging.getLogger("unity_bridge")

STATUS_LEVELS = {"none": 0, "error": 1, "warning": 2, "info": 3}


class Bridge:
    """Server-wide state. ``graph``: a RosGraph; ``clock()``: monotonic seconds (throttling); ``spawn(fn)``
    runs fn on a worker thread; ``on_client_count(n)`` is told the number of connected clients."""

    def __init__(self, graph, config, clock=time.monotonic, spawn=None, on_client_count=None):
        self.graph = graph
        self.config = config
        self.clock = clock
        self.spawn = spawn or (lambda fn: threading.Thread(target=fn, daemon=True).start())
        self.on_client_count = on_client_count or (lambda n: None)
        self.topics_glob = GlobList(config.topics_glob)
        self.services_glob = GlobList(config.services_glob)
        self.params_glob = GlobList(config.params_glob)
        self.nonfinite_count = 0
        self._nonfinite_seen = set()
        self.converters = Converters(graph.message_class, now=graph.now, on_nonfinite=self._nonfinite)
        self.lock = threading.RLock()
        self.publishers = {}     # topic -> topics.PubEntry
        self.subscribers = {}    # topic -> topics.SubEntry
        self.services = {}       # service -> services.ClientService
        self._clients = ClientRegistry(self.lock)
        self.sessions = self._clients.by_id      # id -> ClientSession
        self.service_call_seq = itertools.count(1)

    def _nonfinite(self, type_name, path):
        # ROS# throws on a null double, so say which field carried NaN/Inf (once per field, then count).
        self.nonfinite_count += 1
        key = (type_name, path)
        if key not in self._nonfinite_seen and len(self._nonfinite_seen) < 1000:
            self._nonfinite_seen.add(key)
            log.warning("%s.%s is NaN/Inf: sent as null (JSON has no NaN; ROS# clients fail on null "
                        "doubles), or as a client's ?nonfinite= choice asks. Further occurrences are only "
                        "counted.", type_name, path)

    def open_session(self, outbox, peer="?", token=None, nonfinite=None):
        """A new client. ``token``: a token given out of band (the URL's ?token=), checked like auth.
        ``nonfinite``: the URL's ?nonfinite= (how NaN/Inf reach this client: null, finite, literal)."""
        s = ClientSession(self, self._clients.new_id(), outbox, peer)
        if nonfinite is not None:
            if nonfinite in NONFINITE_CHOICES:
                s.nonfinite = nonfinite
            else:
                log.warning("client from %s asked for nonfinite=%r; the choices are %s; sending null",
                            peer, nonfinite, ", ".join(NONFINITE_CHOICES))
                s.send(frames.status("warning", f"nonfinite={nonfinite!r} is not one of "
                                                f"{', '.join(NONFINITE_CHOICES)}; NaN/Inf are sent as null"))
        if not self.config.token or (token is not None and hmac.compare_digest(str(token), self.config.token)):
            s.authenticated = True
        n = self._clients.add(s)
        self.on_client_count(n)
        log.info("client %d connected from %s (%d connected)", s.id, peer, n)
        return s

    def close_session(self, session):
        n = self._clients.remove(session)
        self.on_client_count(n)
        log.info("client %d (%s) left (%d connected; it had %d frames dropped, at most %d queued)", session.id,
                 session.peer, n, session.outbox.dropped, session.outbox.peak)

    def client_count(self):
        return self._clients.count()


# Ops that never block on the master; handled inline when nothing of this client is queued before them.
INLINE_OPS = {"service_response", "status", "set_level", "fragment", "auth"}


class ClientSession:
    def __init__(self, bridge, session_id, outbox, peer):
        self.bridge = bridge
        self.id = session_id
        self.outbox: Outbox = outbox
        self.peer = peer
        self.authenticated = False
        self.nonfinite = "null"   # how NaN/Inf are sent to this client (convert.NONFINITE_CHOICES)
        self.level = STATUS_LEVELS["error"]
        self.closed = False
        cfg = bridge.config
        self.reassembler = frames.Reassembler(cfg.max_frame_bytes)
        self.pub_regs = {}        # topic -> set of registration ids (None included) of this client
        self.subs = {}            # topic -> topics.ClientSub
        self.services = {}        # service -> services.ClientService owned by this client
        self.forwarded = {}       # call id -> services.ForwardedCall (ROS callers waiting for this client)
        self.calls_in_flight = 0  # this client's call_service to ROS in progress
        self.lock = threading.RLock()
        self._serial = SerialQueue(lambda fn: self.bridge.spawn(fn), self._run, lambda: self.closed, self.lock)
        self.frames_in = 0
        self.rejected = 0

    # ----------------------------------------------------------------- output
    def send(self, frame):
        """A control frame (dict) to this client."""
        enc = frames.encode_literal if self.nonfinite == "literal" else frames.encode
        self.outbox.push_control(enc(frame))

    def status(self, level, msg, frame_id=None):
        if STATUS_LEVELS[level] <= self.level:
            self.send(frames.status(level, msg, frame_id))

    def reject(self, msg, frame_id=None):
        self.rejected += 1
        log.debug("client %d: %s", self.id, msg)
        self.status("error", msg, frame_id)

    # ----------------------------------------------------------------- input
    def backlog(self):
        """Frames waiting for this client's serial worker (the transport stops reading above a limit)."""
        return len(self._serial)

    def receive(self, data):
        """One websocket message (text or binary). Never raises for bad input."""
        if self.closed:
            return
        self.frames_in += 1
        try:
            frame = frames.decode(data, self.bridge.config.max_frame_bytes)
        except FrameError as e:
            self.reject(str(e), e.id)
            return
        self.dispatch(frame)

    def dispatch(self, frame):
        op = frame["op"]
        if not self.authenticated and op != "auth":
            self.reject(f"{op}: not authenticated; the first frame must be {{\"op\": \"auth\", ...}}",
                        frame.get("id"))
            self.outbox.close(1008, "authentication required")
            return
        if op == "fragment":
            self._run(frame)
            return
        if op not in OPS:
            self.reject(f"unknown op {op!r} (supported: {', '.join(sorted(OPS))})", frame.get("id"))
            return
        if not self._serial.busy and (op in INLINE_OPS or (op == "publish" and topics.publish_is_inline(self, frame))
                               or (op == "call_service")):
            self._run(frame)
        else:
            self._enqueue(frame)

    def _run(self, frame):
        op = frame.get("op")
        fid = frame.get("id")
        try:
            if op == "fragment":
                text = self.reassembler.add(frame)
                if text is not None:
                    self.receive(text)
                return
            OPS[op](self, frame)
        except FrameError as e:
            self.reject(f"{op}: {e}", e.id if e.id is not None else fid)
        except OpError as e:
            self.reject(str(e), fid)
        except ConversionError as e:
            self.reject(f"{op} {frame.get('topic') or frame.get('service') or ''}: {e}", fid)
        except LookupError as e:
            self.reject(f"{op}: {e.args[0] if e.args else e}", fid)
        except Exception as e:  # a bug or a ROS failure: tell the client, keep serving
            log.exception("client %d: %s failed", self.id, op)
            self.reject(f"{op}: internal error: {type(e).__name__}: {e}", fid)

    def _enqueue(self, frame):
        self._serial.push(frame)

    # ----------------------------------------------------------------- lifecycle
    def close(self):
        """The client left: its publishers, subscriptions and services go; ROS callers waiting for it fail
        at once; nothing more is sent to it."""
        if not begin_close(self):
            return
        services.close_session(self)
        topics.close_session(self)


# ------------------------------------------------------------------------- small ops
def op_status(session, frame):
    pass  # a client's status frame is informational; rosbridge ignores it too


def op_set_level(session, frame):
    level = require(frame, "level", str)
    if level not in STATUS_LEVELS:
        raise OpError(f"set_level: level must be one of {sorted(STATUS_LEVELS)}, got {level!r}")
    session.level = STATUS_LEVELS[level]


def op_auth(session, frame):
    """rosbridge's auth op. Two forms: {"op":"auth","token":T} with the shared token, or rosauth's
    {"op":"auth","mac","client","dest","rand","t","level","end"} where mac = sha512(token + client + dest +
    rand + str(t) + level + str(end)) and t <= now <= end (seconds)."""
    cfg = session.bridge.config
    if not cfg.token:
        session.authenticated = True
        return
    ok = False
    tok = frame.get("token")
    if isinstance(tok, str):
        ok = hmac.compare_digest(tok, cfg.token)
    elif isinstance(frame.get("mac"), str):
        try:
            parts = [frame["client"], frame["dest"], frame["rand"], frame["t"], frame["level"], frame["end"]]
            t, end = float(frame["t"]), float(frame["end"])
        except (KeyError, TypeError, ValueError):
            raise OpError("auth: rosauth form needs mac, client, dest, rand, t, level, end") from None
        text = cfg.token + "".join(str(p) for p in parts)
        ok = hmac.compare_digest(hashlib.sha512(text.encode()).hexdigest(), frame["mac"]) and \
            t <= time.time() <= end
    if ok:
        session.authenticated = True
        session.status("info", "authenticated", frame.get("id"))
        return
    session.reject("auth: authentication failed", frame.get("id"))
    session.outbox.close(1008, "authentication failed")


OPS = {
    "advertise": topics.op_advertise,
    "unadvertise": topics.op_unadvertise,
    "publish": topics.op_publish,
    "subscribe": topics.op_subscribe,
    "unsubscribe": topics.op_unsubscribe,
    "call_service": services.op_call_service,
    "advertise_service": services.op_advertise_service,
    "unadvertise_service": services.op_unadvertise_service,
    "service_response": services.op_service_response,
    "status": op_status,
    "set_level": op_set_level,
    "auth": op_auth,
}
