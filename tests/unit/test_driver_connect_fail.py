"""The real cflib against sockets that are not Crazyflies: nothing listening (connection refused) and a
peer that never answers (cflib would wait forever; our connect timeout bounds it). Neither raises; both
are reported as connect_failed events and the drone refuses commands instead of crashing."""
import socket
import time

import pytest

from dandelion.drivers.base import HealthEventKind, LinkState
from dandelion.drivers.cflib_driver import CflibSwarm
from dandelion.drivers.config import DriverSettings, load_crazyflies


@pytest.fixture
def ports():
    hung = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    hung.bind(("127.0.0.1", 0))
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    free = probe.getsockname()[1]
    probe.close()
    yield free, hung.getsockname()[1]
    hung.close()


def test_refused_and_silent_peers_fail_within_the_timeout(ports):
    free, hung = ports
    cfg = load_crazyflies("test", data={"crazyflies": [
        {"id": 1, "channel": 80, "initialPosition": [0, 0, 0], "uri": f"udp://127.0.0.1:{free}"},
        {"id": 2, "channel": 80, "initialPosition": [0, 0, 0], "uri": f"udp://127.0.0.1:{hung}"}]})
    swarm = CflibSwarm(cfg, DriverSettings(connect_timeout_s=1.0))
    try:
        t0 = time.monotonic()
        assert swarm.connect() == {"cf1": False, "cf2": False}
        # Bounded: 1 s timeout + cflib's close (joins its thread for up to 1 s); generous margin, no timing claim.
        assert time.monotonic() - t0 < 20
        events = []
        while not swarm.events.empty():
            events.append(swarm.events.get())
        kinds = {(e.drone, e.kind) for e in events}
        assert ("cf1", HealthEventKind.CONNECT_FAILED) in kinds and ("cf2", HealthEventKind.CONNECT_FAILED) in kinds
        assert any("not ready within 1.0 s" in e.message for e in events if e.drone == "cf2")
        for d in swarm.drones.values():
            assert d.health().link_state is LinkState.FAILED and d.health().summary == "link_failed"
            res = d.takeoff(0.5, 2.0)
            assert not res and not res.ignored and "link failed" in res.message
            assert d.send_setpoint((0, 0, 0.5)) is False
            assert d.set_vibration(True, 100.0) == "unavailable"
            d.emergency_stop()  # must not raise on a dead link
    finally:
        swarm.close()
