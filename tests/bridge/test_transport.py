"""The websocket transport's prompt ACKs and the bridge's options (no ROS needed)."""
import asyncio
import json
import socket

import pytest
from websockets.asyncio.client import connect
from websockets.asyncio.server import serve

from unity_bridge.config import BridgeConfig
from unity_bridge.node import build_config, flag, parse_args
from unity_bridge.transport import PromptAckConnection


async def _quickack_after_each_read(create_connection, n=20):
    """Round trips through a server that reports, for every message it reads, whether its socket is in
    quick-ACK mode (TCP_QUICKACK reads 1) or delayed-ACK "pingpong" mode (0)."""
    async def handler(ws):
        sock = ws.transport.get_extra_info("socket")
        async for _ in ws:
            await ws.send(json.dumps(sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK)))
    async with serve(handler, "127.0.0.1", 0, create_connection=create_connection) as srv:
        port = next(iter(srv.sockets)).getsockname()[1]
        async with connect(f"ws://127.0.0.1:{port}") as c:
            out = []
            for _ in range(n):
                await c.send("x")
                out.append(json.loads(await c.recv()))
            return out


@pytest.mark.skipif(not hasattr(socket, "TCP_QUICKACK"), reason="TCP_QUICKACK is Linux-only")
def test_every_read_is_acknowledged_at_once():
    # Without it the kernel sees a request/response socket and delays its ACKs (pingpong mode): a client
    # with Nagle on then holds its next small frame until that ACK (up to 40 ms). With it, the socket is out
    # of pingpong mode after every read the server makes.
    plain = asyncio.run(_quickack_after_each_read(None))
    prompt = asyncio.run(_quickack_after_each_read(PromptAckConnection))
    assert prompt == [1] * len(prompt)
    assert 0 in plain, "this kernel never delays ACKs here: the contrast the option exists for is gone"


def test_tcp_quickack_option_from_cli_params_and_validation():
    assert build_config(parse_args([]), lambda name, d: d).tcp_quickack is True
    assert build_config(parse_args(["--tcp-quickack", "false"]), lambda name, d: d).tcp_quickack is False
    params = {"~tcp_quickack": "off"}
    assert build_config(parse_args([]), lambda name, d: params.get(name, d)).tcp_quickack is False
    params = {"~tcp_quickack": False}
    assert build_config(parse_args([]), lambda name, d: params.get(name, d)).tcp_quickack is False
    for text, want in (("yes", True), ("1", True), ("No", False), ("0", False)):
        assert flag(text) is want
    with pytest.raises(SystemExit):
        parse_args(["--tcp-quickack", "maybe"])
    params = {"~tcp_quickack": "maybe"}
    with pytest.raises(ValueError, match="tcp_quickack.*'maybe'"):
        build_config(parse_args([]), lambda name, d: params.get(name, d)).validate("unity_bridge")


@pytest.mark.parametrize("key,value", [
    ("address", "not-an-ip"), ("port", 70000), ("max_clients", 0), ("max_frame_bytes", -1),
    ("client_service_timeout_s", 0), ("ping_interval_s", -1), ("tcp_quickack", "yes"), ("token", 5),
    ("topics_glob", [1, 2]),
])
def test_bad_options_are_named(key, value):
    with pytest.raises(ValueError, match=f"/bridge_under_test: {key}:"):
        BridgeConfig(**{key: value}).validate("/bridge_under_test")
