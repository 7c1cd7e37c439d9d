"""roslibjs 2.1.0 (npm `roslib`, installed by tools/npm-setup.sh from the committed package-lock.json)
against unity_bridge: once from Node, once from a page in headless Chromium (one page load), both with the
same scenario (roslibjs_scenario.mjs) and a real ROS peer node on the other side."""
import functools
import http.server
import json
import os
import shutil
import subprocess
import threading

import pytest

from bridge_support import HERE

NODE = shutil.which("node") or "/usr/bin/node"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


def need(path, what):
    if not os.path.exists(path):
        pytest.fail(f"{what} is missing ({path}); run `make setup` (tools/npm-setup.sh, tools/apt-packages.txt)")


def check(out):
    assert "fatal" not in out, out.get("fatal")
    tag = out["tag"]
    assert out["echoes"][:10] == [f"echo:{tag} {i}" for i in range(10)], out["echoes"]
    assert out["fragmented_ok"] is True
    assert out["set_bool"] == {"success": True, "message": "peer got True"}
    assert "does not exist" in out["missing_service_error"]
    cs = out["client_service"]
    assert cs and cs["ok"] is True and cs["success"] is True and cs["message"] == f"from {tag}", cs
    assert out["param"] == {"a": [1, 2, 3], "tag": tag}
    assert "/peer/echo_out" in out["topics"]["topics"]
    i = out["topics"]["topics"].index("/peer/echo_out")
    assert out["topics"]["types"][i] == "std_msgs/String"
    assert "/bridge_test_peer" in out["nodes"]


def run_js(args, timeout_s=120):
    p = subprocess.run([NODE, *args], cwd=HERE, capture_output=True, text=True, timeout=timeout_s)
    lines = [line for line in p.stdout.splitlines() if line.startswith("{")]
    assert lines, f"no result from {args[0]} (exit {p.returncode}):\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return json.loads(lines[-1])


def test_roslibjs_from_node(bridge):
    need(os.path.join(HERE, "node_modules", "roslib", "package.json"), "npm package roslib")
    check(run_js(["roslibjs_node.mjs", f"ws://127.0.0.1:{bridge.port}"]))


class Handler(http.server.SimpleHTTPRequestHandler):
    extensions_map = {**http.server.SimpleHTTPRequestHandler.extensions_map,
                      ".js": "text/javascript", ".mjs": "text/javascript"}

    def log_message(self, *args):
        pass


def test_roslibjs_in_headless_chromium(bridge, tmp_path):
    need(os.path.join(HERE, "node_modules", "playwright-core", "package.json"), "npm package playwright-core")
    need(CHROMIUM, "Debian package chromium")
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Handler, directory=HERE))
    t = threading.Thread(target=server.serve_forever, daemon=True)
    t.start()
    try:
        url = (f"http://127.0.0.1:{server.server_address[1]}/roslibjs_page.html"
               f"?ws=ws://127.0.0.1:{bridge.port}")
        out = run_js(["roslibjs_browser.mjs", url, str(tmp_path / "profile")])
    finally:
        server.shutdown()
        server.server_close()
    check(out)
