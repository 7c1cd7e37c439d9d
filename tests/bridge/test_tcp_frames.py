"""The ROS-TCP-Connector frame codec (unity_bridge/tcp_endpoint/frames.py) on its own, and the
``tcp_endpoint_port`` option's validation."""
import json
import struct

import pytest
from std_msgs.msg import String

from unity_bridge.config import BridgeConfig
from unity_bridge.node import build_config, parse_args
from unity_bridge.tcp_endpoint import frames
from unity_bridge.tcp_endpoint.endpoint import HANDSHAKE, serialize


def test_encode_is_little_endian_lengths_then_bytes():
    assert frames.encode("/a", b"xyz") == b"\x02\x00\x00\x00/a\x03\x00\x00\x00xyz"
    cmd = frames.command("__handshake", HANDSHAKE)
    (n,) = struct.unpack_from("<I", cmd)
    assert cmd[4:4 + n] == b"__handshake"
    body = json.loads(cmd[8 + n:])
    assert body["version"] == "v0.7.0" and json.loads(body["metadata"]) == {"protocol": "ROS1"}


def test_decoder_takes_any_split_and_several_frames_per_read():
    payload = serialize(String("hällo"))
    data = frames.encode("/t", payload) + frames.KEEPALIVE + frames.encode("/ü", b"") + frames.encode("__x", b"{}")
    want = [("/t", payload), ("", b""), ("/ü", b""), ("__x", b"{}")]
    assert frames.Decoder(1000).feed(data) == want
    for cut in range(len(data) + 1):
        d = frames.Decoder(1000)
        assert d.feed(data[:cut]) + d.feed(data[cut:]) == want, cut
        assert d.buffered() == 0
    d = frames.Decoder(1000)
    assert sum((d.feed(data[i:i + 1]) for i in range(len(data))), []) == want


def test_decoder_strips_nul_ends_and_reports_non_utf8_destinations():
    d = frames.Decoder(100)
    raw = b"\x03\x00\x00\x00/a\x00" + b"\x00\x00\x00\x00" + b"\x02\x00\x00\x00\xff\xfe\x01\x00\x00\x00z"
    assert d.feed(raw) == [("/a", b""), (None, b"z")]


@pytest.mark.parametrize("data, text", [
    (struct.pack("<I", frames.MAX_DESTINATION_BYTES + 1), "destination length"),
    (frames.encode("/t", b"")[:-4] + struct.pack("<I", 101), "max_frame_bytes (100)"),
])
def test_decoder_refuses_impossible_lengths_before_buffering_them(data, text):
    d = frames.Decoder(100)
    with pytest.raises(frames.FrameError, match=text.replace("(", r"\(").replace(")", r"\)")):
        d.feed(data)
    with pytest.raises(frames.FrameError):
        d.feed(frames.KEEPALIVE)  # out of step for good
    # Whole frames before the bad one still come out first.
    d = frames.Decoder(100)
    assert d.feed(frames.encode("/ok", b"1") + data) == [("/ok", b"1")]
    assert d.failed and text.split(" (")[0] in d.failed


def test_parse_command():
    assert frames.parse_command(b"") == {}
    assert frames.parse_command(b'{"srv_id": 3}') == {"srv_id": 3}
    for bad in (b"{", b"[1]", b"\xff"):
        with pytest.raises(ValueError):
            frames.parse_command(bad)


def test_tcp_endpoint_port_option():
    assert BridgeConfig().validate().tcp_endpoint_port == 0  # off by default
    cfg = build_config(parse_args(["--tcp-endpoint-port", "10000"]), lambda k, d: None)
    assert cfg.tcp_endpoint_port == 10000
    params = {"~tcp_endpoint_port": 10001}
    assert build_config(parse_args([]), lambda k, d: params.get(k, d)).tcp_endpoint_port == 10001
    for kw, text in (({"tcp_endpoint_port": 70000}, "tcp_endpoint_port: must be an integer"),
                     ({"tcp_endpoint_port": 9090, "port": 9090}, "also the websocket's port"),
                     ({"tcp_endpoint_port": 10000, "token": "s3cret"}, "no way to present a token")):
        with pytest.raises(ValueError, match=text):
            BridgeConfig(**kw).validate()
