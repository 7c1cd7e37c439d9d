"""The websocket transport: a ``websockets`` asyncio server feeding the protocol core.

Per client: one reader (frames -> ClientSession.receive, with read backpressure when the client's serial
backlog is full) and one writer draining the client's Outbox; a frame for a client with nothing queued
goes out at once from the thread that made it (BridgeConnection.try_send_now). A slow client only ever
blocks its own writer (its Outbox drops oldest and counts), never the ROS callbacks or the other clients.
websockets reassembles continuation frames (ROS# sends 1024-byte ones) and enforces ``max_size``.
"""
import asyncio
import collections
import http
import logging
import os
import socket
import threading
import time
import urllib.parse

from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.frames import Frame, Opcode
from websockets.protocol import State

from .inbound_rate import HeldLog, InboundRate
from .protocol.outbox import Outbox
from .stall import StallClock, watch
from .static_files import StaticFiles

log = logging.getLogger("unity_bridge")


_QUICKACK = getattr(socket, "TCP_QUICKACK", None)  # Linux only
_DIRECT_BURST = 16  # messages taken directly per read; then the handler's turn (fairness, as its sleep(0))
_DATA_OPCODES = frozenset((Opcode.TEXT, Opcode.BINARY, Opcode.CONT))
_PACED_BATCH = 16  # messages handed on per turn once a client is held to its inbound rate


