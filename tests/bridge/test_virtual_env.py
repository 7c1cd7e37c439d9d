"""The browser lab's virtual environment predicts contacts as ContactPublisher.cs does: run in node, in stepped
time (virtual_env_run.mjs), a hand passing through the sponge twice and turning away from the rubber."""
import json
import os
import shutil
import subprocess

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
NODE = shutil.which("node") or "/usr/bin/node"


def contacts(predict_s):
    p = subprocess.run([NODE, "virtual_env_run.mjs", str(predict_s)], cwd=HERE, capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    return json.loads(p.stdout)


def test_each_pass_is_predicted_then_touched_and_a_turn_away_cancels():
    sent = [(c["event"], c["surface"], c["time_to_contact_s"] > 0) for c in contacts(0.15)]
    assert sent == [(0, "sponge", True), (0, "sponge", False), (1, "sponge", False),     # forward pass
                    (0, "sponge", True), (0, "sponge", False), (1, "sponge", False),     # backward pass
                    (0, "rubber", True), (1, "rubber", False)]                           # predicted, cancelled


@pytest.mark.parametrize("predict_s", [0.15, 0.3])
def test_a_prediction_comes_as_far_ahead_as_it_says(predict_s):
    """The predicted BEGIN's time to contact is when the touch's BEGIN came (the hand keeps its speed up to the
    face), within one 20 ms tick, and never more than the window ahead."""
    sent = contacts(predict_s)
    pairs = [(pred, real) for pred, real in zip(sent, sent[1:])
             if pred["event"] == 0 and pred["time_to_contact_s"] > 0 and real["event"] == 0]
    assert len(pairs) == 2, sent          # both passes through the sponge were predicted, then touched
    for pred, real in pairs:
        assert 0 < pred["time_to_contact_s"] < predict_s
        assert abs(real["t_s"] - pred["t_s"] - pred["time_to_contact_s"]) <= 0.02 + 1e-9, (pred, real)


def test_no_prediction_with_predict_s_zero():
    sent = contacts(0)
    assert [(c["event"], c["surface"]) for c in sent] == [(0, "sponge"), (1, "sponge"), (0, "sponge"),
                                                          (1, "sponge")]
    assert all(c["time_to_contact_s"] == 0 for c in sent)
