"""Fixtures of the unit tests that run software Crazyflies against the real cflib."""
import pytest

from dandelion.sim.server import SimServer


@pytest.fixture
def sim():
    """sim(count, **SimServer kwargs) -> a started SimServer on free ports; every one is stopped after."""
    servers = []

    def make(count=1, **kw):
        kw.setdefault("base_port", 0)
        s = SimServer(count, **kw).start()
        servers.append(s)
        return s
    try:
        yield make
    finally:
        for s in servers:
            s.stop()