class BridgeConnection(ServerConnection):
    """A websockets ServerConnection with three latency measures, each switched by a class attribute
    (``quickack``, ``direct_write``, ``direct_read``; WebsocketServer makes a subclass from the config).

    Prompt ACKs (``tcp_quickack``): clients that leave Nagle's algorithm on hold back each small frame until
    the previous one is acknowledged: roslibpy 2.1 does (its twisted socket has TCP_NODELAY off: read back
    with getsockopt), and .NET's Socket/TcpClient, under ROS#'s websocket clients, default to NoDelay=false.
    The kernel delays the ACKs of a socket it thinks is interactive by up to 40 ms, unless data flows back to
    piggyback them; so a client that streams a 90 Hz hand pose and then sends a ping or a contact event
    waited up to 40 ms (measured: p99 45.7 ms, 8.5 ms with 100 Hz streams back). TCP_QUICKACK is not sticky
    on Linux (the kernel may return to delayed ACKs), so it is set again after every read; setting it also
    sends an ACK that is already pending.

    Direct writes (``direct_write``): a frame produced while nothing is queued for this client (the common
    case: a ROS message arriving on rospy's receive thread for an idle client) is written to the socket by
    the producing thread itself, instead of waking the event loop and the client's writer task to do it
    (measured: that hand-off was 0.07 ms of the idle round trip at the median). It is safe because
    - every write websockets makes goes through ``send_data``, which here holds the same lock;
    - a frame is written directly only while the transport's buffer is empty (nothing of an earlier frame is
      still waiting in asyncio) and the connection is open; otherwise the caller queues it as before;
    - the frame is sent with one non-blocking send on a duplicate of the socket's descriptor, which is
      closed under the lock in ``connection_lost`` (before asyncio closes its own), so a descriptor number
      reused by another connection is never written to. If the kernel takes only part of the frame (a slow
      client), the rest goes to the transport ahead of anything else, and later frames queue behind it;
    - the bridge never sends a websocket message in fragments (protocol-level fragments are whole
      messages), so a direct frame cannot land inside one.

    Direct reads (``direct_read``): see ``read_directly`` and ``process_event``.

    Inbound rate (``max_inbound_rate_hz``, ``inbound_burst``): every complete message takes a token of the
    connection's bucket (inbound_rate.py). A message that finds none, and every frame read after it, waits in
    order in ``_paced`` with reading paused; ``_drain`` hands them on as the tokens come (``_PACED_BATCH`` at a
    time) and resumes reading once none waits. Reading is paused for two reasons, the bucket and websockets'
    own assembler (its queue of messages the handler has not taken); ``_hold``/``_release`` keep both, so one
    cannot resume what the other paused."""

    quickack = True
    direct_write = True
    direct_read = True
    _ack_sock = None
    _direct_sock = None
    _rest = b""
    _reader = None       # (take(message), ready() -> bool) from the handler: direct reads on
    _queued = 0          # messages handed to websockets' assembler that the handler has not taken yet
    _fragmented = False  # a message in continuation frames is arriving: all of it goes to the assembler
    _burst = 0           # messages taken directly in this read
    stall = None         # StallClock: since when writing is paused (stall.py)
    inbound_rate_hz = 0.0  # 0 = no bound
    inbound_burst = 1
    rate = None          # InboundRate, when bounded
    rate_holds = 0       # times reading was paused for the rate
    rate_held_s = 0.0    # and for how long in all
    _paced = ()          # frames read that wait for the rate (a deque once bounded)
    on_rate_hold = None  # called when a pause for the rate starts: the handler's log (HeldLog)

    def connection_made(self, transport):
        super().connection_made(transport)
        self._wlock = threading.Lock()
        self._holding = set()
        self.recv_messages.pause = lambda: self._hold("queue")
        self.recv_messages.resume = lambda: self._release("queue")
        if self.inbound_rate_hz > 0:
            self.rate = InboundRate(self.inbound_rate_hz, self.inbound_burst)
            self._paced = collections.deque()
        sock = transport.get_extra_info("socket")
        if sock is None or sock.family not in (socket.AF_INET, socket.AF_INET6):
            return
        if self.quickack and _QUICKACK is not None:
            self._ack_sock = sock
            self._quickack()
        if self.direct_write:
            try:
                self._direct_sock = socket.socket(fileno=os.dup(sock.fileno()))
                self._direct_sock.setblocking(False)
            except OSError:
                self._direct_sock = None

    def data_received(self, data):
        self._burst = 0
        super().data_received(data)
        if self._ack_sock is not None:
            self._quickack()

    # ------------------------------------------------------------ direct reads
    def read_directly(self, take, ready):
        """From now on, a complete message that arrives while nothing is waiting in websockets' assembler
        goes straight to ``take(message)`` from ``data_received`` (on the event loop), instead of waking the
        handler task to fetch it; ``ready()`` False (backpressure, closing) sends it the slow way."""
        if self.direct_read:
            self._reader = (take, ready)

    def taken(self):
        """The handler got one message from the assembler (``async for message in ws``)."""
        self._queued -= 1

    def process_event(self, event):
        if not isinstance(event, Frame) or event.opcode not in _DATA_OPCODES:
            return super().process_event(event)  # the handshake request, pings, pongs, close
        if self.rate is not None and (self._paced or (event.fin and self._rate_wait())):
            self._paced.append(event)  # it and all after it wait their turn, in order; reading stops
            return
        if self.rate is not None and event.fin:
            self.rate.take()
        self._hand_on(event)

    def _hand_on(self, event):
        if (self._reader is not None and event.fin and event.opcode is not Opcode.CONT
                and not self._fragmented and self._queued == 0 and self._burst < _DIRECT_BURST):
            take, ready = self._reader
            if ready():
                try:
                    message = event.data.decode() if event.opcode is Opcode.TEXT else bytes(event.data)
                except UnicodeDecodeError:
                    pass  # websockets' assembler closes with 1007, as without direct reads
                else:
                    self._burst += 1
                    take(message)
                    return
        if event.opcode is not Opcode.CONT:
            self._fragmented = not event.fin
        elif event.fin:
            self._fragmented = False
        if event.fin:
            self._queued += 1
        super().process_event(event)

    # ------------------------------------------------------------ the inbound rate (inbound_rate.py)
    def _rate_wait(self):
        """True (and the drain scheduled, reading paused) when the next message must wait for a token."""
        wait_s = self.rate.wait_s(time.monotonic())
        if not wait_s:
            return False
        self._hold("rate")
        self.rate_holds += 1
        if self.on_rate_hold is not None:
            self.on_rate_hold()
        self._schedule_drain(wait_s)
        return True

    def _schedule_drain(self, wait_s):
        self.rate_held_s += wait_s
        self.loop.call_later(wait_s, self._drain)

    def _drain(self):
        """Hand on what waits, as the bucket allows; again when the next batch's tokens are there; reading
        resumes once nothing waits."""
        paced, rate = self._paced, self.rate
        self._burst = 0
        while paced:
            event = paced[0]
            if event.fin:
                now = time.monotonic()
                if self.transport.is_closing():
                    pass  # the rest goes on now: the connection ends, its messages still count
                elif rate.wait_s(now):
                    self._schedule_drain(rate.wait_s(now, min(len(paced), _PACED_BATCH)))
                    return
                rate.take()
            paced.popleft()
            self._hand_on(event)
        self._release("rate")

    # ------------------------------------------------------------ read pauses (rate, assembler)
    def _hold(self, why):
        if not self._holding:
            self.transport.pause_reading()
        self._holding.add(why)

    def _release(self, why):
        if why in self._holding:
            self._holding.discard(why)
            if not self._holding and not self.transport.is_closing():
                self.transport.resume_reading()

    def _quickack(self):
        try:
            self._ack_sock.setsockopt(socket.IPPROTO_TCP, _QUICKACK, 1)
        except OSError:
            self._ack_sock = None  # closed, or not TCP after all: nothing to acknowledge

    # ------------------------------------------------------------ direct writes
    def send_data(self):
        with self._wlock:
            self._write_rest()
            super().send_data()

    def _write_rest(self):  # the lock is held; on the event loop
        if self._rest:
            rest, self._rest = self._rest, b""
            self.transport.write(rest)

    def _flush_rest(self):
        with self._wlock:
            if not self.transport.is_closing():
                self._write_rest()

    def try_send_now(self, text):
        """Write one text frame now, from any thread. True when it is written (or, for its tail, handed to
        the transport in order); False when the caller must queue it (see the class docstring)."""
        with self._wlock:
            sock = self._direct_sock
            if (sock is None or self._rest or self.protocol.state is not State.OPEN
                    or self.transport.is_closing() or self.transport.get_write_buffer_size()):
                return False
            data = Frame(Opcode.TEXT, text.encode()).serialize(mask=False)
            try:
                n = sock.send(data)
            except OSError:  # full (BlockingIOError), or failing: the event loop sees it and closes
                return False
            if n < len(data):
                self._rest = data[n:]
                self.loop.call_soon_threadsafe(self._flush_rest)
            return True

    # ------------------------------------------------------------ a client that stopped reading (stall.py)
    def pause_writing(self):
        if self.stall is not None:
            self.stall.paused(time.monotonic())
        super().pause_writing()

    def resume_writing(self):
        if self.stall is not None:
            self.stall.resumed(time.monotonic())
        super().resume_writing()

    def connection_lost(self, exc):
        if self._paced:
            self._drain()  # read before the end: handed on, not lost (transport closing: no waiting)
        with self._wlock:
            if self._direct_sock is not None:
                self._direct_sock.close()
                self._direct_sock = None
            self._rest = b""
        super().connection_lost(exc)


