"""Names as clients send them (docs/rosbridge-protocol.md "Names"): both type forms, relative names, allow-lists."""
import fnmatch


def ros1_type(type_name):
    """'geometry_msgs/msg/PoseStamped' (ROS 2 form, ROS#'s default) -> 'geometry_msgs/PoseStamped';
    'std_srvs/srv/Trigger' -> 'std_srvs/Trigger'; 'pkg/Type' unchanged. Raises ValueError for text that
    is no type name at all."""
    if not isinstance(type_name, str) or not type_name:
        raise ValueError(f"type must be a non-empty string like 'pkg/Type', got {type_name!r}")
    parts = type_name.strip("/").split("/")
    if len(parts) == 3 and parts[1] in ("msg", "srv", "action"):
        parts = [parts[0], parts[2]]
    if len(parts) != 2 or not all(parts) or not all(p.replace("_", "").isalnum() for p in parts):
        raise ValueError(f"{type_name!r} is not a ROS type name (pkg/Type or pkg/msg/Type)")
    return "/".join(parts)


def resolve_name(name):
    """A topic or service name as the client sent it -> the global name the bridge uses on the master.
    Relative names ('rosapi/topics', as roslibjs sends) are taken relative to '/', like rosbridge."""
    if not isinstance(name, str) or not name.strip("/"):
        raise ValueError(f"name must be a non-empty string, got {name!r}")
    if name.startswith("~"):
        raise ValueError(f"private names are not allowed: {name!r}")
    if not name.startswith("/"):
        name = "/" + name
    if name != "/" and name.endswith("/"):
        name = name.rstrip("/")
    for ch in name:
        if not (ch.isalnum() or ch in "/_"):
            raise ValueError(f"{name!r} is not a valid ROS name (letters, digits, '_' and '/')")
    return name


class GlobList:
    """An allow-list of fnmatch globs ('*' matches across '/', as rosbridge's topics_glob). Empty list or
    ['*'] allows everything."""

    def __init__(self, patterns=()):
        self.patterns = [p for p in (patterns or []) if p]
        self.open = not self.patterns or "*" in self.patterns

    def allows(self, name):
        return self.open or any(fnmatch.fnmatchcase(name, p) for p in self.patterns)

    def __repr__(self):
        return f"GlobList({self.patterns!r})"
