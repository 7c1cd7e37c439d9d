"""One client's slow work in arrival order: items wait in a deque and one worker (started by ``spawn`` when
the first item arrives, ended when none is left) handles them one at a time. Shared by the websocket
ClientSession and the ROS-TCP-Connector Connection. No I/O."""
import collections


class SerialQueue:
    """``handle(item)`` runs on the worker; ``stopped()`` True (the client left) drops what still waits.
    ``lock`` is the owner's (re-entrant) lock, so the owner can test ``busy`` and push atomically."""

    def __init__(self, spawn, handle, stopped, lock):
        self._spawn, self._handle, self._stopped, self._lock = spawn, handle, stopped, lock
        self._items = collections.deque()
        self.busy = False  # a worker runs: later items must queue behind it to keep the order

    def __len__(self):
        return len(self._items)

    def push(self, item):
        with self._lock:
            self._items.append(item)
            if self.busy:
                return
            self.busy = True
        self._spawn(self._drain)

    def clear(self):
        with self._lock:
            self._items.clear()

    def _drain(self):
        while True:
            with self._lock:
                if not self._items or self._stopped():
                    self._items.clear()
                    self.busy = False
                    return
                item = self._items.popleft()
            self._handle(item)