class WebsocketServer:
    def __init__(self, bridge, config):
        self.bridge = bridge
        self.config = config
        self.server = None
        self.port = None
        self.static = StaticFiles() if config.web else None

    async def start(self):
        cfg = self.config
        self.server = await serve(
            self._handle, cfg.address or None, cfg.port,
            max_size=cfg.max_frame_bytes,
            compression=None,  # permessage-deflate costs more CPU than our small frames save
            ping_interval=cfg.ping_interval_s or None, ping_timeout=cfg.ping_interval_s or None,
            process_request=self._process_request,
            close_timeout=2.0,  # bounded shutdown even when a client never answers the close
            create_connection=type("BridgeConnection", (BridgeConnection,),
                                   {"quickack": cfg.tcp_quickack, "direct_write": cfg.direct_write,
                                    "direct_read": cfg.direct_read,
                                    "inbound_rate_hz": cfg.max_inbound_rate_hz,
                                    "inbound_burst": cfg.inbound_burst}),
        )
        sock = next(iter(self.server.sockets))
        self.port = sock.getsockname()[1]
        return self

    def _process_request(self, connection, request):
        if "websocket" not in request.headers.get("Upgrade", "").lower():
            return self._serve_file(connection, request)
        if self.bridge.client_count() >= self.config.max_clients:
            log.warning("refusing a client: %d clients connected (max_clients)", self.config.max_clients)
            return connection.respond(http.HTTPStatus.SERVICE_UNAVAILABLE,
                                      f"unity_bridge: max_clients ({self.config.max_clients}) reached\n")
        return None

    def _serve_file(self, connection, request):
        """A plain HTTP GET (no websocket upgrade): the browser lab's files (static_files.py), or 404 when
        ``web`` is off. websockets answers and closes the connection; no client session is opened."""
        if self.static is None:
            status, ctype, body = (http.HTTPStatus.NOT_FOUND, "text/plain; charset=utf-8",
                                   b"unity_bridge: this is a websocket endpoint (web is off)\n")
        else:
            status, ctype, body = self.static.response(request.path)
        response = connection.respond(status, "")
        response.body = body
        for key, value in (("Content-Type", ctype), ("Content-Length", str(len(body))),
                           ("Cache-Control", "no-cache"), ("X-Content-Type-Options", "nosniff")):
            if key in response.headers:
                del response.headers[key]
            response.headers[key] = value
        return response

    async def _handle(self, ws):
        loop = asyncio.get_running_loop()
        loop_thread = threading.get_ident()
        event = asyncio.Event()

        def wake():
            if threading.get_ident() == loop_thread:
                event.set()
            else:
                loop.call_soon_threadsafe(event.set)

        cfg = self.config
        outbox = Outbox(time.monotonic, wake, control_limit=cfg.control_queue_length,
                        default_queue_length=cfg.default_queue_length,
                        send_now=ws.try_send_now if cfg.direct_write else None)
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(ws.request.path).query)
        token = query.get("token", [None])[0]
        peer = "%s:%s" % tuple(ws.remote_address[:2]) if ws.remote_address else "?"
        session = self.bridge.open_session(outbox, peer, token, query.get("nonfinite", [None])[0])
        writer = asyncio.create_task(self._writer(ws, outbox, event))
        stall_watch = None
        if cfg.stalled_client_timeout_s > 0:
            ws.stall = StallClock(cfg.stalled_client_timeout_s)
            stall_watch = asyncio.create_task(watch(ws.stall, time.monotonic, ws.transport.abort,
                                                    f"client {session.id} ({peer})"))
        if ws.rate is not None:
            ws.on_rate_hold = HeldLog(log, f"client {session.id} ({peer})", cfg.max_inbound_rate_hz,
                                      lambda: (ws.rate_holds, ws.rate_held_s))
        ws.read_directly(session.receive, lambda: (outbox.close_code is None and not session.closed and
                                                   session.backlog() <= cfg.max_inbound_backlog))
        try:
            n = 0
            async for message in ws:
                ws.taken()
                session.receive(message)
                if outbox.close_code is not None:
                    break
                n += 1
                if n % 16 == 0:
                    await asyncio.sleep(0)  # a flooding client must not starve the others on this loop
                while session.backlog() > cfg.max_inbound_backlog and not session.closed:
                    await asyncio.sleep(0.002)  # read backpressure: stop reading, TCP pushes back
        except ConnectionClosed:
            pass
        finally:
            # Fail waiting ROS callers and drop registrations now, off the loop (master calls block).
            close_wanted = outbox.close_code is not None
            if close_wanted:
                try:
                    await asyncio.wait_for(writer, 2.0)
                except (asyncio.TimeoutError, Exception):
                    pass
            writer.cancel()
            if stall_watch is not None:
                stall_watch.cancel()
            if ws.rate_holds:
                log.info("client %d (%s): held to max_inbound_rate_hz %g: reading paused %d times, %.1f s in all, "
                         "over %d messages", session.id, peer, cfg.max_inbound_rate_hz, ws.rate_holds,
                         ws.rate_held_s, ws.rate.messages)
            if ws.protocol.close_rcvd is None:  # it never said goodbye: vanished, or dropped here
                log.warning("client %d (%s) went without a close: %s", session.id, peer, ws.protocol.close_exc)
            await loop.run_in_executor(None, self.bridge.close_session, session)

    async def _writer(self, ws, outbox, event):
        try:
            while True:
                event.clear()
                frames, wait_s = outbox.pop()
                if frames:
                    for f in frames:
                        await ws.send(f)
                    continue
                if outbox.close_code is not None:
                    await ws.close(*outbox.close_code)
                    return
                if wait_s is None:
                    await event.wait()
                else:
                    try:
                        await asyncio.wait_for(event.wait(), wait_s)
                    except asyncio.TimeoutError:
                        pass
        except ConnectionClosed:
            pass

    def close(self):
        if self.server is not None:
            self.server.close()
