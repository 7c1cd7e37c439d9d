"""A Unity scene on ROS#, played from Python: a rosbridge v2 websocket client that frames messages exactly as
ROS# does, and the scene's scripts (hand pose, proximity, contacts) driven by a scripted session.

ROS# framing: ASCII JSON in binary websocket messages (split into 1024-byte frames when longer), advertise
ids equal to the topic, ``"id": null`` on every publish, subscribes with ``throttle_rate``,
``queue_length: 1``, ``fragment_size: 2147483647`` and ``compression: "none"``.

The scene plays the scripts of unity_bridge/unity: HandPosePublisher (the hand on /dandelion/hand, frame
``world``, at ``rate_hz``), ContactPublisher (/dandelion/proximity on entering and leaving, /dandelion/contact
with the touched object's tag as surface, direction "" and the hand's velocity), along a
``dandelion.sim.session.ScriptedSession`` whose barriers wait for the swarm state that the scene itself
receives over the bridge (subscribe to /dandelion/state first), as a scene would show it.

No rospy: the client only speaks websocket (``websockets``' sync client). Used by the Unity-session rostest and
``bench/bench_tracking_stack.py``.
"""
import json
import threading
import time

from dandelion.ros import contract
from dandelion.sim import session as sessions

FRAME_BYTES = 1024                 # ROS# splits a message into frames of this size
SURFACE_TAG = {"soft": "sponge", "elastic": "rubber", "rigid": "wood"}      # config/haptics.yaml surfaces


def ros_time(t_s):
    secs = int(t_s)
    return {"secs": secs, "nsecs": int(round((t_s - secs) * 1e9)) % 1000000000}


class RosSharpClient:
    """rosbridge v2 framed as ROS# frames it (see the module docstring); what arrives is kept per topic as
    (wall time s, msg). ``cv`` is notified on every message (``wait``)."""

    def __init__(self, url, open_timeout_s=10.0):
        from websockets.sync.client import connect
        self.ws = connect(url, open_timeout=open_timeout_s, max_size=None, legacy=True)
        self.send_lock = threading.Lock()
        self.cv = threading.Condition()
        self.received = {}             # topic -> [(t_wall_s, msg)]
        self.subscriptions = 0
        self.reader = threading.Thread(target=self._read, name="ros#-reader", daemon=True)
        self.reader.start()

    def send(self, frame):
        data = json.dumps(frame, ensure_ascii=True).encode("ascii")
        chunks = [data[i:i + FRAME_BYTES] for i in range(0, len(data), FRAME_BYTES)]
        with self.send_lock:
            # One binary frame, or a binary frame and continuation frames (websockets fragments an iterable).
            self.ws.send(chunks[0] if len(chunks) == 1 else chunks)

    def advertise(self, topic, type_name):
        self.send({"op": "advertise", "id": topic, "topic": topic, "type": type_name})

    def publish(self, topic, msg):
        self.send({"op": "publish", "id": None, "topic": topic, "msg": msg})

    def subscribe(self, topic, type_name, throttle_rate_ms=0):
        sid = f"{topic}:{self.subscriptions}"
        self.subscriptions += 1
        self.send({"op": "subscribe", "id": sid, "topic": topic, "type": type_name,
                   "throttle_rate": throttle_rate_ms, "queue_length": 1, "fragment_size": 2147483647,
                   "compression": "none"})

    def _read(self):
        from websockets.exceptions import ConnectionClosed
        while True:
            try:
                raw = self.ws.recv()
            except (ConnectionClosed, OSError):
                return
            frame = json.loads(raw)
            if frame.get("op") == "publish":
                with self.cv:
                    self.received.setdefault(frame["topic"], []).append((time.time(), frame["msg"]))
                    self.cv.notify_all()

    def messages(self, topic):
        with self.cv:
            return [m for _, m in self.received.get(topic, [])]

    def last(self, topic):
        """The newest message on ``topic``, or None."""
        with self.cv:
            got = self.received.get(topic)
            return got[-1][1] if got else None

    def wait(self, predicate, timeout_s):
        """Wait until ``predicate()`` is true (checked on every message); its last value."""
        with self.cv:
            return self.cv.wait_for(predicate, timeout_s)

    def close(self):
        self.ws.close()
        self.reader.join(timeout=5)


class Scene:
    """The Unity scene's scripts on one clock: the hand streamed at ``rate_hz`` along the session's path, its
    proximity and contacts when the script reaches them; the clock waits at the session's barriers for the
    state the client receives on /dandelion/state.

    ``sent``: (t_wall_s, UnityEvent) of every proximity and contact published; ``poses``: (t_wall_s, script
    time s) of every hand pose published (its stamp and where on the script it was), so a caller can map a
    stretch of the script (a circle) to wall time."""

    def __init__(self, client, session, rate_hz=90.0):
        if not rate_hz > 0:
            raise ValueError(f"scene: rate_hz must be > 0, got {rate_hz!r}")
        self.client, self.session, self.rate_hz = client, session, float(rate_hz)
        self.clock = sessions.ScriptClock(session)
        self.sent = []                 # (t_wall_s, UnityEvent)
        self.poses = []                # (t_wall_s, script t_s)
        self.seq = 0
        self.stop = threading.Event()
        self.error = None
        self.thread = threading.Thread(target=self._run, name="scene", daemon=True)

    def start(self):
        self.thread.start()
        return self

    def state(self):
        last = self.client.last(contract.STATE)
        return last["state"] if last else ""

    def header(self, t_s):
        self.seq += 1
        return {"seq": self.seq, "stamp": ros_time(t_s), "frame_id": "world"}

    def publish_event(self, e):
        now = time.time()
        if e.kind == "proximity":
            self.sent.append((now, e))
            self.client.publish(contract.PROXIMITY, {"data": e.value})
        elif e.kind == "contact":
            # ContactPublisher: the touched object's tag, no direction, the hand's velocity (sampled a moment
            # into the move: in a scene the hand is already sliding when its collider touches).
            _, v = self.session.hand(e.t_s + 0.2)
            msg = {"header": self.header(now), "event": e.event, "surface": SURFACE_TAG[e.surface],
                   "direction": "", "hand_velocity": dict(zip("xyz", map(float, v))), "fingers": []}
            self.sent.append((time.time(), e))
            self.client.publish(contract.CONTACT, msg)

    def publish_hand(self, t_script_s):
        p, _ = self.session.hand(t_script_s)
        now = time.time()
        self.poses.append((now, t_script_s))
        self.client.publish(contract.HAND_POSE, {
            "header": self.header(now),
            "pose": {"position": dict(zip("xyz", map(float, p))),
                     "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}})

    def _run(self):
        try:
            period = 1.0 / self.rate_hz
            last = next_t = time.monotonic()
            while not self.stop.is_set():
                now = time.monotonic()
                prev = self.clock.t_s
                t = self.clock.advance(now - last, self.state())
                last = now
                for e in self.session.events_between(prev if prev > 0 else -1.0, t):
                    self.publish_event(e)
                self.publish_hand(t)
                next_t += period
                self.stop.wait(max(0.0, next_t - time.monotonic()))
        except Exception as exc:            # reported by the caller, never a silent dead thread
            self.error = exc

    def wall_time_of(self, t_script_s):
        """The wall time (s) at which the scene's script reached ``t_script_s`` (the first hand pose at or
        after it); None if it has not yet."""
        return next((w for w, s in self.poses if s >= t_script_s), None)
