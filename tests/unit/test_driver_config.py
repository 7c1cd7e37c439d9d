"""crazyflies.yaml loader: Crazyswarm's keys, URIs built the Crazyswarm way, errors that name the key."""
import os

import pytest

from dandelion.config import ConfigError
from dandelion.drivers.config import (DriverSettings, SIM_URI_TEMPLATE, driver_base_port, load_crazyflies,
                                      with_uris)

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
DEFAULT = os.path.join(ROOT, "config", "crazyflies.yaml")


def drone(i, **kw):
    d = {"id": i, "channel": 80, "initialPosition": [0, 0.3 * i, 0], "type": "default", "finger": f"f{i}"}
    d.update(kw)
    return d


def load(*drones, **top):
    return load_crazyflies("cf.yaml", data=dict(crazyflies=list(drones), **top))


def test_default_file_three_drones_radio_uris():
    cfg = load_crazyflies(DEFAULT)
    assert cfg.names == ["cf1", "cf2", "cf3"]
    assert [c.finger for c in cfg.crazyflies] == ["index", "middle", "ring"]
    # Crazyswarm: radio://0/<channel>/2M/E7E7E7E7<id as two hex digits>
    assert cfg.uris == ["radio://0/80/2M/E7E7E7E701", "radio://0/80/2M/E7E7E7E702", "radio://0/80/2M/E7E7E7E703"]
    assert cfg.crazyflies[0].initial_position_m == (0.0, 0.3, 0.0)


def test_sim_override_one_port_per_drone_and_explicit_uri_wins():
    cfg = load_crazyflies(DEFAULT, uri_template=SIM_URI_TEMPLATE, base_port=20000)
    assert cfg.uris == ["udp://127.0.0.1:20000", "udp://127.0.0.1:20001", "udp://127.0.0.1:20002"]
    cfg = load(drone(10), drone(11, uri="udp://127.0.0.1:4242"), uri_template=SIM_URI_TEMPLATE)
    assert cfg.uris == ["udp://127.0.0.1:19850", "udp://127.0.0.1:4242"]
    assert load(drone(26)).uris == ["radio://0/80/2M/E7E7E7E71A"]


def test_free_ports_take_the_sims_uris_and_need_them():
    # base_port 0: the file's base stands in until the sim's URIs replace every drone's.
    base = driver_base_port(0, "/sim_crazyflies", "/crazyflie")
    assert base is None
    cfg = load_crazyflies(DEFAULT, uri_template=SIM_URI_TEMPLATE, base_port=base)
    sim = {"cf1": "udp://127.0.0.1:40001", "cf2": "udp://127.0.0.1:40007", "cf3": "udp://127.0.0.1:40003"}
    assert with_uris(cfg, sim, "/sim_crazyflies/uris").uris == list(sim.values())
    assert driver_base_port(21000, "", "/crazyflie") == 21000
    assert driver_base_port(None, "", "/crazyflie") is None
    # Without the sim's namespace nobody knows the ports: an error naming the node and the key.
    with pytest.raises(ConfigError, match=r"^/crazyflie: base_port: 0 \(free ports\) needs uris_from"):
        driver_base_port(0, "", "/crazyflie")


@pytest.mark.parametrize("drones, top, match", [
    ([drone(1), drone(1)], {}, r"crazyflies\[1\]\.id: duplicate id 1"),
    ([drone(1, channel=126)], {}, r"crazyflies\[0\]\.channel: must be <= 125"),
    ([drone(1, channel=-1)], {}, r"crazyflies\[0\]\.channel: must be >= 0"),
    ([drone(1, channel="80")], {}, r"crazyflies\[0\]\.channel: must be an integer"),
    ([drone(1, uri="http://x")], {}, r"crazyflies\[0\]\.uri: bad URI"),
    ([drone(1, uri="udp://127.0.0.1")], {}, r"crazyflies\[0\]\.uri: bad URI .*host>:<port>"),
    ([{"id": 1, "channel": 80}], {}, r"crazyflies\[0\]\.initialPosition: missing key"),
    ([{"channel": 80, "initialPosition": [0, 0, 0]}], {}, r"crazyflies\[0\]\.id: missing key"),
    ([drone(1, initialPosition=[0, 0])], {}, r"crazyflies\[0\]\.initialPosition: must be a list of 3"),
    ([drone(1, id=2.5)], {}, r"crazyflies\[0\]\.id: must be an integer"),
    ([drone(1, id=300)], {}, r"crazyflies\[0\]\.id: must be <= 255"),
    ([drone(1, colour="red")], {}, r"crazyflies\[0\]\.colour: unknown key"),
    ([drone(1)], {"uri_template": "udp://127.0.0.1:{prt}"}, r"uri_template: unknown field \{prt\}"),
    ([drone(1), drone(2)], {"uri_template": "udp://127.0.0.1:4000"}, r"crazyflies\[1\]\.uri: duplicate URI"),
    ([], {}, r"crazyflies: must be a non-empty list"),
    ([drone(1)], {"crazyfiles": []}, r"crazyfiles: unknown key"),
])
def test_errors_name_the_key(drones, top, match):
    with pytest.raises(ConfigError, match=match):
        load(*drones, **top)


