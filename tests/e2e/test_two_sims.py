"""Two simulations side by side on one machine, neither choosing ports: `roslaunch -p <master port> dandelion
sim.launch base_port:=0 bridge_port:=0`, twice at once. Each sim binds free UDP ports and its crazyflie node
connects every drone at exactly the URIs its own sim logged, and the two never share a port (a drone flown
end to end on free ports: tests/ros/unity_session.test)."""
import os
import re
import subprocess
import time

import pytest

from dandelion.testing.processes import free_port, stop_process_group

SIM_URI = re.compile(r"sim_crazyflies: (cf\d+) at (udp://127\.0\.0\.1:\d+)")
CONNECTING = re.compile(r"crazyflie: connecting 3 drones: (.*)")
CONNECTED = "crazyflie: 3/3 drones connected"


def start(tmp, k):
    port = free_port()
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1",
               ROS_HOME=str(tmp / f"home{k}"), ROS_LOG_DIR=str(tmp / f"log{k}"))
    env.pop("ROS_HOSTNAME", None)
    log = tmp / f"launch{k}.log"
    cmd = ["roslaunch", "-p", str(port), "dandelion", "sim.launch", "base_port:=0", "bridge_port:=0",
           "hand:=false", "haptics:=false", "bag:=false"]
    out = open(log, "w")
    proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True)
    return proc, out, log


@pytest.mark.timeout(240)
def test_two_sims_with_free_ports_side_by_side(tmp_path):
    runs = [start(tmp_path, k) for k in (1, 2)]
    try:
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline:
            texts = [log.read_text() for _, _, log in runs]
            if all(CONNECTED in t for t in texts):
                break
            for (proc, _, log), t in zip(runs, texts):
                assert proc.poll() is None, f"roslaunch exited with {proc.returncode}:\n{t[-4000:]}"
            time.sleep(0.5)
        else:
            pytest.fail("not both crazyflie nodes connected 3/3:\n" +
                        "\n----\n".join(t[-3000:] for t in texts))
    finally:
        for proc, out, _ in runs:
            stop_process_group(proc)
            out.close()
    ports = []
    for t in texts:
        sim = dict(SIM_URI.findall(t))
        assert sorted(sim) == ["cf1", "cf2", "cf3"], t[-3000:]
        # The crazyflie node connected exactly where its own sim listens (handed over as ~uris).
        connecting = dict(x.split("=", 1) for x in CONNECTING.search(t).group(1).split(", "))
        assert connecting == sim
        ports.append({int(u.rsplit(":", 1)[1]) for u in sim.values()})
        assert "must be >= 1" not in t
    assert not ports[0] & ports[1], ports
    assert all(len(p) == 3 for p in ports)
