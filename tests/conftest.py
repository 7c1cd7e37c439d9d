"""Shared pytest fixtures (a real roscore per test module, on a free port, always torn down) and the test
lanes.

Lanes (markers, given here by where a test lives and what it uses, so a new test needs no marker):
  unit      pure code and protocol cores, stepped time, no ROS master, no sockets to a simulator
  realtime  real time without ROS: software Crazyflies flown by the real cflib over UDP, real sockets
  ros       a ROS master: rostests, real clients against the bridge, nodes started by rosrun
  slow      longer runs inside any lane (whole simulated sessions, soaks); `-m "not slow"` skips them
`make test-fast` runs `-m unit`; `make test` runs every lane and is the CI command.
"""
import os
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
    "test_warning_filters.py", "test_venv_isolation.py",
}
ROS_MODULES = {"test_rostests.py", "test_node_entry_points.py", "test_swarm_node_config.py",
               "test_square_ros.py"}
SLOW_MODULES = {"test_rostests.py", "test_square_ros.py"}


def lane(item) -> str:
    name = os.path.basename(str(item.fspath))
    if name in ROS_MODULES or "roscore" in getattr(item, "fixturenames", ()):
        return "ros"
    if name in REALTIME_MODULES:
        return "realtime"
    return "unit"


def pytest_collection_modifyitems(config, items):
    for item in items:
        item.add_marker(getattr(pytest.mark, lane(item)))
        if os.path.basename(str(item.fspath)) in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="module")
def roscore():
    """Start a private roscore and point this process (ROS_MASTER_URI) at it; yields the URI."""
    with private_roscore(log_dir=os.environ.get("TMPDIR", "/tmp")) as uri:
        yield uri


# tests/ros/ holds rostest nodes (run by tests/test_rostests.py under rostest), not pytest modules.
collect_ignore = ["ros"]
