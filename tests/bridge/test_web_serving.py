"""The browser lab's files on the bridge's own port: a plain HTTP GET gets the page and its scripts, a
websocket upgrade on the same port is a rosbridge client as before (ROS#-style raw frames, roslibpy), path
traversal is refused, and the token guards the websocket, not the public page."""
import asyncio
import json
import os
import socket

import pytest
import roslibpy
from websockets.asyncio.client import connect

from bridge_support import Raw, run, start_bridge
from unity_bridge.static_files import StaticFiles, WEB_DIR


def get(port, path, extra=b""):
    """One raw HTTP/1.1 GET: (status code, headers dict, body)."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(b"GET " + path.encode("latin-1") + b" HTTP/1.1\r\nHost: 127.0.0.1\r\n" + extra + b"\r\n")
        data = b""
        while True:
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    headers = {k.strip().lower(): v.strip() for k, v in (line.split(":", 1) for line in lines[1:])}
    return int(lines[0].split()[1]), headers, body


def test_get_root_returns_the_page_and_its_scripts(bridge):
    status, headers, body = get(bridge.port, "/")
    assert status == 200 and headers["content-type"].startswith("text/html")
    assert int(headers["content-length"]) == len(body)
    page = body.decode()
    for testid in ("connection", "state", "takeoff", "land", "reset", "emergency", "topology", "run-demo",
                   "haptics-log"):
        assert f'data-testid="{testid}"' in page, testid
    status, headers, body = get(bridge.port, "/vendor/three/build/three.module.js")
    assert status == 200 and headers["content-type"].startswith("text/javascript")
    assert body == open(os.path.join(WEB_DIR, "node_modules", "three", "build", "three.module.js"), "rb").read()
    status, _, body = get(bridge.port, "/vendor/roslib/dist/RosLib.js?v=1")
    assert status == 200 and b"Ros" in body


@pytest.mark.parametrize("path", ["/../config.py", "/%2e%2e/transport.py", "/vendor/../../transport.py",
                                  "/vendor/three/../../../node.py", "/node_modules/three/package.json",
                                  "/vendor/ws/index.js", "/vendor/three/package.json/..", "/..%2f..%2fetc/passwd",
                                  "/.gitignore", "/%5c..%5cnode.py", "/vendor/three/build/three.cjs",
                                  "/nothing-here.html", "//etc/passwd"])
def test_traversal_and_unlisted_files_are_refused(bridge, path):
    status, _, body = get(bridge.port, path)
    assert status == 404, (path, body[:200])
    assert b"not found" in body


def test_static_files_refuse_a_symlink_out_of_the_root(tmp_path):
    (tmp_path / "web").mkdir()
    (tmp_path / "secret.js").write_text("secret")
    (tmp_path / "web" / "index.html").write_text("<html></html>")
    os.symlink(tmp_path / "secret.js", tmp_path / "web" / "leak.js")
    files = StaticFiles(str(tmp_path / "web"))
    assert files.response("/")[0] == 200 and files.response("/")[2] == b"<html></html>"
    assert files.resolve("/leak.js") is None
    assert files.response("/leak.js")[0] == 404
    # Files are read once and re-read when they change (the page can be edited while the bridge runs).
    (tmp_path / "web" / "index.html").write_text("<html>edited, longer</html>")
    assert files.response("/")[2] == b"<html>edited, longer</html>"


def test_websocket_clients_on_the_same_port_are_unaffected(bridge):
    """Between and during page loads: a ROS#-style client (binary JSON in 1024-byte continuation frames) and
    roslibpy both get their answers, and the GETs opened no client session (/client_count)."""
    async def rossharp_topics():
        raw = Raw(await connect(f"ws://127.0.0.1:{bridge.port}", max_size=None, compression=None))
        try:
            frame = {"op": "call_service", "id": "rs:1", "service": "/rosapi/topics", "args": {},
                     "pad": "x" * 3000}
            data = json.dumps(frame, ensure_ascii=True).encode("ascii")
            get(bridge.port, "/")  # a page load while the client is connected
            await raw.send(data, binary=True, chunk=1024)
            answer, _ = await raw.recv_until(lambda f: f.get("op") == "service_response", 10)
            return answer
        finally:
            await raw.ws.close()

    for _ in range(3):
        assert get(bridge.port, "/")[0] == 200
    answer = run(rossharp_topics())
    assert answer["result"] is True and "/rosout" in answer["values"]["topics"]

    ros = roslibpy.Ros("127.0.0.1", bridge.port)
    ros.run(timeout=10)
    try:
        assert get(bridge.port, "/js/main.js")[0] == 200
        topics = ros.get_topics()
        assert "/rosout" in topics
        count = roslibpy.Topic(ros, "/client_count", "std_msgs/Int32")
        got = []
        count.subscribe(lambda m: got.append(m["data"]))
        for _ in range(100):
            if got:
                break
            asyncio.run(asyncio.sleep(0.05))
        assert got == [1], got  # this client alone
        for _ in range(3):
            assert get(bridge.port, "/")[0] == 200
        asyncio.run(asyncio.sleep(0.5))
        assert got == [1], f"a page load opened a client session: /client_count went {got}"
    finally:
        ros.close()


def test_the_token_guards_the_websocket_and_web_off_serves_nothing(roscore):   # the bridge needs a master
    b = start_bridge("--token", "s3cret", "--web", "false")
    try:
        status, _, body = get(b.port, "/")
        assert status == 404 and b"web is off" in body
    finally:
        b.stop()
    b = start_bridge("--token", "s3cret")
    try:
        assert get(b.port, "/")[0] == 200  # the page is public code; what it may do is the websocket's

        async def first_frame(path):
            async with connect(f"ws://127.0.0.1:{b.port}{path}") as ws:
                await ws.send(json.dumps({"op": "call_service", "id": "t", "service": "/rosapi/topics"}))
                return json.loads(await asyncio.wait_for(ws.recv(), 10))

        refused = run(first_frame("/"))
        assert refused.get("op") == "status" or refused.get("result") is False, refused
        allowed = run(first_frame("/?token=s3cret"))
        assert allowed["op"] == "service_response" and allowed["result"] is True
    finally:
        b.stop()
