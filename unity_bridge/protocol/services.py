"""Service ops: call_service (client -> ROS, and /rosapi answered here), advertise_service,
service_response, unadvertise_service (docs/rosbridge-protocol.md "Ops").

A client-advertised service is a ROS service whose calls are forwarded to the client as ``call_service``
with a fresh id; the ROS caller waits at most ``client_service_timeout_s``; ``result: false`` is a failure
for the ROS caller; when the client leaves, its services are unregistered and waiting callers fail at
once (rosbridge_suite leaves them hanging: #265, #361, #684).
"""
import logging
import threading

from . import frames, rosapi
from .fields import OpError, require
from .names import resolve_name, ros1_type

log = logging.getLogger("unity_bridge")


class ServiceFailure(Exception):
    """A forwarded call that failed (the text reaches the ROS caller)."""


class ClientService:
    __slots__ = ("session", "service", "echo", "type", "cls", "handle")

    def __init__(self, session, service, echo, type_name, cls):
        self.session, self.service, self.echo, self.type, self.cls = session, service, echo, type_name, cls
        self.handle = None


class ForwardedCall:
    __slots__ = ("service", "done", "ok", "values")

    def __init__(self, service):
        self.service = service
        self.done = threading.Event()
        self.ok = False
        self.values = None

    def finish(self, ok, values):
        self.ok, self.values = ok, values
        self.done.set()


def _service(session, frame, check_glob=True):
    raw = require(frame, "service", str)
    try:
        name = resolve_name(raw)
    except ValueError as e:
        raise OpError(f"{frame['op']}: {e}") from None
    if check_glob and not session.bridge.services_glob.allows(name):
        raise OpError(f"{frame['op']}: service {name} is not allowed by services_glob")
    return raw, name


def args_dict(args, cls, what):
    """call_service args: an object, a list in field order, or nothing."""
    if args is None:
        return {}
    if isinstance(args, dict):
        return args
    if isinstance(args, list):
        if len(args) > len(cls.__slots__):
            raise OpError(f"call_service {what}: {len(args)} args given, the request has "
                          f"{len(cls.__slots__)} fields ({', '.join(cls.__slots__)})")
        return dict(zip(cls.__slots__, args))
    raise OpError(f"call_service {what}: 'args' must be an object or an array, got {type(args).__name__}")


# ------------------------------------------------------------------------- client -> ROS
def op_call_service(session, frame):
    raw, name = _service(session, frame, check_glob=False)
    is_rosapi = name.startswith("/rosapi/")
    if not is_rosapi and not session.bridge.services_glob.allows(name):
        raise OpError(f"call_service: service {name} is not allowed by services_glob")
    fragment_size = frame.get("fragment_size")
    if not isinstance(fragment_size, int) or isinstance(fragment_size, bool) or fragment_size <= 0:
        fragment_size = None
    with session.lock:
        if session.calls_in_flight >= session.bridge.config.max_pending_calls:
            raise OpError(f"call_service {raw}: more than {session.bridge.config.max_pending_calls} calls "
                          "in flight from this client")
        session.calls_in_flight += 1

    def run():
        try:
            try:
                if is_rosapi:
                    values = rosapi.call(session.bridge, name, frame.get("args"))
                else:
                    values = _call_ros(session, name, raw, frame.get("args"), frame.get("timeout"))
                ok = True
            except Exception as e:  # every failure is an answer with result false, as rosbridge
                if not isinstance(e, (OpError, LookupError, ValueError, rosapi.RosapiError)):
                    log.info("call_service %s failed: %s: %s", name, type(e).__name__, e)
                ok, values = False, str(e.args[0] if isinstance(e, LookupError) and e.args else e)
            reply = {"op": "service_response", "service": raw, "values": values, "result": ok}
            if "id" in frame:
                reply["id"] = frame["id"]  # echoed exactly, null included (ROS# needs it)
            if not ok:
                session.status("warning", f"call_service {raw}: {values}", frame.get("id"))
            if session.closed:
                return
            try:
                text = frames.encode(reply)
            except ValueError as e:
                text = frames.encode({**reply, "values": f"response not encodable: {e}", "result": False})
            fid = frame.get("id") or f"service_response:{raw}"
            for part in frames.split(text, fragment_size, fid):
                session.outbox.push_control(part)
        finally:
            with session.lock:
                session.calls_in_flight -= 1

    session.bridge.spawn(run)


def _call_ros(session, name, raw, args, timeout_s=None):
    """``timeout_s``: roslibjs's optional per-call timeout (s); never longer than service_call_timeout_s."""
    bridge = session.bridge
    limit = bridge.config.service_call_timeout_s
    if isinstance(timeout_s, (int, float)) and not isinstance(timeout_s, bool) and timeout_s > 0:
        limit = min(limit, float(timeout_s))
    type_name = bridge.graph.service_type(name)
    if not type_name:
        raise OpError(f"service {name} does not exist (nobody provides it)")
    cls = bridge.graph.service_class(type_name)
    req = bridge.converters.from_json(cls._request_class, args_dict(args, cls._request_class, raw))
    resp = bridge.graph.call_service(name, cls, req, limit)
    return bridge.converters.to_json(resp, ("ros1", session.nonfinite))


