"""The bridge's options, validated once (docs/design.md "Configuration"). Shared by ``python -m unity_bridge`` and the
rospy node (``~address``, ``~port``, ...). No ROS imports."""
import dataclasses
import ipaddress


@dataclasses.dataclass
class BridgeConfig:
    address: str = "127.0.0.1"        # interface to bind; rosbridge_suite ignores its `address`, we don't
    port: int = 9090                  # rosbridge's and ROS#'s default
    token: str = ""                   # shared secret; "" = no authentication
    topics_glob: tuple = ()           # allow-lists of fnmatch globs; empty = everything
    services_glob: tuple = ()
    params_glob: tuple = ()
    max_frame_bytes: int = 10_000_000  # rosbridge's max_message_size default (10 MB)
    max_clients: int = 32
    client_service_timeout_s: float = 10.0  # a ROS call forwarded to a client-advertised service
    service_call_timeout_s: float = 10.0    # a client's call_service to a ROS service
    default_queue_length: int = 100   # per-subscription bound when the client asks for queue_length 0
    control_queue_length: int = 1000  # per-client bound on status/service frames
    max_pending_calls: int = 64       # per client, call_service in flight
    max_inbound_backlog: int = 1000   # per client, frames waiting for a slow (registration) op
    max_inbound_rate_hz: float = 2000.0  # per client, messages a second on average; 0 = no bound (inbound_rate.py)
    inbound_burst: int = 200          # per client, messages that may come back to back within that rate
    client_count_topic: str = "/client_count"  # std_msgs/Int32, latched, as rosbridge; "" = off
    ping_interval_s: float = 20.0     # websocket keep-alive; 0 = off
    stalled_client_timeout_s: float = 10.0  # drop a client whose socket has not drained this long; 0 = off
    tcp_quickack: bool = True         # ACK every read at once (clients with Nagle on, transport.py)
    direct_write: bool = True         # an idle client's frame is written by the thread that made it
    direct_read: bool = True          # a client's message is handled as it is read, not via a task
    cpu_affinity: str = "auto"        # "auto" = one CPU (the last one allowed), "2" or "2,3" = those, "off" = any
    web: bool = True                  # plain HTTP GETs on the port get the browser lab (docs/browser.md)
    replay_window_s: float = 1.0      # a new topic's first messages reach ROS subscribers connecting this late
    tcp_endpoint_port: int = 0        # ROS-TCP-Connector endpoint (tcp_endpoint/); 0 = off, its default is 10000

    def validate(self, source="unity_bridge"):
        """Raises ValueError naming the option (and ``source``, e.g. the node name) for a bad value."""
        def bad(key, why):
            raise ValueError(f"{source}: {key}: {why}")
        try:
            if self.address not in ("", "localhost"):
                ipaddress.ip_address(self.address)
        except ValueError:
            bad("address", f"{self.address!r} is not an IP address (use e.g. 127.0.0.1, 0.0.0.0 or an "
                           "interface's address)")
        if not isinstance(self.port, int) or not 0 <= self.port <= 65535:
            bad("port", f"must be an integer 0..65535 (0 = any free port), got {self.port!r}")
        for key in ("max_frame_bytes", "max_clients", "default_queue_length", "control_queue_length",
                    "max_pending_calls", "max_inbound_backlog", "inbound_burst"):
            v = getattr(self, key)
            if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                bad(key, f"must be a positive integer, got {v!r}")
        if isinstance(self.max_inbound_rate_hz, bool) or not isinstance(self.max_inbound_rate_hz, (int, float)) \
                or not self.max_inbound_rate_hz >= 0 or self.max_inbound_rate_hz == float("inf"):
            bad("max_inbound_rate_hz", f"must be a number of messages a second >= 0 (0 = no bound), got "
                                       f"{self.max_inbound_rate_hz!r}")
        for key in ("client_service_timeout_s", "service_call_timeout_s"):
            v = getattr(self, key)
            if not isinstance(v, (int, float)) or not v > 0:
                bad(key, f"must be a positive number of seconds, got {v!r}")
        for key in ("ping_interval_s", "replay_window_s", "stalled_client_timeout_s"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
                bad(key, f"must be a number of seconds >= 0 (0 = off), got {v!r}")
        for key in ("topics_glob", "services_glob", "params_glob"):
            v = getattr(self, key)
            if isinstance(v, str):
                v = parse_globs(v)
            if not all(isinstance(p, str) for p in v):
                bad(key, f"must be a list of glob strings, got {v!r}")
            setattr(self, key, tuple(v))
        for key in ("tcp_quickack", "direct_write", "direct_read", "web"):
            if not isinstance(getattr(self, key), bool):
                bad(key, f"must be true or false, got {getattr(self, key)!r}")
        try:
            cpus_from_text(self.cpu_affinity)
        except ValueError as e:
            bad("cpu_affinity", str(e))
        if not isinstance(self.token, str):
            bad("token", "must be a string")
        if (not isinstance(self.tcp_endpoint_port, int) or isinstance(self.tcp_endpoint_port, bool)
                or not 0 <= self.tcp_endpoint_port <= 65535):
            bad("tcp_endpoint_port", f"must be an integer 1..65535 (0 = off), got {self.tcp_endpoint_port!r}")
        if self.tcp_endpoint_port and self.port and self.tcp_endpoint_port == self.port:
            bad("tcp_endpoint_port", f"{self.tcp_endpoint_port} is also the websocket's port")
        if self.tcp_endpoint_port and self.token:
            bad("tcp_endpoint_port", "ROS-TCP-Connector has no way to present a token, so the endpoint would be "
                                     "open while the websocket is not: leave token empty to use it (bind "
                                     "address and allow-lists still apply)")
        return self


def parse_globs(text):
    """rosbridge writes allow-lists as "['/a/*', '/b']"; also accept "/a/*,/b" and "/a/* /b"."""
    if isinstance(text, (list, tuple)):
        return [str(p) for p in text]
    text = (text or "").strip().strip("[]")
    parts = [p.strip().strip("'\"") for p in text.replace(",", " ").split()]
    return [p for p in parts if p]


def cpus_from_text(text):
    """``cpu_affinity`` -> None (leave the scheduler free: "", "off", "none"), "auto", or a set of CPU ids
    ("2", "2,3", "0-3"). ValueError naming the problem otherwise."""
    if not isinstance(text, str):
        raise ValueError(f"must be 'auto', 'off' or CPU ids like '2' or '2,3', got {text!r}")
    t = text.strip().lower()
    if t in ("", "off", "none", "false"):
        return None
    if t == "auto":
        return "auto"
    cpus = set()
    for part in t.replace(" ", ",").split(","):
        if not part:
            continue
        lo, dash, hi = part.partition("-")
        if not lo.isdigit() or (dash and not hi.isdigit()):
            raise ValueError(f"must be 'auto', 'off' or CPU ids like '2' or '2,3' or '0-3', got {text!r}")
        cpus.update(range(int(lo), int(hi if dash else lo) + 1))
    if not cpus:
        raise ValueError(f"names no CPU: {text!r}")
    return cpus
