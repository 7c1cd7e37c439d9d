"""One process per radio, the pure parts: which drones a process of radio k serves (the crazyflie node and the
sim alike), the checks on ~radio / ~n_radios, and the sim processes' ports (no master, no sockets)."""
import os

import pytest

from dandelion.config import ConfigError
from dandelion.drivers.config import SIM_URI_TEMPLATE, load_crazyflies, radio_channels, select_radio
from dandelion.ros.sim_node import sim_layout

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TEN = os.path.join(ROOT, "config", "sim", "crazyflies_10.yaml")
THREE = os.path.join(ROOT, "config", "sim", "crazyflies_3.yaml")


def test_a_radio_process_serves_the_drones_of_its_channel():
    cfg = load_crazyflies(TEN)
    assert radio_channels(cfg) == {0: 80, 1: 90}
    assert select_radio(cfg, None) is cfg and select_radio(cfg, "") is cfg      # unset: every drone, as before
    r0, r1 = select_radio(cfg, 0, 2), select_radio(cfg, 1, 2)
    assert r0.names == ["cf1", "cf2", "cf3", "cf4", "cf5"] and r1.names == ["cf6", "cf7", "cf8", "cf9", "cf10"]
    assert {c.hand for c in r0.crazyflies} == {"right"} and {c.hand for c in r1.crazyflies} == {"left"}
    # The radio URIs keep their dongle: radio k's drones fly on Crazyradio k.
    assert all(u.startswith("radio://1/90/") for u in r1.uris)
    # Every drone is served by exactly one of the processes.
    assert sorted(r0.names + r1.names) == sorted(cfg.names)


def test_bad_radio_and_n_radios_are_refused_naming_the_problem():
    cfg = load_crazyflies(TEN)
    with pytest.raises(ConfigError, match="radio: no drone of .*crazyflies_10.yaml uses radio 2 "
                                          r"\(radios 0 = channel 80, 1 = channel 90\)"):
        select_radio(cfg, 2)
    for bad in (-1, "0", True, 1.0):
        with pytest.raises(ConfigError, match="radio: must be an integer >= 0"):
            select_radio(cfg, bad)
    # A launch starting fewer processes than the file has radios would leave drones unserved.
    with pytest.raises(ConfigError, match=r"n_radios: 1 processes started, but .* on 2 radio\(s\) \(channels 80, "
                                          r"90\): set n_radios:=2"):
        select_radio(cfg, 0, 1, "/crazyflie_radio0")
    with pytest.raises(ConfigError, match="^/crazyflie_radio0: n_radios: must be an integer >= 1"):
        select_radio(cfg, 0, 0, "/crazyflie_radio0")
    with pytest.raises(ConfigError, match="n_radios: 2 processes started"):
        select_radio(load_crazyflies(THREE), 0, 2)


def test_sim_processes_of_two_radios_never_share_a_port():
    layouts = [sim_layout({"config": TEN, "base_port": 21000, "radio": k, "n_radios": 2}) for k in (0, 1)]
    (ids0, pos0, ports0, _), (ids1, pos1, ports1, _) = layouts
    assert (ids0, ids1) == ([1, 2, 3, 4, 5], [6, 7, 8, 9, 10])
    assert not set(ports0) & set(ports1)
    # ... and each listens exactly where that radio's crazyflie node connects (base_port + index in the file).
    cfg = load_crazyflies(TEN, uri_template=SIM_URI_TEMPLATE, base_port=21000)
    assert [f"udp://127.0.0.1:{p}" for p in ports0 + ports1] == cfg.uris
    assert pos1[0] == [0.0, 0.15, 0.0]
    # Free ports: each process binds its own; only the drones are chosen here.
    ids, _, ports, base = sim_layout({"config": TEN, "base_port": 0, "radio": 1})
    assert (ids, ports, base) == ([6, 7, 8, 9, 10], None, 0)
    assert sim_layout({"config": TEN, "radio": ""})[0] == list(range(1, 11))
    with pytest.raises(ValueError, match="~radio needs ~config"):
        sim_layout({"count": 3, "radio": 0})
    with pytest.raises(ConfigError, match="uses radio 3"):
        sim_layout({"config": TEN, "radio": 3})
