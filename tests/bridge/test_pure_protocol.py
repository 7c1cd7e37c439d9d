"""The bridge's protocol core does no I/O and imports no rospy (docs/design.md "Layering").
genpy (ROS's pure-Python message runtime) is allowed: the converters use its Time/Duration."""
import ast
import os
import subprocess
import sys

import pytest

PKG = os.path.join(os.path.dirname(__file__), "..", "..", "unity_bridge")
CORE = os.path.join(PKG, "protocol")
FORBIDDEN = {"rospy", "rosgraph", "rosservice", "socket", "asyncio", "websockets", "subprocess"}
MODULES = sorted(f for f in os.listdir(CORE) if f.endswith(".py"))
# The ROS-TCP-Connector endpoint's codec and command layer are pure too (server.py is its I/O).
MODULES += ["../tcp_endpoint/frames.py", "../tcp_endpoint/endpoint.py", "../tcp_endpoint/__init__.py"]


@pytest.mark.parametrize("name", MODULES)
def test_no_ros_or_io_imports(name):
    tree = ast.parse(open(os.path.join(CORE, name)).read())
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    assert not roots & FORBIDDEN, f"unity_bridge/protocol/{name} imports {sorted(roots & FORBIDDEN)}"


def test_importing_the_core_pulls_in_no_rospy():
    code = ("import sys, unity_bridge.protocol, unity_bridge.config, unity_bridge.tcp_endpoint.endpoint\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rospy', 'rosgraph', 'websockets')]\n"
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
