"""CflibSwarm: every drone of a SwarmConfig, one cflib link each (docs/driver.md "The driver").

Connects in parallel through cflib's Swarm; one scheduler thread (monotonic clock) serves every drone: the
100 Hz tick (CflibDrone.tick) and the vibration gate edges. Events go to listeners and to ``events``.
"""
import logging
import queue
import threading
import time
from typing import Callable, Dict, List

from dandelion.drivers.base import DroneSwarm, HealthEvent, LinkState
from dandelion.drivers.cflib_drone import CflibDrone
from dandelion.drivers.config import DriverSettings, SwarmConfig
from dandelion.drivers.crazyflie import CrazyflieFactory, init_cflib
from dandelion.drivers.scheduler import SchedulerThread
from dandelion.warning_filters import import_cflib

log = logging.getLogger(__name__)


class _BuiltDrones:
    """cflib Swarm factory handing out our already-built drones (Swarm(uris, factory=...))."""

    def __init__(self, by_uri):
        self.by_uri = by_uri

    def construct(self, uri):
        return self.by_uri[uri]


class CflibSwarm(DroneSwarm):
    """Every drone of a SwarmConfig, one cflib link each; events go to listeners and to `events` (a queue).
    ``factory.construct(uri)`` makes each drone's Crazyflie (default: CrazyflieFactory(settings.toc_cache_dir))."""

    def __init__(self, config: SwarmConfig, settings: DriverSettings = DriverSettings(),
                 clock: Callable[[], float] = time.monotonic, factory=None):
        init_cflib()
        self.config, self.settings, self.clock = config, settings, clock
        self.events: "queue.Queue[HealthEvent]" = queue.Queue(maxsize=10000)
        self._listeners: List[Callable] = []
        self.sched = SchedulerThread(clock)
        factory = factory if factory is not None else CrazyflieFactory(settings.toc_cache_dir)
        self.drones: Dict[str, CflibDrone] = {
            c.name: CflibDrone(c, settings, self.sched, self._dispatch, clock, factory) for c in config.crazyflies}
        self.connect_time_s = None
        self._tick = self.sched.every(1.0 / max(settings.setpoint_rate_hz, settings.extpos_rate_hz,
                                                1.0 / settings.watchdog_period_s), self._tick_all)

    def add_listener(self, listener):
        self._listeners.append(listener)

    def _dispatch(self, ev: HealthEvent):
        (log.info if ev.severity == "info" else log.warning)("%s", ev)
        try:
            self.events.put_nowait(ev)
        except queue.Full:
            pass
        for fn in list(self._listeners):
            try:
                fn(ev)
            except Exception:
                log.exception("swarm event listener failed on %s", ev)

    def _tick_all(self):
        now = self.clock()
        for d in self.drones.values():
            try:
                d.tick(now)
            except Exception:  # one drone's trouble must not stop the others' keep-alive
                log.exception("%s: tick failed", d.name)

    def connect(self) -> Dict[str, bool]:
        """Connect all drones in parallel through cflib's Swarm; bounded by connect+params timeouts."""
        Swarm = import_cflib("cflib.crazyflie.swarm").Swarm
        by_uri = {d.uri: d for d in self.drones.values()}
        result = {}
        t0 = self.clock()

        def one(drone):
            result[drone.name] = drone.connect()
        Swarm(list(by_uri), factory=_BuiltDrones(by_uri)).parallel(one)
        self.connect_time_s = self.clock() - t0
        return {n: result.get(n, False) for n in self.drones}

    def reconnect(self, states=(LinkState.FAILED, LinkState.LOST)) -> Dict[str, bool]:
        """Try again, in parallel, the drones whose link is in `states` (cflib never reconnects by itself)."""
        todo = [d for d in self.drones.values() if d.monitor.link_state in states]
        result = {}

        def one(d):
            result[d.name] = d.connect()
        threads = [threading.Thread(target=one, args=(d,), daemon=True) for d in todo]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        return result

    def wait_for_pose(self, timeout_s: float = 5.0, names=None) -> bool:
        """True once every selected drone has logged a pose (bounded wait)."""
        deadline = self.clock() + timeout_s
        names = self._select(names)
        while self.clock() < deadline:
            if all(self.drones[n].pose() is not None for n in names):
                return True
            time.sleep(0.02)
        return False

    def close(self) -> None:
        self._tick.cancel()
        threads = [threading.Thread(target=d.close, daemon=True) for d in self.drones.values()]
        for t in threads:
            t.start()
        for t in threads:
            t.join(5.0)
        self.sched.stop()
