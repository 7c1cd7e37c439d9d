"""Entry point: ``python -m unity_bridge [--address A --port P ...]`` and the ``unity_bridge`` rospy node
(launch/bridge.launch). Options come from ~private params (launch files) and the command line (which wins).
Starts a rospy node (the adapter needs a master), then serves the websocket until shutdown."""
import argparse
import asyncio
import concurrent.futures
import gc
import logging
import os
import signal
import sys
import threading

from .config import BridgeConfig, cpus_from_text, parse_globs

log = logging.getLogger("unity_bridge")


def flag(text):
    """A boolean option: true/false, yes/no, on/off, 1/0 (argparse's type=bool takes "false" as True)."""
    if isinstance(text, bool):
        return text
    t = str(text).strip().lower()
    if t in ("true", "yes", "on", "1"):
        return True
    if t in ("false", "no", "off", "0"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


OPTIONS = [  # (name, type, help)
    ("address", str, "interface to bind (default 127.0.0.1; 0.0.0.0 = all)"),
    ("port", int, "TCP port (default 9090; 0 = any free port, printed on stdout)"),
    ("token", str, "shared secret clients must present (auth op, or ?token= in the URL)"),
    ("topics_glob", str, "allowed topics, e.g. \"['/dandelion/*', '/unity/*']\""),
    ("services_glob", str, "allowed services (globs)"),
    ("params_glob", str, "allowed parameters (globs)"),
    ("max_frame_bytes", int, "largest accepted message in bytes"),
    ("max_clients", int, "most clients connected at once"),
    ("client_service_timeout_s", float, "how long a ROS caller waits for a client-advertised service"),
    ("service_call_timeout_s", float, "how long a client's call_service waits for a ROS service"),
    ("default_queue_length", int, "per-subscription bound when the client asks for queue_length 0"),
    ("max_inbound_rate_hz", float, "most messages a second one client may send on average; faster, its socket "
                                   "is read less often and TCP slows it down, nothing is dropped (0 = no bound)"),
    ("inbound_burst", int, "messages one client may send back to back within that rate"),
    ("client_count_topic", str, "std_msgs/Int32 topic with the number of clients ('' = off)"),
    ("ping_interval_s", float, "websocket keep-alive ping period (0 = off)"),
    ("stalled_client_timeout_s", float, "drop a client whose socket has not drained for this long (it stopped "
                                        "reading; 0 = off)"),
    ("tcp_quickack", flag, "acknowledge every TCP read at once (for clients that leave Nagle on; "
                           "true/false)"),
    ("direct_write", flag, "write a frame for an idle client from the thread that made it, not via the "
                           "event loop (lower latency; true/false)"),
    ("direct_read", flag, "handle a client's message as it is read, without waking a task for it "
                          "(lower latency; true/false)"),
    ("web", flag, "serve the browser lab page to plain HTTP GETs on the same port (true/false)"),
    ("replay_window_s", float, "a new topic's messages of its first N seconds also reach ROS subscribers "
                               "that connect within them (0 = off)"),
    ("tcp_endpoint_port", int, "also serve Unity's ROS-TCP-Connector on this TCP port (its default: 10000; "
                               "0 = off, the default)"),
    ("cpu_affinity", str, "CPUs the bridge runs on: auto (one: the last allowed), ids like 3 or 2,3, or off "
                          "(any; the scheduler moves it)"),
]


def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m unity_bridge", description="rosbridge v2 server for ROS#, "
                                "roslibjs and roslibpy clients (see docs/bridge.md)")
    for name, typ, help_text in OPTIONS:
        p.add_argument("--" + name.replace("_", "-"), dest=name, type=typ, default=None, help=help_text)
    p.add_argument("--name", default="unity_bridge", help="ROS node name (two bridges on one master need "
                   "different names: a second node of the same name shuts the first down)")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    return p.parse_args(argv)


def build_config(args, get_param):
    """CLI value, else ~param, else the default. ``get_param(name, default)`` reads private params."""
    cfg = BridgeConfig()
    for name, typ, _ in OPTIONS:
        v = getattr(args, name)
        if v is None:
            v = get_param("~" + name, None)
        if v is None:
            continue
        if name.endswith("_glob"):
            v = tuple(parse_globs(v))
        elif typ is flag:
            try:
                v = flag(v)
            except argparse.ArgumentTypeError:
                pass  # validate() names the option and the bad value
        elif typ is float and isinstance(v, int):
            v = float(v)
        elif typ is str and not isinstance(v, str):
            v = str(v)
        setattr(cfg, name, v)
    return cfg.validate("unity_bridge")


def apply_cpu_affinity(text):
    """Pin every thread of this process (and so every thread it starts later) to the CPUs ``text`` names
    (config.cpus_from_text; "auto" = the last CPU this process may use). The event loop and rospy's receive
    threads hand each message to each other; on one core that takes 0.1 ms less at the idle median and 30 %
    less CPU (measured; most likely a warm cache and no idle core to wake: docs/bridge.md "CPU affinity").
    Returns what was done, for the log; never raises: a CPU this machine lacks is a warning."""
    want = cpus_from_text(text)
    if want is None or not hasattr(os, "sched_setaffinity"):
        return None
    allowed = os.sched_getaffinity(0)
    cpus = {max(allowed)} if want == "auto" else want & allowed
    if not cpus:
        log.warning("cpu_affinity %s: none of these CPUs is available here (allowed: %s); not pinned",
                    text, _cpu_list(allowed))
        return None
    if want != "auto" and want - allowed:
        log.warning("cpu_affinity %s: CPUs %s are not available here; using %s", text,
                    _cpu_list(want - allowed), _cpu_list(cpus))
    if cpus == allowed:
        return None
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]  # every thread rospy has started so far
    except OSError:
        tids = [0]  # no /proc: this thread, and the threads it starts from now on
    for tid in tids:
        try:
            os.sched_setaffinity(tid, cpus)
        except OSError:
            pass  # a thread that just ended
    return f"pinned to CPU {_cpu_list(cpus)} of {_cpu_list(allowed)} (cpu_affinity {text}; off = any CPU)"


