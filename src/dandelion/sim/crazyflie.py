"""Run software Crazyflies standalone, without ROS, until interrupted.

    python -m dandelion.sim.crazyflie --count 3 --base-port 19850

Prints one line per drone with its URI, then a status line every --status-period seconds. Ctrl-C (or
SIGTERM) stops it cleanly. cflib connects with ``udp://127.0.0.1:<port>`` (and finds the drones with
``cflib.crtp.scan_interfaces()`` on the default ports 19850-19859).
"""
import argparse
import logging
import signal
import sys
import threading

from .buzzer import FIRMWARES
from .server import DEFAULT_BASE_PORT, SimServer


def parse_positions(text: str, n: int):
    """'x,y,z;x,y,z;...' (m) for n drones."""
    rows = [r for r in text.split(";") if r.strip()]
    if len(rows) != n:
        raise ValueError(f"--positions: {len(rows)} positions given for {n} drones")
    out = []
    for r in rows:
        try:
            v = [float(x) for x in r.split(",")]
        except ValueError:
            raise ValueError(f"--positions: {r!r} is not 'x,y,z'") from None
        if len(v) != 3:
            raise ValueError(f"--positions: {r!r} is not 'x,y,z'")
        out.append(v)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dandelion.sim.crazyflie", description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=1, help="number of drones (default 1)")
    ap.add_argument("--ids", default=None, help="comma-separated drone ids (default 1..count), names cf<id>")
    ap.add_argument("--base-port", type=int, default=DEFAULT_BASE_PORT, help="UDP port of the first drone")
    ap.add_argument("--host", default="127.0.0.1", help="address to bind (0.0.0.0 for other hosts)")
    ap.add_argument("--positions", default=None, help="initial positions 'x,y,z;x,y,z;...' in m")
    ap.add_argument("--physics-hz", type=float, default=500.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--firmware", choices=FIRMWARES, default="stock",
                    help="stock: Bitcraze's buzzer deck (sound.*, 10 ms tick); dandelion: the modified firmware's "
                         "vibro.freq/vibro.duty, applied at once (docs/sim.md)")
    ap.add_argument("--status-period", type=float, default=5.0, help="seconds between status lines (0: none)")
    ap.add_argument("--log-level", default="WARNING")
    ap.add_argument("--normal-priority", action="store_true",
                    help="leave the physics thread at normal priority (default: SCHED_FIFO 10, else nice -10)")
    a = ap.parse_args(argv)
    logging.basicConfig(level=getattr(logging, a.log_level.upper(), logging.WARNING),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        ids = [int(x) for x in a.ids.split(",")] if a.ids else None
        count = None if ids else a.count
        n = len(ids) if ids else a.count
        pos = parse_positions(a.positions, n) if a.positions else None
        srv = SimServer(count, ids=ids, base_port=a.base_port, host=a.host, initial_positions=pos,
                        physics_hz=a.physics_hz, seed=a.seed, firmware=a.firmware, elevate=not a.normal_priority)
        srv.start()
    except (ValueError, OSError) as exc:
        print(f"sim: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        for name, uri in zip(srv.names, srv.uris):
            print(f"{name} {uri}", flush=True)
        while not stop.wait(a.status_period if a.status_period > 0 else 3600):
            print(srv.status_line(), flush=True)
    finally:
        srv.stop()
        print(f"sim: stopped after {srv.stats.ticks} ticks, {srv.stats.deadline_misses} deadline misses",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