# ------------------------------------------------------------------------- ROS -> client
def op_advertise_service(session, frame):
    raw, name = _service(session, frame)
    require(frame, "type", str)
    try:
        type_name = ros1_type(frame["type"])
    except ValueError as e:
        raise OpError(f"advertise_service: {e}") from None
    if name.startswith("/rosapi/"):
        raise OpError(f"advertise_service: {name} is answered by the bridge itself")
    bridge = session.bridge
    cls = bridge.graph.service_class(type_name)
    with bridge.lock:
        old = bridge.services.get(name)
        if old is not None and old.session is session:
            if old.type != type_name:
                raise OpError(f"advertise_service: {name} is already advertised by this client as {old.type}")
            return  # re-advertising the same service is harmless
        if old is None and bridge.graph.service_type(name):
            raise OpError(f"advertise_service: {name} is already provided by another ROS node")
        if old is not None:
            # Another client had it: the newest wins (as rosbridge), the old owner's waiting calls fail.
            log.warning("client %d takes over service %s from client %d", session.id, name, old.session.id)
            _remove(old, "another client advertised the service")
            old.session.status("warning", f"service {old.echo} was taken over by another client")
        svc = ClientService(session, name, raw, type_name, cls)
        svc.handle = bridge.graph.advertise_service(name, cls, lambda req: _forward(svc, req))
        bridge.services[name] = svc
        session.services[name] = svc


def _forward(svc, req):
    """On a rospy service thread: forward the call to the client and wait for its service_response."""
    session, bridge = svc.session, svc.session.bridge
    if session.closed or bridge.services.get(svc.service) is not svc:
        raise ServiceFailure(f"service {svc.service}: the client that advertised it has left")
    call_id = f"service_request:{svc.echo}:{next(bridge.service_call_seq)}"
    call = ForwardedCall(svc.service)
    with session.lock:
        session.forwarded[call_id] = call
    try:
        session.send({"op": "call_service", "id": call_id, "service": svc.echo,
                      "args": bridge.converters.to_json(req, ("ros1", session.nonfinite))})
        timeout_s = bridge.config.client_service_timeout_s
        if not call.done.wait(timeout_s):
            raise ServiceFailure(f"service {svc.service}: the client did not answer within {timeout_s:g} s")
    finally:
        with session.lock:
            session.forwarded.pop(call_id, None)
    if not call.ok:
        raise ServiceFailure(f"service {svc.service} failed in the client: {call.values}")
    values = call.values if call.values is not None else {}
    if not isinstance(values, dict):
        raise ServiceFailure(f"service {svc.service}: the client's values must be an object, got {values!r}")
    try:
        return bridge.converters.from_json(svc.cls._response_class, values)
    except Exception as e:
        raise ServiceFailure(f"service {svc.service}: bad response from the client: {e}") from None


def op_service_response(session, frame):
    raw = require(frame, "service", str)
    call_id = frame.get("id")
    with session.lock:
        call = session.forwarded.get(call_id) if isinstance(call_id, str) else None
        if call is None and call_id is None:
            # No id (some clients): the oldest waiting call of that service.
            try:
                name = resolve_name(raw)
            except ValueError:
                name = None
            call = next((c for c in session.forwarded.values() if c.service == name and not c.done.is_set()),
                        None)
    if call is None:
        raise OpError(f"service_response: no call of {raw} with id {call_id!r} is waiting for an answer "
                      "(answered already, timed out, or never made)")
    result = frame.get("result")
    if not isinstance(result, bool):
        call.finish(False, f"the client's service_response has no boolean 'result' (got {result!r})")
        raise OpError(f"service_response {raw}: 'result' must be true or false, got {result!r}")
    call.finish(result, frame.get("values"))


def op_unadvertise_service(session, frame):
    raw, name = _service(session, frame, check_glob=False)
    svc = session.services.get(name)
    if svc is None:
        raise OpError(f"unadvertise_service: {raw} is not advertised by this client")
    with session.bridge.lock:
        _remove(svc, "the client unadvertised the service")


def _remove(svc, why):
    bridge, session = svc.session.bridge, svc.session
    if bridge.services.get(svc.service) is svc:
        del bridge.services[svc.service]
    session.services.pop(svc.service, None)
    with session.lock:
        waiting = [c for c in session.forwarded.values() if c.service == svc.service]
    for c in waiting:
        c.finish(False, why)
    try:
        svc.handle.shutdown()
    except Exception:
        log.exception("shutting down service %s", svc.service)


def close_session(session):
    with session.bridge.lock:
        for svc in list(session.services.values()):
            _remove(svc, "the client that advertised it disconnected")
    with session.lock:
        waiting = list(session.forwarded.values())
    for c in waiting:
        c.finish(False, "the client that advertised the service disconnected")
