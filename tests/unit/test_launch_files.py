"""The launch files parse with their args and start the nodes the docs say (roslaunch's own loader, no
master): sim.launch with the sim, lab.launch with the radio side on a <machine>."""
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
LAUNCH = os.path.join(ROOT, "launch")


def load(name, **args):
    import roslaunch.config
    import roslaunch.xmlloader
    cfg = roslaunch.config.ROSLaunchConfig()
    loader = roslaunch.xmlloader.XmlLoader()
    argv = [f"{k}:={v}" for k, v in args.items()]
    loader.load(os.path.join(LAUNCH, name), cfg, argv=argv, verbose=False)
    return cfg


def p_of(cfg):
    return {x.key: x.value for x in cfg.params.values()}


def names(cfg):
    return sorted(n.name for n in cfg.nodes)


def test_sim_launch_default_and_headless_off():
    cfg = load("sim.launch")
    assert {"sim_crazyflies", "crazyflie", "swarm", "hand_source", "session_bag"} <= set(names(cfg))
    swarm_params = {p.key: p.value for p in cfg.params.values() if p.key.startswith("/swarm/")}
    assert swarm_params["/swarm/topology"] == "star"
    assert swarm_params["/swarm/mocap/timeout_s"] == 0.5
    assert swarm_params["/swarm/crazyflies_yaml"].endswith("config/sim/crazyflies_3.yaml")
    cfg = load("sim.launch", headless="false", bag="false", hand="false", n_drones="2", topology="ring")
    assert "rviz" in names(cfg) and "session_bag" not in names(cfg) and "hand_source" not in names(cfg)
    # hand:=false: the client's /dandelion/hand becomes the hand subject; never both hand sources at once.
    assert "hand_relay" in names(cfg) and "hand_relay" not in names(load("sim.launch"))
    # The README's Unity lines: ws://127.0.0.1:9090 by default, bridge_address:=0.0.0.0 for another machine.
    assert (p_of(cfg)["/unity_bridge/address"], p_of(cfg)["/unity_bridge/port"]) == ("127.0.0.1", 9090)
    assert p_of(load("sim.launch", hand="false", bridge_address="0.0.0.0"))["/unity_bridge/address"] == "0.0.0.0"
    p = {x.key: x.value for x in cfg.params.values()}
    assert p["/swarm/topology"] == "ring" and p["/swarm/crazyflies_yaml"].endswith("crazyflies_2.yaml")
    assert p["/crazyflie/uri_template"] == "udp://127.0.0.1:{port}"
    # ~uris from an earlier run must not survive into this one (the crazyflie node would connect there).
    assert "/sim_crazyflies/" in cfg.clear_params and p["/crazyflie/uris_from"] == "/sim_crazyflies"


def test_lab_launch_radio_on_a_machine():
    cfg = load("lab.launch", machine_address="radio-host", machine_user="lab", env_loader="/opt/ws/env.sh")
    cf = next(n for n in cfg.nodes if n.name == "crazyflie")
    m = cfg.machines[cf.machine_name]
    assert (m.address, m.user, m.env_loader) == ("radio-host", "lab", "/opt/ws/env.sh")
    assert "sim_crazyflies" not in names(cfg) and "hand_source" not in names(cfg)
    p = {x.key: x.value for x in cfg.params.values()}
    assert "/crazyflie/uri_template" not in p        # radio:// from crazyflies.yaml
    assert p["/swarm/mocap/timeout_s"] == 0.25       # swarm.yaml's lab value


@pytest.mark.parametrize("name", sorted(f for f in os.listdir(LAUNCH) if f.endswith(".launch")))
def test_every_launch_file_parses(name):
    assert load(name).nodes


