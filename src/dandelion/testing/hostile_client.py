"""A bridge client for the hostile-client tests and bench, as a process of its own (so the test can SIGSTOP it):
connects, advertises a topic, subscribes to topics, advertises a service, says "ready <what>" on stdout,
and then either keeps answering (``--mode live``), never reads its socket again (``--mode stall``:
the websocket is driven by hand over a plain socket with a small receive buffer, so its TCP window fills),
or publishes ``--count`` messages on /hostile/<tag>/out as fast as it can (``--mode flood``: "flood start",
"flood done" on stdout) and then stays connected.

  python -m dandelion.testing.hostile_client PORT --mode live|stall --tag T [--subscribe TOPIC:TYPE ...]
"""
import argparse
import base64
import json
import os
import socket
import struct
import sys
import time


def frame(text):
    """One masked text frame, as a client must send it (RFC 6455 5.3)."""
    data = text.encode()
    mask = os.urandom(4)
    n = len(data)
    head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else
                            bytes([0x80 | 126]) + struct.pack("!H", n) if n < 65536 else
                            bytes([0x80 | 127]) + struct.pack("!Q", n))
    return head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data))


def handshake(port, rcvbuf):
    s = socket.socket()
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    buf = b""
    while b"\r\n\r\n" not in buf:
        chunk = s.recv(4096)
        if not chunk:
            raise SystemExit("handshake: connection closed")
        buf += chunk
    if b" 101 " not in buf.split(b"\r\n", 1)[0]:
        raise SystemExit(f"handshake refused: {buf[:200]!r}")
    return s


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("port", type=int)
    ap.add_argument("--mode", choices=["live", "stall", "flood"], required=True)
    ap.add_argument("--count", type=int, default=20000)
    ap.add_argument("--tag", required=True)
    ap.add_argument("--subscribe", action="append", default=[])
    args = ap.parse_args()
    tag = args.tag
    ops = [{"op": "advertise", "topic": f"/hostile/{tag}/out", "type": "std_msgs/String"},
           {"op": "advertise_service", "service": f"/hostile/{tag}/srv", "type": "std_srvs/Trigger"}]
    for spec in args.subscribe:
        topic, typ = spec.split(":")
        ops.append({"op": "subscribe", "topic": topic, "type": typ, "queue_length": 10})
    if args.mode == "stall":
        s = handshake(args.port, 4096)
        for op in ops:
            s.sendall(frame(json.dumps(op)))
        print("ready stall", flush=True)
        while True:            # alive, connected, never reads again
            time.sleep(3600)
    from websockets.sync.client import connect
    with connect(f"ws://127.0.0.1:{args.port}", open_timeout=10) as ws:
        for op in ops:
            ws.send(json.dumps(op))
        print(f"ready {args.mode}", flush=True)
        if args.mode == "flood":
            text = json.dumps({"op": "publish", "topic": f"/hostile/{tag}/out", "msg": {"data": "x" * 100}})
            print("flood start", flush=True)
            for _ in range(args.count):
                ws.send(text)
            print("flood done", flush=True)
        for message in ws:       # answers service calls and pings (websockets does) until stopped
            f = json.loads(message)
            if f.get("op") == "call_service":
                ws.send(json.dumps({"op": "service_response", "service": f["service"], "id": f.get("id"),
                                    "result": True, "values": {"success": True, "message": tag}}))


if __name__ == "__main__":
    sys.exit(main())
