"""The ROS-TCP-Connector server: an asyncio TCP server feeding endpoint.Connection, one per Unity instance.

Per connection: frames are cut from the stream by frames.Decoder and handed to the Connection in order;
what the Connection queues in its Outbox is written by ``_flush`` on the event loop (woken from any
thread), at most as fast as the socket takes it (asyncio's write flow control): a slow Unity only fills its
own bounded queues. Reading stops while the connection's serial backlog is over ``max_inbound_backlog``
(TCP pushes back), and while frames wait for the connection's inbound rate (``max_inbound_rate_hz``,
inbound_rate.py). A frame whose lengths cannot be right gets an ``__error`` and the connection is closed:
the stream cannot be read on after it.
"""
import asyncio
import collections
import logging
import socket
import time

from ..inbound_rate import HeldLog, InboundRate
from ..protocol.outbox import Outbox
from . import frames

log = logging.getLogger("unity_bridge")

_QUICKACK = getattr(socket, "TCP_QUICKACK", None)  # Linux only
_WRITE_BATCH = 64  # frames joined into one write
_READ_BURST = 64   # frames handled per turn of the event loop; then the loop's other work (writes) runs


class _UnityProtocol(asyncio.Protocol):
    def __init__(self, server):
        self.server = server
        self.cfg = server.config
        self.conn = None
        self.transport = None
        self.closed = False
        self._paused = False   # the transport's buffer is full (pause_writing)
        self._ack_sock = None
        self._reading_paused = False  # for the serial backlog
        self._burst_paused = False    # while frames of one read are still being handled
        self._frames = collections.deque()  # frames read but not handled yet
        self.rate = None                    # InboundRate when max_inbound_rate_hz bounds this connection
        self.rate_holds = 0
        self.rate_held_s = 0.0
        self._rate_holding = False          # frames have been waiting for the rate since the last empty queue

    # ----------------------------------------------------------------- lifecycle
    def connection_made(self, transport):
        self.transport = transport
        self.loop = asyncio.get_running_loop()
        peer = transport.get_extra_info("peername")
        self.peer = "%s:%s" % tuple(peer[:2]) if peer else "?"
        cfg = self.cfg
        endpoint = self.server.endpoint
        if endpoint.count() >= cfg.max_clients:
            log.warning("tcp endpoint: refusing %s: %d Unity connections (max_clients)", self.peer, cfg.max_clients)
            transport.write(frames.command("__error", {"text": f"unity_bridge: max_clients ({cfg.max_clients}) "
                                                               "reached; connection refused"}))
            transport.close()
            return
        sock = transport.get_extra_info("socket")
        if cfg.tcp_quickack and _QUICKACK is not None and sock is not None:
            self._ack_sock = sock
            self._quickack()
        self.decoder = frames.Decoder(cfg.max_frame_bytes)
        outbox = Outbox(time.monotonic, self._wake, control_limit=cfg.control_queue_length,
                        default_queue_length=cfg.default_queue_length)
        self.conn = endpoint.open(outbox, self.peer)
        self.server.protocols.add(self)
        if cfg.max_inbound_rate_hz > 0:
            self.rate = InboundRate(cfg.max_inbound_rate_hz, cfg.inbound_burst)
            self._held_log = HeldLog(log, f"tcp endpoint: Unity {self.conn.id} ({self.peer})",
                                     cfg.max_inbound_rate_hz, lambda: (self.rate_holds, self.rate_held_s))

    def connection_lost(self, exc):
        if self.conn is not None and not self.closed:
            while self._frames:  # read before the end (waiting for the rate or their turn): handled, not lost
                self.conn.receive(*self._frames.popleft())
            if self.rate_holds:
                log.info("tcp endpoint: Unity %d (%s): held to max_inbound_rate_hz %g: reading paused %d times, "
                         "%.1f s in all, over %d messages", self.conn.id, self.peer, self.cfg.max_inbound_rate_hz,
                         self.rate_holds, self.rate_held_s, self.rate.messages)
        self.closed = True
        self.server.protocols.discard(self)
        if self.conn is not None:
            # Fail waiting ROS callers and drop registrations now, off the loop (master calls block).
            fut = self.loop.run_in_executor(None, self.server.endpoint.close, self.conn)
            self.server.closing.add(fut)
            fut.add_done_callback(self.server.closing.discard)

    # ----------------------------------------------------------------- reading
    def data_received(self, data):
        if self.conn is None or self.closed:
            return
        try:
            self._frames.extend(self.decoder.feed(data))
        except frames.FrameError as e:
            self._fatal(str(e))
            return
        if self._ack_sock is not None:
            self._quickack()
        self._handle_frames()

    def _handle_frames(self):
        """Up to _READ_BURST frames now; the rest on the next turns of the loop, with reading paused meanwhile,
        so that one read of thousands of small frames does not hold up the writes to this and other clients
        (a subscriber's lane would overflow while its writer waits for the loop)."""
        if self.closed:
            return
        conn, pending, rate = self.conn, self._frames, self.rate
        for _ in range(min(_READ_BURST, len(pending))):
            if rate is not None:
                now = time.monotonic()
                if rate.wait_s(now):
                    self._wait_for_rate(rate.wait_s(now, min(len(pending), _READ_BURST)))
                    return
                rate.take()
            conn.receive(*pending.popleft())
        if pending:
            if not self._burst_paused:
                self._burst_paused = True
                self.transport.pause_reading()
            self.loop.call_soon(self._handle_frames)
            return
        self._rate_holding = False
        if self.decoder.failed:
            self._fatal(self.decoder.failed)
            return
        if self._burst_paused:
            self._burst_paused = False
            if not self._reading_paused:
                self.transport.resume_reading()
        if conn.backlog() > self.cfg.max_inbound_backlog and not self._reading_paused:
            self._reading_paused = True
            self.transport.pause_reading()
            self.loop.call_later(0.002, self._check_backlog)

    def _wait_for_rate(self, wait_s):
        """Frames wait for tokens: reading paused (the socket's buffers fill, TCP slows the sender), the next
        turn when the next batch may go. Nothing is dropped."""
        if not self._burst_paused:
            self._burst_paused = True
            self.transport.pause_reading()
        if not self._rate_holding:
            self._rate_holding = True
            self.rate_holds += 1
            self._held_log()
        self.rate_held_s += wait_s
        self.loop.call_later(wait_s, self._handle_frames)

    def _check_backlog(self):
        if self.closed:
            return
        if self.conn.backlog() > self.cfg.max_inbound_backlog and not self.conn.closed:
            self.loop.call_later(0.002, self._check_backlog)
            return
        self._reading_paused = False
        if not self._burst_paused:
            self.transport.resume_reading()

    def _fatal(self, text):
        log.warning("tcp endpoint: Unity %d (%s): %s; closing the connection", self.conn.id, self.peer, text)
        self.transport.pause_reading()
        self._flush()
        self.transport.write(frames.command("__error", {"text": f"{text}; closing the connection"}))
        self.transport.close()

    def _quickack(self):
        try:
            self._ack_sock.setsockopt(socket.IPPROTO_TCP, _QUICKACK, 1)
        except OSError:
            self._ack_sock = None

    # ----------------------------------------------------------------- writing
    def _wake(self):  # any thread: the outbox has something after being idle
        if not self.closed:
            try:
                self.loop.call_soon_threadsafe(self._flush)
            except RuntimeError:
                pass  # the loop is closed: shutting down

    def _flush(self):
        if self.closed or self.transport.is_closing():
            return
        outbox = self.conn.outbox
        while not self._paused:
            batch = []
            while len(batch) < _WRITE_BATCH:
                got, _ = outbox.pop()  # lanes have no throttle here, so nothing waits on a timer
                if not got:
                    break
                batch.extend(got)
            if not batch:
                return
            self.transport.write(b"".join(batch))  # may call pause_writing: then stop until resumed

    def pause_writing(self):
        self._paused = True

    def resume_writing(self):
        self._paused = False
        self._flush()


class TcpEndpointServer:
    """Listens on ``config.address``:``config.tcp_endpoint_port``."""

    def __init__(self, endpoint, config):
        self.endpoint = endpoint
        self.config = config
        self.server = None
        self.port = None
        self.protocols = set()
        self.closing = set()

    async def start(self):
        loop = asyncio.get_running_loop()
        self.server = await loop.create_server(lambda: _UnityProtocol(self), self.config.address or None,
                                               self.config.tcp_endpoint_port, reuse_address=True)
        self.port = self.server.sockets[0].getsockname()[1]
        return self

    async def close(self):
        """Stop listening, close every connection, wait (bounded) for their cleanup."""
        if self.server is None:
            return
        self.server.close()
        for p in list(self.protocols):
            p.transport.close()
        await asyncio.sleep(0)
        if self.closing:
            await asyncio.wait(list(self.closing), timeout=5.0)
