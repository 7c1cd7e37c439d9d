"""The Unity package's prediction rules (Runtime/Core/ContactPredictor.cs) and the predicted Contact message, its
hands' topic names (Runtime/Core/HandTopics.cs) against the ROS contract,
built with Mono's mcs together with Core, the message classes and the stubs (both ROS# builds), run with mono
(tests/unity/core/PredictorChecks.cs and HandChecks.cs print one line per case)."""
import glob
import os
import shutil
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PKG = os.path.join(ROOT, "unity_bridge", "unity", "Runtime")
needs_mono = pytest.mark.skipif(shutil.which("mcs") is None or shutil.which("mono") is None,
                                reason="mono-mcs and mono-runtime are needed: `make apt`")

EXPECTED = {
    "slow": "False None//0.000 True",
    "too_far_then_close": "0.06 None//0.000 Begin/sponge/0.100",   # 0.08 m at 0.4 m/s = 0.2 s > 0.15 s
    "once_per_approach": "False None//0.000",
    "other_collider_or_none": "None//0.000 None//0.000",
    "overlapping_or_bad": "None//0.000 None//0.000 None//0.000 None//0.000 None//0.000",
    "volume_without_target": "False None//0.000",
    "not_near": "False None//0.000",
    "predict_ahead_zero": "False",
    "untagged_target": "Begin//0.050",
    "left_untouched_cancels": "None//0.000 True End/sponge/0.000 False None//0.000",
    "own_prediction_or_other_surface_no_touch": "End/sponge/0.000",
    "touched_no_cancel": "False None//0.000",
    "new_approach_after_touch": "True Begin/sponge/0.050 End/sponge/0.000",
    "already_touching": "False None//0.000",
    "other_volume_cancels": "End/sponge/0.000 Begin/wood/0.050 None//0.000 End/wood/0.000",
    "clear": "End/sponge/0.000 None//0.000 False",
    "reenter_volume": "Begin/sponge/0.100 End/sponge/0.000 None//0.000 Begin/sponge/0.100",
    "message": "0 0.1 1 0 refused refused refused",
}


def run_checks(tmp_path, define, checks, *args):
    """Build tests/unity/core/<checks>.cs with the package's Core, messages and the stubs, run it under Mono with
    args; its lines "<case>: <result>" as a dict."""
    sources = sorted(glob.glob(os.path.join(PKG, "Core", "*.cs")) + glob.glob(os.path.join(PKG, "Messages", "*.cs"))
                     + glob.glob(os.path.join(ROOT, "tests", "unity", "stubs", "*.cs")))
    exe = str(tmp_path / f"{checks}.exe")
    r = subprocess.run(["mcs", "-nologo", "-warnaserror+", f"-define:{define}", f"-out:{exe}", *sources,
                        os.path.join(ROOT, "tests", "unity", "core", f"{checks}.cs")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run(["mono", exe, *args], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    return dict(line.split(": ", 1) for line in r.stdout.splitlines())


@needs_mono
@pytest.mark.parametrize("define", ["ROS1", "ROS2"])
def test_prediction_rules(tmp_path, define):
    assert run_checks(tmp_path, define, "PredictorChecks") == EXPECTED


@needs_mono
@pytest.mark.parametrize("define", ["ROS1", "ROS2"])
def test_hand_topics_match_the_contract(tmp_path, define):
    """Runtime/Core/HandTopics.cs, Contact.hand and the state label (tests/unity/core/HandChecks.cs) against the ROS
    contract: each hand's pose and proximity topics are what contract.hand_topics gives for config/hands_2.yaml."""
    from dandelion.hands import load_hands
    from dandelion.ros import contract
    hands = load_hands(os.path.join(ROOT, "config", "hands_2.yaml"))
    # Unity names the default hand "" (its one-hand topics), every other hand by its hands.yaml name
    args = ["-" if i == 0 else h.name for i, h in enumerate(hands.hands)]
    got = run_checks(tmp_path, define, "HandChecks", *args)
    want = {"shared": f"{contract.CONTACT} {contract.STATE} {contract.HAPTICS_PLAYED}",
            "bad": "refused refused", "override": "/x /mine",
            "contact hand": "[left] []", "label": "[FOLLOW] [right FOLLOW  left IDLE]"}
    for i, (arg, h) in enumerate(zip(args, hands.hands)):
        _, pose, proximity = contract.hand_topics(h, i == 0)
        want[f"topics {arg}"] = f"{pose} {proximity}"
    assert got == want
    assert got["topics left"] == "/dandelion/left/hand /dandelion/left/proximity"