def test_bridge_impl_choice():
    import rospkg
    cfg = load("sim.launch")
    assert "unity_bridge" in names(cfg)
    params = {x.key: x.value for x in cfg.params.values()}
    for opt in ("tcp_quickack", "direct_write", "direct_read"):
        assert params[f"/unity_bridge/{opt}"] is True, opt
    assert params["/unity_bridge/cpu_affinity"] == "auto"
    params = {x.key: x.value for x in load("bridge.launch", cpu_affinity="off").params.values()}
    assert params["/unity_bridge/cpu_affinity"] == "off"
    for launch in ("sim.launch", "lab.launch"):
        params = {x.key: x.value for x in load(launch, bridge_cpu_affinity="2").params.values()}
        assert params["/unity_bridge/cpu_affinity"] == "2", launch
    assert "unity_bridge" not in names(load("sim.launch", bridge="false"))
    assert params["/unity_bridge/tcp_endpoint_port"] == 0  # the ROS-TCP-Connector endpoint: off by default
    assert params["/unity_bridge/max_inbound_rate_hz"] == 2000.0 and params["/unity_bridge/inbound_burst"] == 200
    from unity_bridge.config import BridgeConfig
    assert BridgeConfig().max_inbound_rate_hz == 2000.0 and BridgeConfig().inbound_burst == 200  # one default
    for launch in ("sim.launch", "lab.launch"):
        params = {x.key: x.value for x in load(launch, bridge_max_inbound_rate_hz="0").params.values()}
        assert params["/unity_bridge/max_inbound_rate_hz"] == 0.0, launch
    for launch, arg in (("bridge.launch", "tcp_endpoint_port"), ("sim.launch", "bridge_tcp_endpoint_port"),
                        ("lab.launch", "bridge_tcp_endpoint_port")):
        params = {x.key: x.value for x in load(launch, **{arg: "10000"}).params.values()}
        assert params["/unity_bridge/tcp_endpoint_port"] == 10000, launch
    with pytest.raises(Exception, match="impl_must_be_unity_bridge_or_rosbridge"):
        load("bridge.launch", impl="rosbridge_suite")
    try:
        rospkg.RosPack().get_path("rosbridge_server")
    except rospkg.ResourceNotFound:
        # Not packaged here: asking for it stops the launch naming the missing package.
        with pytest.raises(Exception, match="rosbridge_server"):
            load("lab.launch", bridge_impl="rosbridge")
    else:
        cfg = load("lab.launch", bridge_impl="rosbridge")
        assert "rosbridge_websocket" in names(cfg) and "unity_bridge" not in names(cfg)


def test_lab_launch_mocap_choice():
    assert "mocap" not in names(load("lab.launch"))        # vicon_bridge, external, stays the default
    cfg = load("lab.launch", mocap="optitrack", mocap_host="10.0.0.5", mocap_options="{port_command: 1511}",
               mocap_rate="120")
    node = next(n for n in cfg.nodes if n.name == "mocap")
    assert node.type == "mocap" and node.required
    p = {x.key: x.value for x in cfg.params.values()}
    assert (p["/mocap/type"], p["/mocap/hostname"], p["/mocap/rate"]) == ("optitrack", "10.0.0.5", 120)
    assert p["/mocap/options"] == {"port_command": 1511}
    p = {x.key: x.value for x in load("lab.launch", mocap="mock",
                                      mocap_options="{rigid_bodies: 'hand(0,0,1,1,0,0,0);cf1(0,0.3,0,1,0,0,0)'}"
                                      ).params.values()}
    assert p["/mocap/options"] == {"rigid_bodies": "hand(0,0,1,1,0,0,0);cf1(0,0.3,0,1,0,0,0)"}
    from dandelion.mocap.config import MocapConfig
    cfg = MocapConfig.from_params({k.split("/")[-1]: v for k, v in p.items() if k.startswith("/mocap/")})
    assert cfg.type == "mock" and cfg.rate_hz == 0.0


