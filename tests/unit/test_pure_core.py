"""The pure core and the pattern model must not import rospy (docs/design.md "Layering")."""
import ast
import os
import subprocess
import sys

import pytest

SRC = os.path.join(os.path.dirname(__file__), "..", "..", "src", "dandelion")
PURE_DIRS = ["core", "haptics", "mocap"]
FORBIDDEN = {"rospy", "rosgraph", "roslib", "genpy", "std_msgs", "geometry_msgs"}


def pure_modules():
    for d in PURE_DIRS:
        for root, _, files in os.walk(os.path.join(SRC, d)):
            for f in files:
                if f.endswith(".py"):
                    yield os.path.normpath(os.path.join(root, f))


def imported_roots(path):
    tree = ast.parse(open(path).read(), filename=path)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name.split(".")[0], node.lineno
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module.split(".")[0], node.lineno


def test_there_are_pure_modules():
    assert list(pure_modules()), "no modules found under src/dandelion/core"


@pytest.mark.parametrize("path", list(pure_modules()), ids=lambda p: os.path.relpath(p, SRC))
def test_no_ros_imports(path):
    bad = [(m, line) for m, line in imported_roots(path) if m in FORBIDDEN]
    assert not bad, f"{path} imports ROS modules: {bad}"


def test_importing_core_pulls_in_no_rospy():
    mods = sorted({"dandelion." + os.path.relpath(p, SRC)[:-3].replace(os.sep, ".").replace(".__init__", "")
                   for p in pure_modules()})
    code = ("import sys\n" + "".join(f"import {m}\n" for m in mods) +
            "bad=[m for m in sys.modules if m.split('.')[0] in %r]\nprint(bad)\nsys.exit(1 if bad else 0)" % FORBIDDEN)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