def test_missing_list_and_file(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("uri_template: radio://0/{channel}/2M\n")
    with pytest.raises(ConfigError, match=r"c.yaml: crazyflies: missing key"):
        load_crazyflies(str(p))
    with pytest.raises(ConfigError, match="does not exist"):
        load_crazyflies(str(tmp_path / "nope.yaml"))


def test_driver_settings_validation():
    s = DriverSettings.from_dict("params", {"setpoint_rate_hz": 50, "toc_cache_dir": "/tmp/x"})
    assert s.setpoint_rate_hz == 50.0 and s.toc_cache_dir == "/tmp/x" and s.extpos_rate_hz == 100.0
    with pytest.raises(ConfigError, match=r"driver.setpoint_rate_hz: must be > 0"):
        DriverSettings.from_dict("params", {"setpoint_rate_hz": 0})
    with pytest.raises(ConfigError, match=r"driver.battery_critical_v: must be below"):
        DriverSettings.from_dict("params", {"battery_critical_v": 3.5})
    with pytest.raises(ConfigError, match=r"driver.pose_log_period_s: must be within"):
        DriverSettings.from_dict("params", {"pose_log_period_s": 0.001})
    with pytest.raises(ConfigError, match=r"driver.link_timout_s: unknown key"):
        DriverSettings.from_dict("params", {"link_timout_s": 1})
    with pytest.raises(ConfigError, match=r"driver.land_on_battery_critical: must be true or false"):
        DriverSettings.from_dict("params", {"land_on_battery_critical": 1})
    assert DriverSettings.from_dict("params", {"vibration_actuator": "stock"}).vibration_actuator == "stock"
    assert DriverSettings().vibration_actuator == "auto"
    with pytest.raises(ConfigError, match=r"driver.vibration_actuator: must be one of auto, stock, modified"):
        DriverSettings.from_dict("params", {"vibration_actuator": "dandelion"})
    with pytest.raises(ConfigError, match=r"driver.vibration_modified_min_hz: must be below"):
        DriverSettings.from_dict("params", {"vibration_modified_min_hz": 600.0})


def test_with_uris_replaces_by_name_and_validates():
    from dandelion.drivers.config import with_uris
    cfg = load_crazyflies(DEFAULT)
    out = with_uris(cfg, {"cf1": "udp://127.0.0.1:5001", "cf2": "udp://127.0.0.1:5002",
                          "cf3": "udp://127.0.0.1:5003"}, "/sim/uris")
    assert out.uris == ["udp://127.0.0.1:5001", "udp://127.0.0.1:5002", "udp://127.0.0.1:5003"]
    assert out.crazyflies[0].finger == "index"
    with pytest.raises(ConfigError, match=r"/sim/uris: cf3: no URI given"):
        with_uris(cfg, {"cf1": "udp://h:1", "cf2": "udp://h:2"}, "/sim/uris")
    with pytest.raises(ConfigError, match=r"/sim/uris: cf9: no such drone"):
        with_uris(cfg, {"cf1": "udp://h:1", "cf2": "udp://h:2", "cf3": "udp://h:3", "cf9": "udp://h:9"}, "/sim/uris")
    with pytest.raises(ConfigError, match=r"/sim/uris: cf2: bad URI"):
        with_uris(cfg, {"cf1": "udp://h:1", "cf2": "ftp://h", "cf3": "udp://h:3"}, "/sim/uris")
