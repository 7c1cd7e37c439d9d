"""The simulated swarm's UDP I/O: one socket per drone, all served by one thread through one selector.

Each drone's ``UdpLink`` carries its port, the client last heard from, its counters and its link faults
(loss, one-way latency, hung, dead); ``UdpIo`` applies those faults both ways, holds delayed datagrams on one
heap, and hands every datagram that gets through to ``handle(k, data, addr)``. Changes to the selector run in
the I/O thread (``call_in_io``) so they never race its ``select()``. No CRTP here: server.py answers.
"""
from dataclasses import dataclass
import heapq
import selectors
import socket
import threading

DEFAULT_BASE_PORT = 19850
MAX_DATAGRAM = 64             # a CRTP packet over UDP is at most 32 bytes; more is cut
DRAIN_BATCH = 256             # datagrams read from one socket before the selector is asked again
POLL_S = 0.1                  # the I/O thread's longest wait (stop flag, delayed datagrams)


@dataclass
class UdpLink:
    """One drone's port and link state. drop: fraction lost each way; latency_s: one-way delay added;
    hung: datagrams read and discarded, nothing sent; dead: the port is closed."""
    port: int
    sock: socket.socket = None
    client: tuple = None
    drop: float = 0.0
    latency_s: float = 0.0
    hung: bool = False
    dead: bool = False
    rx: int = 0
    tx: int = 0
    dropped: int = 0

    @property
    def silent(self) -> bool:
        return self.dead or self.hung


class UdpIo:
    """The sockets of ``links`` (a list of UdpLink, shared with the caller) on ``host``.

    handle(k, data, addr): called in the I/O thread (or when a delayed datagram falls due) for each datagram
    to drone k that the link's faults let through. prng: the ``random.Random`` that decides the losses.
    """

    def __init__(self, links, host, clock, prng, handle, names):
        self.links = links
        self.host = host
        self.clock = clock
        self._prng = prng
        self._handle = handle
        self._names = names
        self._lock = threading.Lock()
        self._delayed = []            # heap of (due, seq, kind, k, data, addr)
        self._seq = 0
        self._calls = []
        self._sel = None
        self._wake_r = self._wake_w = None
        self._thread = None
        self._running = False

    # ------------------------------------------------------------------ sockets
    def open(self):
        """Bind every drone's port (raises OSError naming the drone and port, with nothing left open)."""
        self._sel = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)
        opened = []
        try:
            for k in range(len(self.links)):
                self.open_socket(k)
                opened.append(k)
        except OSError:
            for k in opened:
                self.close_socket(k)
            self._close_selector()
            raise

    def open_socket(self, k):
        lk = self.links[k]
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((self.host, lk.port))
        except OSError as exc:
            s.close()
            raise OSError(f"sim {self._names[k]}: cannot bind UDP {self.host}:{lk.port}: {exc}") from None
        s.setblocking(False)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        lk.port = s.getsockname()[1]
        lk.sock, lk.dead, lk.client = s, False, None
        self._sel.register(s, selectors.EVENT_READ, k)

    def close_socket(self, k):
        lk = self.links[k]
        if lk.sock is not None:
            try:
                self._sel.unregister(lk.sock)
            except (KeyError, ValueError):
                pass
            lk.sock.close()
            lk.sock = None

    def _close_selector(self):
        self._sel.close()
        self._wake_r.close()
        self._wake_w.close()

    # ------------------------------------------------------------------ the thread
    def start(self):
        """Serve the opened sockets from the I/O thread."""
        self._running = True
        self._thread = threading.Thread(target=self._loop, name="sim-io", daemon=True)
        self._thread.start()

    def stop(self):
        """Stop the thread and close every socket."""
        self._running = False
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        for k in range(len(self.links)):
            self.close_socket(k)
        self._close_selector()

    def in_io_thread(self) -> bool:
        return threading.current_thread() is self._thread

    def call_in_io(self, fn):
        """Run fn in the I/O thread (selector changes must not race its select()); wait for it."""
        if self._thread is None or self.in_io_thread():
            return fn()
        done = threading.Event()
        box = {}

        def call():
            try:
                box["r"] = fn()
            except Exception as exc:  # noqa: BLE001 - handed back to the caller
                box["e"] = exc
            done.set()
        with self._lock:
            self._calls.append(call)
        self._wake()
        if not done.wait(5):
            raise TimeoutError("sim I/O thread did not respond")
        if "e" in box:
            raise box["e"]
        return box.get("r")

    def _wake(self):
        if self._wake_w is not None:
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass

    def _loop(self):
        while self._running:
            with self._lock:
                due = self._delayed[0][0] if self._delayed else None
            timeout = POLL_S if due is None else max(0.0, min(POLL_S, due - self.clock()))
            try:
                events = self._sel.select(timeout)
            except (OSError, ValueError):
                events = []
            for key, _ in events:
                k = key.data
                if k is None:
                    try:
                        while self._wake_r.recv(4096):
                            pass
                    except (BlockingIOError, OSError):
                        pass
                    continue
                self._drain(k)
            self._flush_delayed()
            with self._lock:
                calls, self._calls = self._calls, []
            for c in calls:
                c()

    # ------------------------------------------------------------------ datagrams in and out
    def _drain(self, k):
        lk = self.links[k]
        for _ in range(DRAIN_BATCH):
            if lk.sock is None:
                return
            try:
                data, addr = lk.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                # An ICMP error from a vanished client surfaces here; the port stays open.
                continue
            self.receive(k, data, addr)

    def _lost(self, lk) -> bool:
        if lk.drop > 0 and self._prng.random() < lk.drop:
            lk.dropped += 1
            return True
        return False

    def receive(self, k, data, addr):
        """A datagram read from drone k's socket: through the link's faults to ``handle``."""
        lk = self.links[k]
        if lk.silent or self._lost(lk):
            return
        if lk.latency_s > 0:
            self._delay(self.clock() + lk.latency_s, "in", k, data, addr)
            return
        self._deliver(k, data, addr)

    def _deliver(self, k, data, addr):
        self.links[k].rx += 1
        self._handle(k, data, addr)

    def send(self, k, data, addr=None):
        """Send a datagram from drone k to addr (default: its client) through the link's faults."""
        lk = self.links[k]
        if lk.silent:
            return
        addr = addr or lk.client
        if addr is None or self._lost(lk):
            return
        if lk.latency_s > 0:
            self._delay(self.clock() + lk.latency_s, "out", k, data, addr)
            return
        self._sendto(k, data, addr)

    def _sendto(self, k, data, addr):
        lk = self.links[k]
        s = lk.sock
        if s is None or lk.silent:
            return
        try:
            s.sendto(data, addr)
            lk.tx += 1
        except OSError:
            pass   # client gone (ECONNREFUSED) or buffer full: UDP, the firmware would not know either

    def _delay(self, due, kind, k, data, addr):
        with self._lock:
            self._seq += 1
            first = not self._delayed or due < self._delayed[0][0]
            heapq.heappush(self._delayed, (due, self._seq, kind, k, data, addr))
        if first and not self.in_io_thread():
            self._wake()

    def _flush_delayed(self):
        now = self.clock()
        while True:
            with self._lock:
                if not self._delayed or self._delayed[0][0] > now:
                    return
                _, _, kind, k, data, addr = heapq.heappop(self._delayed)
            if kind == "in":
                if not self.links[k].silent:
                    self._deliver(k, data, addr)
            else:
                self._sendto(k, data, addr)