def _cpu_list(cpus):
    return ",".join(str(c) for c in sorted(cpus))


class _ListenError(Exception):
    """(where, the OSError): a second listening socket could not be opened."""


def main(argv=None):
    import rospy  # only the entry point and the adapter touch rospy

    from .protocol.core import Bridge
    from .ros_adapter import ClientCountPublisher, RospyGraph
    from .tcp_endpoint.endpoint import Endpoint
    from .tcp_endpoint.server import TcpEndpointServer
    from .transport import WebsocketServer

    argv = rospy.myargv(sys.argv if argv is None else argv)[1:]
    args = parse_args(argv)
    rospy.init_node(args.name, disable_signals=True)  # a launch file's name:= remap wins over this
    # A rospy thread with a message waits for the GIL up to the switch interval (5 ms by default) while the
    # event loop is busy; 0.5 ms keeps that wait below the latencies the bridge is measured on.
    sys.setswitchinterval(0.0005)
    import faulthandler
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # `kill -USR1 <pid>`: every thread's stack
    # rospy's logging config disables loggers that existed before init_node; ours logs to stderr.
    log.disabled = False
    log.setLevel(getattr(logging, args.log_level.upper()))
    if not log.handlers:
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("[%(levelname)s] [unity_bridge] %(message)s"))
        log.addHandler(h)
        log.propagate = False
    try:
        cfg = build_config(args, rospy.get_param)
    except ValueError as e:
        rospy.logfatal(str(e))
        print(str(e), file=sys.stderr)
        return 2
    pinned = apply_cpu_affinity(cfg.cpu_affinity)
    if pinned:
        log.info("%s", pinned)

    pool = concurrent.futures.ThreadPoolExecutor(max_workers=32, thread_name_prefix="bridge")

    def spawn(fn):
        def run():
            try:
                fn()
            except Exception:
                log.exception("bridge worker failed")
        pool.submit(run)

    graph = RospyGraph(replay_window_s=cfg.replay_window_s)
    count = ClientCountPublisher(cfg.client_count_topic)
    bridge = Bridge(graph, cfg, spawn=spawn, on_client_count=count)
    count(0)
    endpoint = Endpoint(graph, cfg, spawn=spawn) if cfg.tcp_endpoint_port else None

    async def serve():
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, stop.set)
            except (RuntimeError, ValueError):
                pass
        def on_ros_shutdown():
            if not loop.is_closed():  # rospy also runs this after asyncio.run returned (our own shutdown)
                loop.call_soon_threadsafe(stop.set)
        rospy.on_shutdown(on_ros_shutdown)
        server = await WebsocketServer(bridge, cfg).start()
        rospy.set_param("~bound_port", server.port)  # with port 0 (tests): the port actually taken
        where = f"ws://{cfg.address}:{server.port}"
        tcp = None
        if endpoint is not None:
            try:
                tcp = await TcpEndpointServer(endpoint, cfg).start()
            except OSError as e:
                server.close()
                raise _ListenError(f"{cfg.address}:{cfg.tcp_endpoint_port} (tcp_endpoint_port)", e) from None
            rospy.set_param("~tcp_endpoint_bound_port", tcp.port)
            rospy.loginfo("unity_bridge: ROS-TCP-Connector endpoint on %s:%d", cfg.address, tcp.port)
            print(f"unity_bridge: ROS-TCP-Connector endpoint on {cfg.address}:{tcp.port}", flush=True)
        rospy.loginfo("unity_bridge: listening on %s%s", where, " (token required)" if cfg.token else "")
        print(f"unity_bridge: listening on {where}", flush=True)  # last: everything is up (tests wait for it)
        # Everything made so far (rospy, genpy classes, websockets) lives as long as the process: move it out
        # of the collector's generations, so a collection walks only what clients create (CPython's gc.freeze,
        # meant for exactly this: shorter, rarer pauses in a long-running server).
        gc.collect()
        gc.freeze()
        await stop.wait()
        server.close()
        if tcp is not None:
            await tcp.close()
        await server.server.wait_closed()

    try:
        asyncio.run(serve())
    except _ListenError as e:
        msg = f"unity_bridge: cannot listen on {e.args[0]}: {e.args[1]}"
        rospy.logfatal(msg)
        print(msg, file=sys.stderr)
        return 1
    except OSError as e:
        msg = f"unity_bridge: cannot listen on {cfg.address}:{cfg.port}: {e}"
        rospy.logfatal(msg)
        print(msg, file=sys.stderr)
        return 1
    finally:
        for s in list(bridge.sessions.values()):
            bridge.close_session(s)
        if endpoint is not None:
            for c in list(endpoint.connections.values()):
                endpoint.close(c)
        pool.shutdown(wait=False, cancel_futures=True)
        rospy.signal_shutdown("unity_bridge stopped")
    return 0
