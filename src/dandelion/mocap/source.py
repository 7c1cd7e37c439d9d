"""Where frames come from: the MocapSource interface, its errors, the reconnect backoff, and
LibmotioncaptureSource, which runs motioncapture.connect in a worker process (dandelion.mocap.worker).

A source is used as: open(timeout_s) once, then next_frame(timeout_s) until it raises, then close().
  * open raises MocapError when no connection came up within timeout_s (fatal=True when retrying cannot
    help, e.g. a type the library does not know);
  * next_frame returns a Frame, or None when none arrived within timeout_s (the caller decides how long
    is too long), and raises ConnectionLost when the connection is gone; when several frames are waiting
    (the caller fell behind) it returns the newest and counts the others in ``stale_skipped``;
  * close may be called at any time, from any thread, more than once.
"""
import json
import os
import pickle
import select
import struct
import subprocess
import sys
import time

from dandelion.mocap.frame import Body, Frame

_LEN = struct.Struct("<I")
MAX_MESSAGE_BYTES = 16 * 1024 * 1024


class MocapError(RuntimeError):
    """No connection; ``fatal`` when retrying cannot help (a configuration problem). The text says what
    went wrong; the caller adds which system."""

    def __init__(self, text: str, fatal: bool = False):
        super().__init__(text)
        self.fatal = fatal


class ConnectionLost(MocapError):
    """An open connection stopped: the worker ended, the system reported an error, or the stream broke.
    The text says what happened; the caller adds which system."""


def encode(message) -> bytes:
    """One worker message on the wire: u32 little-endian length, then the pickled tuple."""
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    return _LEN.pack(len(data)) + data


def frame_from_message(message) -> Frame:
    """A Frame from a worker's ("frame", t_s, [(name, x, y, z, qx, qy, qz, qw), ...])."""
    _, t_s, bodies = message
    return Frame(float(t_s), tuple(Body(b[0], tuple(b[1:4]), tuple(b[4:8])) for b in bodies))


class Backoff:
    """Waits before reconnecting: initial_s, doubling on every failure up to max_s; reset() after a
    connection that delivered frames."""

    def __init__(self, initial_s: float, max_s: float):
        self.initial_s, self.max_s = float(initial_s), float(max_s)
        self.next_s = self.initial_s

    def next(self) -> float:
        s = self.next_s
        self.next_s = min(self.max_s, self.next_s * 2.0)
        return s

    def reset(self) -> None:
        self.next_s = self.initial_s


class MocapSource:
    """The interface (see the module docstring). ``description`` names the system in log lines;
    ``stale_skipped`` counts frames left out because a newer one was already waiting."""
    description = "mocap"
    stale_skipped = 0

    def open(self, timeout_s: float) -> None:
        raise NotImplementedError

    def next_frame(self, timeout_s: float):
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class LibmotioncaptureSource(MocapSource):
    """motioncapture.connect(kind, options) in a worker process whose messages arrive over a pipe."""

    WORKER = (sys.executable, "-m", "dandelion.mocap.worker")

    def __init__(self, kind: str, options: dict, description: str = None, worker=WORKER):
        """worker: the command of the worker process, its JSON spec appended (another worker speaking the
        same messages can stand in, e.g. bench/bench_mocap.py's paced one)."""
        self.kind, self.options = kind, {str(k): str(v) for k, v in options.items()}
        self.description = description or kind
        self.worker = tuple(worker)
        self.proc = None
        self._buf = bytearray()

    @property
    def worker_pid(self):
        return self.proc.pid if self.proc is not None else None

    def open(self, timeout_s: float) -> None:
        self.close()
        spec = json.dumps({"type": self.kind, "options": self.options, "parent_pid": os.getpid()})
        self._buf = bytearray()
        try:
            self.proc = subprocess.Popen([*self.worker, spec],
                                         stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, bufsize=0)
        except OSError as exc:
            raise MocapError(f"cannot start the worker {self.worker[0]}: {exc}") from None
        try:
            msg = self._read(time.monotonic() + timeout_s)
        except ConnectionLost as exc:
            self.close()
            raise MocapError(str(exc)) from None
        if msg is None:
            self.close()
            raise MocapError(f"no connection within {timeout_s:g} s")
        if msg[0] == "error":
            self.close()
            raise MocapError(msg[2], fatal=msg[1] == "type")
        if msg[0] != "connected":
            self.close()
            raise MocapError(f"unexpected first message {msg[0]!r} from the worker")

    def next_frame(self, timeout_s: float):
        if self.proc is None:
            raise ConnectionLost("not connected")
        msg = self._read(time.monotonic() + timeout_s)
        if msg is None:
            return None
        while msg[0] == "frame":            # frames that queued up while the caller was busy: newest wins
            newer = self._read(time.monotonic())
            if newer is None:
                break
            msg = newer
            self.stale_skipped += 1
        if msg[0] == "error":
            raise ConnectionLost(msg[2])
        return frame_from_message(msg)

    def close(self) -> None:
        proc, self.proc = self.proc, None
        if proc is None:
            return
        if proc.poll() is None:
            proc.kill()
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            pass
        if proc.stdout is not None:
            proc.stdout.close()

    def _read(self, deadline: float):
        """The next whole message, None at the deadline; ConnectionLost when the worker's stream ended."""
        proc = self.proc
        if proc is None:
            raise ConnectionLost("closed")
        fd = proc.stdout.fileno()
        while True:
            if len(self._buf) >= _LEN.size:
                (n,) = _LEN.unpack_from(self._buf)
                if n > MAX_MESSAGE_BYTES:
                    raise ConnectionLost(f"worker sent a {n}-byte message (limit {MAX_MESSAGE_BYTES})")
                if len(self._buf) >= _LEN.size + n:
                    data = bytes(self._buf[_LEN.size:_LEN.size + n])
                    del self._buf[:_LEN.size + n]
                    try:
                        msg = pickle.loads(data)
                    except Exception as exc:       # a broken stream: whatever unpickling raised
                        raise ConnectionLost(f"unreadable message from the worker: {exc!r}") from None
                    if not isinstance(msg, tuple) or not msg:
                        raise ConnectionLost(f"unexpected message from the worker: {msg!r:.80}")
                    return msg
            remaining = max(0.0, deadline - time.monotonic())   # past the deadline: only what is there
            try:
                ready, _, _ = select.select([fd], [], [], remaining)
            except (ValueError, OSError):    # closed from another thread
                raise ConnectionLost("closed") from None
            if not ready:
                return None
            try:
                chunk = os.read(fd, 65536)
            except OSError as exc:
                raise ConnectionLost(f"worker stream broke: {exc}") from None
            if not chunk:
                code = proc.wait(timeout=5.0) if proc.poll() is None else proc.returncode
                raise ConnectionLost(f"worker process ended (exit code {code})")
            self._buf += chunk
