"""A ROS-TCP-Connector client written from the protocol (as Unity's ROSConnection speaks it), for the
endpoint tests and the benchmark: blocking socket, little-endian u32 length-prefixed destination and
payload, JSON for ``__`` system commands, 8 zero bytes as keepalive."""
import io
import json
import socket
import struct
import time


def ser(msg):
    b = io.BytesIO()
    msg.serialize(b)
    return b.getvalue()


def frame(dest, payload):
    d = dest.encode() if isinstance(dest, str) else dest
    return struct.pack("<I", len(d)) + d + struct.pack("<I", len(payload)) + payload


class TcpUnity:
    def __init__(self, port, host="127.0.0.1", nodelay=True):
        self.sock = socket.create_connection((host, port), timeout=10)
        if nodelay:
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buf = b""
        self.pos = 0  # read position in buf
        self.seen = []

    def send_raw(self, data):
        self.sock.sendall(data)

    def send(self, dest, payload):
        self.sock.sendall(frame(dest, payload))

    def command(self, name, params=None):
        self.send(name, json.dumps(params or {}).encode())

    def keepalive(self):
        self.sock.sendall(b"\0" * 8)

    def _need(self, n, deadline):
        """Until ``n`` bytes past the read position are buffered."""
        while len(self.buf) - self.pos < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no complete frame in time")
            self.sock.settimeout(left)
            try:
                chunk = self.sock.recv(65536)
            except socket.timeout:
                raise TimeoutError("no complete frame in time") from None
            if not chunk:
                raise EOFError("the endpoint closed the connection")
            self.buf = self.buf[self.pos:] + chunk  # drop what was read only when more arrives
            self.pos = 0

    def recv(self, timeout_s=5.0):
        """-> (destination, payload bytes); a system command's payload comes back parsed (dict)."""
        deadline = time.monotonic() + timeout_s
        self._need(4, deadline)
        (dlen,) = struct.unpack_from("<I", self.buf, self.pos)
        self._need(8 + dlen, deadline)
        p = self.pos
        dest = self.buf[p + 4:p + 4 + dlen].decode()
        (plen,) = struct.unpack_from("<I", self.buf, p + 4 + dlen)
        self._need(8 + dlen + plen, deadline)
        p = self.pos
        payload = self.buf[p + 8 + dlen:p + 8 + dlen + plen]
        self.pos = p + 8 + dlen + plen
        if dest.startswith("__"):
            payload = json.loads(payload.decode())
        self.seen.append((dest, payload))
        return dest, payload

    def recv_until(self, pred, timeout_s=5.0):
        """Frames until ``pred(dest, payload)``; -> ((dest, payload), frames before it)."""
        deadline = time.monotonic() + timeout_s
        before = []
        while True:
            try:
                got = self.recv(max(0.0, deadline - time.monotonic()))
            except TimeoutError:
                raise AssertionError(f"no matching frame within {timeout_s} s; got {before[-10:]}") from None
            if pred(*got):
                return got, before
            before.append(got)

    def close(self):
        try:
            self.sock.close()
        except OSError:
            pass
