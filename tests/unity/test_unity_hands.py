"""The Unity package's hands (Runtime/Core/HandTopics.cs, ContactMessages, StateText) under Mono, against the ROS
contract: each hand's pose and proximity topics are what contract.hand_topics gives for config/hands_2.yaml's
hands, Contact.hand carries the component's hand, and the label shows each hand's state."""
import glob
import os
import shutil
import subprocess

import pytest

from dandelion.hands import load_hands
from dandelion.ros import contract

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PKG = os.path.join(ROOT, "unity_bridge", "unity", "Runtime")
needs_mono = pytest.mark.skipif(shutil.which("mcs") is None or shutil.which("mono") is None,
                                reason="mono-mcs and mono-runtime are needed: `make apt`")


@needs_mono
@pytest.mark.parametrize("define", ["ROS1", "ROS2"])
def test_hand_topics_match_the_contract(tmp_path, define):
    sources = sorted(glob.glob(os.path.join(PKG, "Core", "*.cs")) + glob.glob(os.path.join(PKG, "Messages", "*.cs"))
                     + glob.glob(os.path.join(ROOT, "tests", "unity", "stubs", "*.cs")))
    exe = str(tmp_path / "HandChecks.exe")
    r = subprocess.run(["mcs", "-nologo", "-warnaserror+", f"-define:{define}", f"-out:{exe}", *sources,
                        os.path.join(ROOT, "tests", "unity", "core", "HandChecks.cs")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    hands = load_hands(os.path.join(ROOT, "config", "hands_2.yaml"))
    # Unity names the default hand "" (its one-hand topics); every other hand by its hands.yaml name
    args = ["-" if i == 0 else h.name for i, h in enumerate(hands.hands)]
    r = subprocess.run(["mono", exe, *args], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    got = dict(line.split(": ", 1) for line in r.stdout.splitlines())
    want = {"shared": f"{contract.CONTACT} {contract.STATE} {contract.HAPTICS_PLAYED}",
            "bad": "refused refused", "override": "/x /mine",
            "contact hand": "[left] []", "label": "[FOLLOW] [right FOLLOW  left IDLE]"}
    for i, (arg, h) in enumerate(zip(args, hands.hands)):
        _, pose, proximity = contract.hand_topics(h, i == 0)
        want[f"topics {arg}"] = f"{pose} {proximity}"
    assert got == want
    assert got["topics left"] == "/dandelion/left/hand /dandelion/left/proximity"
