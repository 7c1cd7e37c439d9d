"""Everything outside src/dandelion/ros/ is pure: no ROS module (docs/design.md "Layering").

Two checks per package: a static one over every import statement of every file (inside functions too), and a
fresh interpreter that imports each module and must end with no ROS module loaded. The pure packages may
name the ROS side only through dandelion.ros.contract (plain strings) and, inside a function, the ros/ module
an entry point hands the work to (the core, haptics and mocap not even that).
"""
import ast
import os
import subprocess
import sys

import pytest

SRC = os.path.normpath(os.path.join(os.path.dirname(__file__), "..", "..", "src", "dandelion"))
STRICT = ["core", "haptics", "mocap"]                       # may not import dandelion.ros at all
PURE = STRICT + ["drivers", "sim", "study", "experiment"]   # may import contract; ros/ only lazily
ENTRY_FILES = ["demo.py", "config.py", "warning_filters.py"]
# Module roots that mean ROS: the client libraries, bags, message generation, message packages (ours too).
FORBIDDEN = {"rospy", "rosbag", "rosgraph", "roslib", "rospkg", "genpy", "genmsg", "roslaunch", "rostest",
             "tf", "tf2_ros", "std_msgs", "std_srvs", "geometry_msgs", "sensor_msgs", "visualization_msgs"}
FORBIDDEN_DANDELION = {"dandelion.msg", "dandelion.srv"}
# Modules that run something when imported: the static check covers them, the import check does not.
NOT_IMPORTED = {"study/__main__.py"}


def files_of(package):
    if package.endswith(".py"):
        yield os.path.join(SRC, package)
        return
    for root, _, files in os.walk(os.path.join(SRC, package)):
        for f in sorted(files):
            if f.endswith(".py"):
                yield os.path.join(root, f)


def all_files():
    return [p for pkg in PURE + ENTRY_FILES for p in files_of(pkg)]


def rel(path):
    return os.path.relpath(path, SRC)


def module_name(path):
    return "dandelion." + rel(path)[:-3].replace(os.sep, ".").replace(".__init__", "").replace("__init__", "")


def imports(path):
    """(module, line, at_module_level) for every import statement of the file."""
    tree = ast.parse(open(path).read(), filename=path)
    top = set(map(id, tree.body))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno, id(node) in top
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module, node.lineno, id(node) in top
            for a in node.names:   # from dandelion import msg, from dandelion.ros import swarm_node
                yield f"{node.module}.{a.name}", node.lineno, id(node) in top


def violations(path):
    strict = rel(path).split(os.sep)[0] in STRICT
    bad = []
    for mod, line, top_level in imports(path):
        if mod.split(".")[0] in FORBIDDEN or any(mod == m or mod.startswith(m + ".") for m in FORBIDDEN_DANDELION):
            bad.append(f"line {line}: imports {mod}")
        elif mod == "dandelion.ros" or mod.startswith("dandelion.ros."):
            if strict:
                bad.append(f"line {line}: imports {mod} (this package may not depend on ros/ at all)")
            elif mod != "dandelion.ros.contract" and mod != "dandelion.ros" and top_level:
                bad.append(f"line {line}: imports {mod} at module level (only inside the function that needs it)")
    return bad


def test_every_pure_package_has_files():
    for pkg in PURE + ENTRY_FILES:
        assert list(files_of(pkg)), f"nothing found for {pkg} under {SRC}"


@pytest.mark.parametrize("path", all_files(), ids=rel)
def test_no_ros_imports(path):
    bad = violations(path)
    assert not bad, f"{rel(path)} talks to ROS outside src/dandelion/ros/: {bad}"


def test_the_static_check_can_fail(tmp_path):
    """The checker sees imports inside functions, `from dandelion import msg` and ros/ modules at top level."""
    f = tmp_path / "x.py"
    f.write_text("from dandelion.ros.swarm_node import main\nfrom dandelion.ros import hand_relay\n"
                 "def g():\n    import rosbag\n    from dandelion import msg\n")
    found = violations(str(f))
    assert any("rosbag" in b for b in found) and any("dandelion.msg" in b for b in found)
    assert any("swarm_node" in b and "module level" in b for b in found)
    assert any("hand_relay" in b and "module level" in b for b in found)
    assert not violations(os.path.join(SRC, "experiment", "bag2tables.py"))   # contract, and bag_reader lazily


# One interpreter per package: import its modules in turn and name the first one after which a ROS module
# is loaded (an import of an earlier module would have been named before).
CHECK = """
import sys
forbidden = %r
for m in sys.argv[1:]:
    __import__(m)
    bad = sorted({k.split('.')[0] for k in sys.modules if k.split('.')[0] in forbidden}
                 | {k for k in sys.modules if k in ('dandelion.msg', 'dandelion.srv')})
    if bad:
        print(f"importing {m} loads {bad}")
        sys.exit(1)
print("ok", len(sys.argv) - 1)
"""


@pytest.mark.parametrize("package", PURE + ["entry points"])
def test_importing_pulls_in_no_ros(package):
    paths = [p for f in ENTRY_FILES for p in files_of(f)] if package == "entry points" else list(files_of(package))
    mods = [module_name(p) for p in paths if rel(p) not in NOT_IMPORTED]
    assert mods
    r = subprocess.run([sys.executable, "-c", CHECK % (FORBIDDEN,), *mods], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.strip() == f"ok {len(mods)}"
