"""The mocap node: every rigid body of a libmotioncapture system on /vicon/<subject>/<subject>, as
vicon_bridge publishes it (geometry_msgs/TransformStamped, frame_id ~frame_id "world", child_frame_id
vicon/<subject>/<subject>, stamp = the frame's arrival time on this host).

Every frame is published when it arrives (~rate caps that, 0 = no cap). Bodies that are NaN, have a broken
quaternion or a name that cannot be a topic are never published (a warning names the body, at most every
5 s per body); bodies missing from a frame are simply not published (the swarm node's staleness rules take
over). No frame for ~frame_timeout_s, an error from the system or a dead worker is a lost connection: an
error naming the system, then reconnects with a backoff of ~backoff_s doubling to ~backoff_max_s.
Once a second the node sets ~stats (frame rate, host latency p50/p99/max, frames, rejected bodies,
connected, reconnects). Parameters: dandelion.mocap.config; the design: docs/mocap.md.
"""
import threading
import time

import rospy
from geometry_msgs.msg import TransformStamped

from dandelion.config import ConfigError
from dandelion.mocap.config import MocapConfig
from dandelion.mocap.frame import Presence, RateCap, WarnThrottle, validate
from dandelion.mocap.source import Backoff, ConnectionLost, LibmotioncaptureSource, MocapError
from dandelion.mocap.stats import FrameStats
from dandelion.ros import contract

WARN_PERIOD_S = 5.0
POLL_S = 0.1        # how often the frame loop looks at shutdown and the frame timeout
STATS_PARAM = "stats"


