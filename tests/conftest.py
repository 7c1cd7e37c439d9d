"""Shared pytest fixtures (a real roscore per test module, on a free port, always torn down) and the test
lanes.

Lanes (markers, given here by where a test lives and what it uses, so a new test needs no marker):
  unit      pure code and protocol cores, stepped time, no ROS master, no sockets to a simulator
  realtime  real time without ROS: software Crazyflies flown by the real cflib over UDP, real sockets
  ros       a ROS master: rostests, real clients against the bridge, nodes started by rosrun
  slow      longer runs inside any lane (whole simulated sessions, soaks); `-m "not slow"` skips them
`make test-fast` runs `-m unit`; `make test` runs every lane and is the CI command.

Parallel runs (pytest-xdist, `-n N --dist loadgroup`, as the Makefile runs them): a module's tests stay on one
worker (its module-scoped roscore, bridge or session is made once), each rostest launch is a unit of its own,
and the realtime lane is one unit: its modules run one after another, never beside each other. Units start
longest first (ORDER below), so the long launches do not end the run alone. docs/testing.md says more.
"""
import os
import re
from pathlib import Path
import sys

import pytest

from dandelion.testing.roscore import private_roscore

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _debian_packages_are_not_ours():
    """Hypothesis mines constants from the source of every module it takes for the project's own, and counts
    as installed only the venv's site-packages; the venv also sees Debian's and ROS's dist-packages
    (--system-site-packages), so it parsed rosbag's bag.py, whose line 1568 is a non-raw "\\d" regex, and
    every run printed `<unknown>:1568: DeprecationWarning: invalid escape sequence`. Those directories are
    installed packages: say so before any test runs."""
    try:
        from hypothesis.internal import scrutineer
    except ImportError:
        return
    for p in sys.path:
        if os.path.basename(p.rstrip("/")) == "dist-packages" and os.path.isdir(p):
            scrutineer.SITE_PACKAGES_DIRS.add(Path(p).resolve())


_debian_packages_are_not_ours()

# Modules outside tests/unit's pure default, by file name.
REALTIME_MODULES = {
    "test_sim_cflib.py", "test_driver_sim.py", "test_driver_faults.py", "test_driver_connect_fail.py",
    "test_driver_health.py", "test_sim_firmware.py", "test_sim_cli.py", "test_transport.py",
    "test_warning_filters.py", "test_venv_isolation.py", "test_sim_memory_cflib.py", "test_sim_params_cflib.py",
    "test_sim_platform_cflib.py", "test_sim_swarm_cflib.py", "test_sim_trajectory_cflib.py",
    "test_thread_priority.py",
}
ROS_MODULES = {"test_rostests.py", "test_node_entry_points.py", "test_swarm_node_config.py",
               "test_square_ros.py", "test_two_sims.py"}
SLOW_MODULES = {"test_rostests.py", "test_square_ros.py"}


def lane(item) -> str:
    name = os.path.basename(str(item.fspath))
    if name in ROS_MODULES or "roscore" in getattr(item, "fixturenames", ()):
        return "ros"
    if name in REALTIME_MODULES:
        return "realtime"
    return "unit"


def xdist_group(item, item_lane: str):
    """The unit of work a parallel run keeps on one worker (see the module docstring)."""
    if item_lane == "realtime":
        return "realtime"
    path = os.path.relpath(str(item.fspath), ROOT)
    if os.path.basename(path) == "test_rostests.py":
        return None                     # every launch a unit of its own (each has its own roscore)
    return path


REALTIME_ORDER_S = 240     # where the realtime lane (one unit) starts among the timed units: ~its length


def order_s(item, item_lane: str) -> float:
    """How long a unit may take, for starting the long ones first: a rostest's time-limit, a test's own
    timeout marker, REALTIME_ORDER_S for the realtime lane, 0 for the rest (they keep collection order)."""
    if item_lane == "realtime":
        return REALTIME_ORDER_S
    launch = getattr(item, "callspec", None) and item.callspec.params.get("launch")
    if launch:
        m = re.search(r'time-limit="([0-9.]+)"', open(launch).read())
        return float(m.group(1)) if m else 0.0
    mark = item.get_closest_marker("timeout")
    return float(mark.args[0]) if mark and mark.args else 0.0


def pytest_collection_modifyitems(config, items):
    group, order = {}, {}
    for item in items:
        item_lane = lane(item)
        item.add_marker(getattr(pytest.mark, item_lane))
        if os.path.basename(str(item.fspath)) in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
        group[item.nodeid] = xdist_group(item, item_lane) or item.nodeid
        item.add_marker(pytest.mark.xdist_group(group[item.nodeid]))
        g = group[item.nodeid]
        order[g] = max(order.get(g, 0.0), order_s(item, item_lane))
    items.sort(key=lambda it: -order[group[it.nodeid]])     # stable: a unit's tests stay in collection order


@pytest.fixture(scope="module")
def roscore():
    """Start a private roscore and point this process (ROS_MASTER_URI) at it; yields the URI."""
    with private_roscore(log_dir=os.environ.get("TMPDIR", "/tmp")) as uri:
        yield uri


# tests/ros/ holds rostest nodes (run by tests/test_rostests.py under rostest), not pytest modules.
collect_ignore = ["ros"]
