"""The /rosapi services clients call (docs/rosbridge-protocol.md "/rosapi"), answered by the bridge itself:
rosapi is not packaged here, and a call_service frame carries no type. Request and response fields are
rosapi's (rosapi/srv/*.srv); parameter values are JSON text as rosapi encodes them, a missing parameter is
"null". Lists are filtered by the bridge's allow-lists, as rosapi filters by its globs."""
import json

from .fields import OpError


class RosapiError(Exception):
    pass


# service -> request field order (a list of args is taken in this order)
FIELDS = {
    "topics": [], "topic_type": ["topic"], "topics_for_type": ["type"], "services": [],
    "service_type": ["service"], "nodes": [], "publishers": ["topic"], "subscribers": ["topic"],
    "service_providers": ["service"], "get_param": ["name", "default"], "set_param": ["name", "value"],
    "has_param": ["name"], "delete_param": ["name"], "get_param_names": [], "search_param": ["name"],
    "get_time": [], "message_details": ["type"], "topics_and_raw_types": [],
}


def call(bridge, service, args):
    """``service``: '/rosapi/<name>'. -> the response values (dict). Raises RosapiError/OpError."""
    name = service[len("/rosapi/"):]
    if name not in FIELDS:
        raise RosapiError(f"{service} is not one of the /rosapi services this bridge answers "
                          f"({', '.join(sorted(FIELDS))})")
    if args is None:
        args = {}
    if isinstance(args, list):
        args = dict(zip(FIELDS[name], args))
    if not isinstance(args, dict):
        raise OpError(f"{service}: args must be an object or an array")
    unknown = set(args) - set(FIELDS[name])
    if unknown:
        raise OpError(f"{service}: unknown field(s) {sorted(unknown)} (fields: {', '.join(FIELDS[name]) or 'none'})")
    for k, v in args.items():
        if not isinstance(v, str):
            raise OpError(f"{service}: field '{k}' must be a string, got {v!r}"[:200])
    return HANDLERS[name](bridge, args)


def _arg(args, key, service):
    v = args.get(key, "")
    if not v:
        raise OpError(f"/rosapi/{service}: '{key}' is required")
    return v


def _topic_ok(bridge, t):
    return bridge.topics_glob.allows(t)


def _topics(bridge, args):
    pairs = sorted((t, ty) for t, ty in bridge.graph.topics() if _topic_ok(bridge, t))
    return {"topics": [t for t, _ in pairs], "types": [ty for _, ty in pairs]}


def _topics_for_type(bridge, args):
    want = args.get("type", "")
    return {"topics": sorted(t for t, ty in bridge.graph.topics() if ty == want and _topic_ok(bridge, t))}


def _topic_type(bridge, args):
    t = _arg(args, "topic", "topic_type")
    if not t.startswith("/"):
        t = "/" + t
    if not _topic_ok(bridge, t):
        return {"type": ""}
    return {"type": bridge.graph.topic_type(t) or ""}


def _services(bridge, args):
    return {"services": sorted(s for s in bridge.graph.services()
                               if s.startswith("/rosapi/") or bridge.services_glob.allows(s))}


def _service_type(bridge, args):
    s = _arg(args, "service", "service_type")
    if not s.startswith("/"):
        s = "/" + s
    if not bridge.services_glob.allows(s):
        return {"type": ""}
    return {"type": bridge.graph.service_type(s) or ""}


def _nodes(bridge, args):
    return {"nodes": sorted(bridge.graph.nodes())}


def _lookup(index, key):
    def handler(bridge, args):
        name = _arg(args, key, "publishers" if index == 0 else "subscribers" if index == 1 else
                    "service_providers")
        if not name.startswith("/"):
            name = "/" + name
        for n, nodes in bridge.graph.system_state()[index]:
            if n == name:
                return {"publishers" if index == 0 else "subscribers" if index == 1 else "providers":
                        sorted(nodes)}
        return {"publishers" if index == 0 else "subscribers" if index == 1 else "providers": []}
    return handler


def _param_name(bridge, args, service):
    n = _arg(args, "name", service)
    if not n.startswith("/"):
        n = "/" + n
    if not bridge.params_glob.allows(n):
        raise RosapiError(f"/rosapi/{service}: parameter {n} is not allowed by params_glob")
    return n


