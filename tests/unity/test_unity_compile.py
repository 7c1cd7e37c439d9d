"""The Unity package (unity_bridge/unity/) type-checks with Mono's mcs against signature-only stubs of the
UnityEngine and ROS# API it uses (tests/unity/stubs/), warnings as errors, for ROS#'s ROS 1 build and its
ROS 2 build (-define:ROS2); and its message classes carry the fields of msg/*.msg in order."""
import glob
import os
import re
import shutil
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PKG = os.path.join(ROOT, "unity_bridge", "unity")
STUBS = sorted(glob.glob(os.path.join(ROOT, "tests", "unity", "stubs", "*.cs")))
MCS = shutil.which("mcs")
needs_mcs = pytest.mark.skipif(MCS is None, reason="mcs (Debian mono-mcs) is not installed: `make apt`")


def runtime_sources():
    return sorted(glob.glob(os.path.join(PKG, "Runtime", "**", "*.cs"), recursive=True))


def mcs(sources, out, defines=()):
    cmd = [MCS, "-target:library", "-warnaserror+", "-warn:4", "-nologo", f"-out:{out}"]
    cmd += [f"-define:{d}" for d in defines] + list(sources)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


@needs_mcs
@pytest.mark.parametrize("defines", [(), ("ROS2",)], ids=["ROS1", "ROS2"])
def test_package_compiles_without_warnings(tmp_path, defines):
    r = mcs(runtime_sources() + STUBS, str(tmp_path / "Dandelion.Touch.dll"), defines)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "Dandelion.Touch.dll").stat().st_size > 0


@needs_mcs
def test_stubs_catch_a_wrong_call(tmp_path):
    """The check is real: a call ROS# does not have (or a ROS 1 field in a ROS 2 build) fails to compile."""
    bad = tmp_path / "Bad.cs"
    bad.write_text("class Bad { void F(RosSharp.RosBridgeClient.MessageTypes.Std.Header h) "
                   "{ h.stamp.secs = 1; } }\n")
    assert mcs(runtime_sources() + STUBS, str(tmp_path / "ok.dll")).returncode == 0
    r = mcs(runtime_sources() + STUBS + [str(bad)], str(tmp_path / "bad.dll"), ("ROS2",))
    assert r.returncode != 0 and "secs" in r.stdout + r.stderr


def _msg_fields(path):
    fields = []
    for line in open(path):
        line = line.split("#")[0].strip()
        if not line or "=" in line:
            continue
        _, name = line.split()
        fields.append(name)
    return fields


@pytest.mark.parametrize("name", ["Contact", "DroneState", "HandState", "HapticsPlayed", "SwarmState"])
def test_message_classes_match_msg_files(name):
    cs = open(os.path.join(PKG, "Runtime", "Messages", f"{name}.cs")).read()
    props = re.findall(r"public\s+[\w.\[\]]+\s+@?(\w+)\s*\{\s*get;\s*set;\s*\}", cs)
    assert props == _msg_fields(os.path.join(ROOT, "msg", f"{name}.msg"))
    assert f'RosMessageName = "dandelion/{name}"' in cs and f'RosMessageName = "dandelion/msg/{name}"' in cs


def test_package_manifest_and_assembly():
    import json
    pkg = json.load(open(os.path.join(PKG, "package.json")))
    assert re.fullmatch(r"[a-z0-9.-]+", pkg["name"]) and pkg["dependencies"]["com.siemens.ros-sharp"]
    for s in pkg["samples"]:
        assert os.path.isdir(os.path.join(PKG, s["path"])), s["path"]
    asm = json.load(open(os.path.join(PKG, "Runtime", "Dandelion.Touch.asmdef")))
    assert "siemens.ros-sharp.Runtime" in asm["references"]
