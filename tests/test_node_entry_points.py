"""Every node starts the way a lab starts it: `rosrun dandelion <node>`, with stdin closed.

rosrun searches the package (following links) and the workspace's devel space for an executable of that
name; when it finds more than one it stops to ask which (a prompt, fatal with stdin closed). These tests run
the real rosrun of the sourced workspace for every file in nodes/, then start them all against a private
roscore and check each registers with the master, prints no Python warning and no rosrun complaint.
"""
import os
import re
import signal
import subprocess
import time

import pytest

from dandelion.testing.processes import free_port, stop_process_group

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NODES = sorted(n for n in os.listdir(os.path.join(ROOT, "nodes")) if not n.startswith("."))
ROSRUN_COMPLAINTS = re.compile(r"non-unique|loop detected|please pick|Couldn't find", re.I)
PY_WARNING = re.compile(r"\b\w*Warning: ")

# Arguments that keep a node off the machine's fixed ports (another run of the suite may hold them); every
# other parameter is the node's default, as `rosrun dandelion <node>` gives it.
ARGS = {
    "sim_crazyflies": lambda: ["_count:=1", f"_base_port:={free_port()}"],
    "unity_bridge": lambda: ["_port:=0"],
}


def rosrun(*args, **kw):
    return subprocess.run(["rosrun", *args], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, timeout=60, **kw)


@pytest.mark.parametrize("node", NODES)
def test_rosrun_finds_exactly_one_executable(node):
    """--prefix 'echo RESOLVED' makes rosrun print the one path it would exec instead of running it."""
    proc = rosrun("--prefix", "echo RESOLVED", "dandelion", node)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stderr == "", f"rosrun dandelion {node} warned: {proc.stderr}"
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("RESOLVED "), proc.stdout
    path = lines[0].split(" ", 1)[1]
    assert os.path.basename(path) == node and os.access(path, os.X_OK), path
    assert not ROSRUN_COMPLAINTS.search(proc.stdout)


def test_rospack_and_roslaunch_find_the_package():
    pkg = subprocess.run(["rospack", "find", "dandelion"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, timeout=30)
    assert pkg.returncode == 0 and pkg.stderr == "", pkg.stderr
    where = pkg.stdout.strip()
    assert os.path.samefile(os.path.join(where, "package.xml"), os.path.join(ROOT, "package.xml"))
    files = subprocess.run(["roslaunch", "--files", "dandelion", "sim.launch"], stdin=subprocess.DEVNULL,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=60)
    assert files.returncode == 0, files.stderr
    assert any(f.endswith("launch/sim.launch") for f in files.stdout.split()), files.stdout


def test_every_node_starts_with_rosrun_and_prints_no_warning(roscore, tmp_path):
    """All nodes at once (as a launch would), each under a known name; each must register with the master
    and still be running; nothing they print may be a Python warning or a rosrun prompt."""
    import rosgraph
    env = dict(os.environ, ROS_MASTER_URI=roscore, ROS_LOG_DIR=str(tmp_path / "log"))
    procs = {}
    try:
        for node in NODES:
            out = open(tmp_path / f"{node}.out", "w")
            args = ARGS.get(node, lambda: [])()
            procs[node] = (subprocess.Popen(["rosrun", "dandelion", node, f"__name:=probe_{node}", *args],
                                            env=env, stdin=subprocess.DEVNULL, stdout=out,
                                            stderr=subprocess.STDOUT, start_new_session=True), out)
        master = rosgraph.Master("/probe_test", master_uri=roscore)
        missing = set(NODES)
        deadline = time.monotonic() + 90
        while missing and time.monotonic() < deadline:
            for node in list(missing):
                proc = procs[node][0]
                assert proc.poll() is None, \
                    f"{node} exited ({proc.returncode}):\n{(tmp_path / f'{node}.out').read_text()[-3000:]}"
                try:
                    master.lookupNode(f"/probe_{node}")
                    missing.discard(node)
                except rosgraph.MasterError:
                    pass
            time.sleep(0.2)
        assert not missing, f"never registered with the master: {sorted(missing)}"
        time.sleep(2.0)   # let each node run its start-up (connects, first ticks) before reading its output
    finally:
        for proc, out in procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        for proc, out in procs.values():
            stop_process_group(proc)
            out.close()
    for node in NODES:
        text = (tmp_path / f"{node}.out").read_text()
        assert not ROSRUN_COMPLAINTS.search(text), f"{node}: {text[-2000:]}"
        warnings = [line for line in text.splitlines() if PY_WARNING.search(line)]
        assert not warnings, f"{node} printed Python warnings:\n" + "\n".join(warnings[:10])