def _get_param(bridge, args):
    n = _param_name(bridge, args, "get_param")
    default = args.get("default", "")
    try:
        d = json.loads(default) if default else None
    except ValueError:
        raise OpError(f"/rosapi/get_param: default must be JSON text, got {default!r}") from None
    try:
        v = bridge.graph.get_param(n)
    except KeyError:
        v = d
    return {"value": json.dumps(_filter_tree(bridge, n, v))}


def _filter_tree(bridge, prefix, v):
    # A namespace read returns a dict; drop the entries the allow-list hides.
    if isinstance(v, dict) and not bridge.params_glob.open:
        return {k: _filter_tree(bridge, prefix.rstrip("/") + "/" + k, x) for k, x in v.items()
                if isinstance(x, dict) or bridge.params_glob.allows(prefix.rstrip("/") + "/" + k)}
    return v


def _set_param(bridge, args):
    n = _param_name(bridge, args, "set_param")
    text = args.get("value", "")
    try:
        v = json.loads(text)
    except ValueError:
        raise OpError(f"/rosapi/set_param: value must be JSON text (rosapi encodes values), got {text!r}"[:200]) \
            from None
    bridge.graph.set_param(n, v)
    return {}


def _has_param(bridge, args):
    n = _arg(args, "name", "has_param")
    if not n.startswith("/"):
        n = "/" + n
    return {"exists": bool(bridge.params_glob.allows(n) and bridge.graph.has_param(n))}


def _delete_param(bridge, args):
    n = _param_name(bridge, args, "delete_param")
    try:
        bridge.graph.delete_param(n)
    except KeyError:
        pass  # rosapi ignores deleting a missing parameter
    return {}


def _param_names(bridge, args):
    return {"names": sorted(n for n in bridge.graph.param_names() if bridge.params_glob.allows(n))}


def _search_param(bridge, args):
    n = _arg(args, "name", "search_param")
    if not n.startswith("/"):
        n = "/" + n
    return {"global_name": n if bridge.params_glob.allows(n) and bridge.graph.has_param(n) else ""}


def _get_time(bridge, args):
    t = bridge.graph.now()
    return {"time": {"secs": t.secs, "nsecs": t.nsecs}}


def _message_details(bridge, args):
    """rosapi's MessageDetails (roslibjs getMessageDetails): one TypeDef per type reached from ``type``."""
    from .convert import parse_slot_type
    from .names import ros1_type
    try:
        root = ros1_type(_arg(args, "type", "message_details"))
    except ValueError as e:
        raise OpError(str(e)) from None
    seen, out, todo = set(), [], [root]
    while todo:
        t = todo.pop(0)
        if t in seen:
            continue
        seen.add(t)
        cls = bridge.graph.message_class(t)
        types, lens = [], []
        for st in cls._slot_types:
            base, is_array, n = parse_slot_type(st)
            types.append(base)
            lens.append(-1 if not is_array else (n if n is not None else 0))
            if "/" in base:
                todo.append(base)
        consts = [k for k in dir(cls) if k.isupper() and not k.startswith("_")
                  and isinstance(getattr(cls, k), (int, float, str))]
        out.append({"type": t, "fieldnames": list(cls.__slots__), "fieldtypes": types, "fieldarraylen": lens,
                    "examples": [], "constnames": consts, "constvalues": [str(getattr(cls, k)) for k in consts]})
    return {"typedefs": out}


def _topics_and_raw_types(bridge, args):
    r = _topics(bridge, args)
    defs = []
    for ty in r["types"]:
        try:
            defs.append(bridge.graph.message_class(ty)._full_text)
        except LookupError:
            defs.append("")
    r["typedefs_full_text"] = defs
    return r


HANDLERS = {
    "topics": _topics, "topic_type": _topic_type, "topics_for_type": _topics_for_type, "services": _services,
    "service_type": _service_type, "nodes": _nodes, "publishers": _lookup(0, "topic"),
    "subscribers": _lookup(1, "topic"), "service_providers": _lookup(2, "service"), "get_param": _get_param,
    "set_param": _set_param, "has_param": _has_param, "delete_param": _delete_param,
    "get_param_names": _param_names, "search_param": _search_param, "get_time": _get_time,
    "message_details": _message_details, "topics_and_raw_types": _topics_and_raw_types,
}
