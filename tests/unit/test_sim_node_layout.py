"""The sim node's drone layout from its params or from Crazyswarm-style crazyflies.yaml (no master)."""
import os

import pytest

from dandelion.ros.sim_node import sim_layout

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_layout_from_crazyflies_yaml_matches_the_driver_uris():
    from dandelion.drivers.config import SIM_URI_TEMPLATE, load_crazyflies
    path = os.path.join(ROOT, "config", "crazyflies.yaml")
    ids, pos, ports, base = sim_layout({"config": path, "base_port": 21000})
    cfg = load_crazyflies(path, uri_template=SIM_URI_TEMPLATE, base_port=21000)
    assert ids == [c.id for c in cfg.crazyflies]
    assert pos == [list(c.initial_position_m) for c in cfg.crazyflies]
    # The sim listens exactly where the driver will connect.
    assert [f"udp://127.0.0.1:{p}" for p in ports] == cfg.uris


def test_free_ports_with_crazyflies_yaml():
    # base_port 0 keeps the file's drones and positions but binds free ports (the URIs go out as ~uris).
    path = os.path.join(ROOT, "config", "sim", "crazyflies_3.yaml")
    ids, pos, ports, base = sim_layout({"config": path, "base_port": 0})
    assert (ids, ports, base) == ([1, 2, 3], None, 0)
    assert pos == [[0.0, 0.3, 0.0], [0.0, 0.0, 0.0], [0.0, -0.3, 0.0]]
    for bad in (-1, 65536):
        with pytest.raises(ValueError, match="base_port must be 0 \\(free ports\\) or a UDP port"):
            sim_layout({"config": path, "base_port": bad})


def test_layout_from_params_and_bad_params(tmp_path):
    assert sim_layout({"count": 2}) == ([1, 2], None, None, 19850)
    assert sim_layout({"ids": [4, 7], "base_port": 0})[0] == [4, 7]
    with pytest.raises(ValueError, match="count"):
        sim_layout({"count": 0})
    bad = tmp_path / "cf.yaml"
    bad.write_text("crazyflies:\n  - {id: 1, channel: 80, initialPosition: [0, 0], uri: 'udp://127.0.0.1:1'}\n")
    with pytest.raises(ValueError, match="initialPosition"):
        sim_layout({"config": str(bad)})
    radio = tmp_path / "radio.yaml"
    radio.write_text("crazyflies:\n  - {id: 1, channel: 80, initialPosition: [0, 0, 0], "
                     "uri: 'radio://0/80/2M/E7E7E7E701'}\n")
    with pytest.raises(ValueError, match="udp"):
        sim_layout({"config": str(radio)})
