"""The browser lab reads its URL options in one place (unity_bridge/web/js/page_options.js), run in node: each
option parses, and a value that does not parse keeps the default with a warning naming it."""
import json
import os
import shutil
import subprocess

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
MODULE = os.path.join(HERE, "..", "..", "unity_bridge", "web", "js", "page_options.js")
NODE = shutil.which("node") or "/usr/bin/node"


def parse(search):
    script = (f"import({json.dumps('file://' + os.path.abspath(MODULE))})"
              f".then(m => console.log(JSON.stringify(m.parsePageOptions({json.dumps(search)}))))")
    p = subprocess.run([NODE, "-e", script], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout), p.stderr


def test_every_option_parses():
    got, warned = parse("?token=s3cret&max_fps=2&predict_s=0.25&demo_objects=3")
    assert got == {"token": "s3cret", "maxFps": 2, "predictS": 0.25, "demoObjects": 3}
    assert warned == ""


def test_no_options_are_the_defaults():
    got, warned = parse("")
    assert got == {} and warned == ""          # JSON drops the undefined members: every default stays


def test_predict_s_zero_is_an_option_not_a_missing_value():
    assert parse("?predict_s=0")[0] == {"predictS": 0}


@pytest.mark.parametrize("search, key", [("?max_fps=fast", "max_fps"), ("?max_fps=-1", "max_fps"),
                                         ("?predict_s=-0.1", "predict_s"), ("?demo_objects=1.5", "demo_objects"),
                                         ("?demo_objects=0", "demo_objects")])
def test_a_bad_value_keeps_the_default_and_says_which(search, key):
    got, warned = parse(search)
    assert got == {}
    assert f"?{key}=" in warned and "the default stays" in warned