def test_study_mode_from_the_launch_files():
    for launch in ("sim.launch", "lab.launch"):
        assert "study_web" not in names(load(launch)), launch
        cfg = load(launch, study="true", study_dir="/tmp/dandelion-study-test", study_dry_run="true")
        assert "study_web" in names(cfg), launch
        p = p_of(cfg)
        assert (p["/study_web/out"], p["/study_web/dry_run"]) == ("/tmp/dandelion-study-test", True), launch
        assert p["/study_web/config"].endswith("config/haptics.yaml") and p["/study_web/sweeps"] == 2


def test_sim_launch_ten_drones_two_hands_one_process_per_radio():
    cfg = load("sim.launch", n_drones="10", hands="2")
    assert {"crazyflie_radio0", "crazyflie_radio1", "sim_crazyflies_radio0", "sim_crazyflies_radio1"} <= \
        set(names(cfg)) and "crazyflie" not in names(cfg) and "sim_crazyflies" not in names(cfg)
    p = p_of(cfg)
    for k in (0, 1):
        assert (p[f"/crazyflie_radio{k}/radio"], p[f"/crazyflie_radio{k}/n_radios"]) == (k, 2)
        assert (p[f"/sim_crazyflies_radio{k}/radio"], p[f"/sim_crazyflies_radio{k}/n_radios"]) == (k, 2)
        # Each radio's crazyflie node connects where its own sim process bound (free ports too).
        assert p[f"/crazyflie_radio{k}/uris_from"] == f"/sim_crazyflies_radio{k}"
        assert f"/sim_crazyflies_radio{k}/" in cfg.clear_params
        assert p[f"/crazyflie_radio{k}/crazyflies_yaml"].endswith("config/sim/crazyflies_10.yaml")
    for node in ("swarm", "haptics", "hand_source"):
        assert p[f"/{node}/hands_yaml"].endswith("config/hands_2.yaml"), node
    assert p["/swarm/crazyflies_yaml"].endswith("config/sim/crazyflies_10.yaml")
    # hand:=false: the relay gets the hands too.
    assert p_of(load("sim.launch", n_drones="10", hands="2", hand="false"))["/hand_relay/hands_yaml"].endswith(
        "config/hands_2.yaml")


def test_default_launches_keep_one_process_and_the_swarm_its_one_hand():
    for launch in ("sim.launch", "lab.launch"):
        p = p_of(load(launch))
        assert not any(k.endswith("/radio") or k.endswith("/n_radios") for k in p), launch
        # The default hand's file is not passed to the swarm node (absent = the same one default hand).
        assert "/swarm/hands_yaml" not in p and p["/haptics/hands_yaml"].endswith("config/hands.yaml"), launch
    with pytest.raises(Exception, match="n_radios_must_be_1_to_4"):
        load("sim.launch", n_radios="5")


def test_lab_launch_two_radio_hosts():
    ten = os.path.join(ROOT, "config", "sim", "crazyflies_10.yaml")
    cfg = load("lab.launch", n_radios="2", crazyflies_yaml=ten, radio0_host="radio-a", radio1_host="radio-b",
               machine_user="lab", env_loader="/opt/ws/env.sh")
    cf = {n.name: cfg.machines[n.machine_name] for n in cfg.nodes if n.type == "crazyflie"}
    assert {k: (m.address, m.user, m.env_loader) for k, m in cf.items()} == {
        "crazyflie_radio0": ("radio-a", "lab", "/opt/ws/env.sh"), "crazyflie_radio1": ("radio-b", "lab", "/opt/ws/env.sh")}
    p = p_of(cfg)
    assert (p["/crazyflie_radio1/radio"], p["/crazyflie_radio1/n_radios"]) == (1, 2)
    assert "/crazyflie_radio1/uri_template" not in p and "/crazyflie_radio1/uris_from" not in p   # radio:// URIs
    # radio<k>_host defaults to machine_address: one host for every radio.
    cfg = load("lab.launch", n_radios="2", crazyflies_yaml=ten, machine_address="radio-host")
    assert {cfg.machines[n.machine_name].address for n in cfg.nodes if n.type == "crazyflie"} == {"radio-host"}