class MocapNode:
    def __init__(self, cfg: MocapConfig, source):
        self.cfg, self.source = cfg, source
        self.pubs = {}
        self.presence = Presence()
        self.throttle = WarnThrottle(WARN_PERIOD_S, time.monotonic)
        self.cap = RateCap(cfg.rate_hz)
        self.backoff = Backoff(cfg.backoff_s, cfg.backoff_max_s)
        self.stats = FrameStats()
        self.lock = threading.Lock()
        self.connected = False
        self.reconnects = 0
        self.last_error = ""
        rospy.on_shutdown(self.source.close)
        self.timer = rospy.Timer(rospy.Duration(1.0), self.report)

    # --- connection loop ---------------------------------------------------------------------------------
    def spin(self) -> int:
        """Connect, stream, reconnect until shutdown. 0 at shutdown, 2 when the system can never connect."""
        opened_before = False
        while not rospy.is_shutdown():
            try:
                self.source.open(self.cfg.connect_timeout_s)
            except MocapError as exc:
                if rospy.is_shutdown():
                    break
                if exc.fatal:
                    rospy.logfatal("mocap: %s: %s", self.source.description, exc)
                    return 2
                self.wait_before_retry(f"cannot connect to {self.source.description}: {exc}")
                continue
            if opened_before:
                self.reconnects += 1
            opened_before = True
            rospy.loginfo("mocap: connected to %s", self.source.description)
            with self.lock:
                self.connected = True     # last_error stays: the most recent trouble, for ~stats
            try:
                self.stream()
            except ConnectionLost as exc:
                if not rospy.is_shutdown():
                    self.lost(exc)
            except rospy.ROSException:      # publish() on a topic closed by the shutdown
                if not rospy.is_shutdown():
                    raise
            finally:
                with self.lock:
                    self.connected = False
                self.source.close()
        return 0

    def stream(self):
        last = time.monotonic()
        while not rospy.is_shutdown():
            frame = self.source.next_frame(POLL_S)
            now = time.monotonic()
            if frame is None:
                if now - last > self.cfg.frame_timeout_s:
                    raise ConnectionLost(f"no frame for {self.cfg.frame_timeout_s:g} s")
                continue
            last = now
            self.backoff.reset()
            self.handle(frame)

    def lost(self, exc):
        vanished = sorted(self.presence.names)
        self.presence.forget()
        self.wait_before_retry(f"lost the connection to {self.source.description}: {exc}"
                               + (f" (no longer publishing {', '.join(vanished)})" if vanished else ""))

    def wait_before_retry(self, what: str):
        wait_s = self.backoff.next()
        with self.lock:
            self.last_error = what
        rospy.logerr("mocap: %s; reconnecting in %.1f s", what, wait_s)
        deadline = time.monotonic() + wait_s
        while not rospy.is_shutdown() and time.monotonic() < deadline:
            time.sleep(min(POLL_S, max(0.0, deadline - time.monotonic())))

    # --- one frame ---------------------------------------------------------------------------------------
    def handle(self, frame):
        if not self.cap.admit(frame.t_s):
            self.stats.skipped += 1
            return
        poses, rejected = validate(frame)
        stamp = rospy.Time.from_sec(frame.t_s)
        for b in poses:
            pub = self.pubs.get(b.name) or self.advertise(b.name)
            m = TransformStamped()
            m.header.stamp = stamp
            m.header.frame_id = self.cfg.frame_id
            m.child_frame_id = contract.vicon_child_frame(b.name)
            t, r = m.transform.translation, m.transform.rotation
            t.x, t.y, t.z = b.position
            r.x, r.y, r.z, r.w = b.quaternion
            pub.publish(m)
        latency_s = time.time() - frame.t_s
        with self.lock:
            self.stats.add(frame.t_s, latency_s)
            for name, _ in rejected:
                self.stats.reject(name)
        for name, reason in rejected:
            self.warn(name, "rejected", "mocap: body %s not published: %s", name, reason)
        appeared, vanished = self.presence.update(b.name for b in poses)
        for name in appeared:
            self.info(name, "appeared", "mocap: body %s on %s", name, contract.vicon_topic(name))
        for name in vanished:
            self.warn(name, "vanished", "mocap: body %s is no longer in the frames; not publishing it", name)

    def advertise(self, name):
        # direct_write: queue_size None, rospy writes to each subscriber's socket inside publish(); otherwise
        # one writer thread per subscriber takes the message from a queue of 10.
        pub = rospy.Publisher(contract.vicon_topic(name), TransformStamped,
                              queue_size=None if self.cfg.direct_write else 10, tcp_nodelay=True)
        self.pubs[name] = pub
        return pub

    def warn(self, name, kind, fmt, *args):
        self._log(rospy.logwarn, name, kind, fmt, *args)

    def info(self, name, kind, fmt, *args):
        self._log(rospy.loginfo, name, kind, fmt, *args)

    def _log(self, log, name, kind, fmt, *args):
        suppressed = self.throttle.allow((name, kind))
        if suppressed is None:
            return
        if suppressed:
            fmt += " (%d more like it in the last %.0f s)"
            args = args + (suppressed, WARN_PERIOD_S)
        log(fmt, *args)

    # --- reporting ---------------------------------------------------------------------------------------
    def report(self, _event=None):
        with self.lock:
            s = self.stats.snapshot(time.time())
            s.update(skipped_stale=self.source.stale_skipped, connected=self.connected,
                     reconnects=self.reconnects, last_error=self.last_error,
                     system=self.source.description, bodies=sorted(self.presence.names))
        try:
            rospy.set_param("~" + STATS_PARAM, s)
        except Exception as exc:   # master gone at shutdown: nothing to report to
            if not rospy.is_shutdown():
                rospy.logwarn_throttle(10.0, f"mocap: cannot set ~{STATS_PARAM}: {exc}")


def load_config() -> MocapConfig:
    """The node's private parameters (all of ~, less the ~stats it sets itself) as a MocapConfig."""
    params = rospy.get_param("~", {})
    params = {k: v for k, v in params.items() if k != STATS_PARAM} if isinstance(params, dict) else params
    return MocapConfig.from_params(params, source=f"{rospy.get_name()} private params")


def main():
    rospy.init_node("mocap")
    try:
        cfg = load_config()
    except ConfigError as exc:
        rospy.logfatal(f"mocap: {exc}")
        raise SystemExit(2)
    rospy.loginfo("mocap: %s, publishing %s, frame_id %s", cfg.description,
                  "every frame" if not cfg.rate_hz else f"at most {cfg.rate_hz:g} Hz", cfg.frame_id)
    node = MocapNode(cfg, LibmotioncaptureSource(cfg.type, cfg.connect_options, cfg.description))
    raise SystemExit(node.spin())
