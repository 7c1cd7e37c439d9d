"""FaultInjectingSource: any MocapSource with faults added on command, for tests and benchmarks.

The mock backend cannot make a body vanish or a connection drop, so tests wrap the real mock connection:
  * hide(name) / show(name): the body is left out of every frame until shown again (a body that leaves the
    capture volume);
  * corrupt(name) / show(name): the body's position becomes NaN (a body the system reports as occluded);
  * disconnect(): the next next_frame raises ConnectionLost and the wrapped connection is closed, as when
    the mocap host goes away; open() connects the wrapped source again.
command(text) takes the same as text ("hide cf2", "show cf2", "corrupt cf2", "disconnect") and returns ''
or what is wrong with the text. Commands may come from any thread.
"""
import threading

from dandelion.mocap.frame import Body, Frame
from dandelion.mocap.source import ConnectionLost, MocapSource


class FaultInjectingSource(MocapSource):
    def __init__(self, inner: MocapSource):
        self.inner = inner
        self.description = inner.description
        self._lock = threading.Lock()
        self._hidden, self._corrupt = set(), set()
        self._disconnect = False
        self.opens = 0

    def hide(self, name):
        with self._lock:
            self._hidden.add(name)

    def corrupt(self, name):
        with self._lock:
            self._corrupt.add(name)

    def show(self, name):
        with self._lock:
            self._hidden.discard(name)
            self._corrupt.discard(name)

    def disconnect(self):
        with self._lock:
            self._disconnect = True

    def command(self, text: str) -> str:
        words = str(text).split()
        if words == ["disconnect"]:
            self.disconnect()
            return ""
        if len(words) == 2 and words[0] in ("hide", "show", "corrupt"):
            getattr(self, words[0])(words[1])
            return ""
        return f"unknown fault {text!r} (hide <body> | show <body> | corrupt <body> | disconnect)"

    def open(self, timeout_s):
        with self._lock:
            self._disconnect = False
        self.inner.open(timeout_s)
        self.opens += 1

    def next_frame(self, timeout_s):
        with self._lock:
            drop = self._disconnect
            self._disconnect = False
            hidden, corrupt = set(self._hidden), set(self._corrupt)
        if drop:
            self.inner.close()
            raise ConnectionLost("connection dropped (injected)")
        frame = self.inner.next_frame(timeout_s)
        if frame is None or not (hidden or corrupt):
            return frame
        nan = float("nan")
        bodies = tuple(Body(b.name, (nan, nan, nan), b.quaternion) if b.name in corrupt else b
                       for b in frame.bodies if b.name not in hidden)
        return Frame(frame.t_s, bodies)

    def close(self):
        self.inner.close()

    @property
    def stale_skipped(self):
        return self.inner.stale_skipped
