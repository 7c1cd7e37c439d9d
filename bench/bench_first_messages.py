"""What a client publishes right after it advertises, through unity_bridge with its replay window (default
1 s) and with it off (``--replay-window-s 0``, the behaviour before the window existed). Prints measured
figures; never fails on time.

  1. delivery: a websocket client (text frames) advertises a fresh topic and at once publishes 10 messages;
     how many reach a rospy subscriber that existed before the advertise, and one created right after the
     burst was handled; how long after the advertise the first one arrived (the subscriber's connection);
  2. cost: ping-pong client -> bridge -> rospy echo -> bridge -> client on a freshly advertised ping topic,
     round trips of pings sent inside the window and after it, and with the window off: the window must
     not slow what comes after it.

Usage: python bench/bench_first_messages.py [--trials 20] [--rounds 6]
(starts its own roscore and two bridges on free ports; the rospy side runs in this process)
"""
import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def start_bridge(name, *extra):
    import re
    p = subprocess.Popen([sys.executable, "-m", "unity_bridge", "--port", "0", "--name", name, *extra], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    for line in p.stdout:
        if "listening on ws://" in line:
            threading.Thread(target=lambda: [None for _ in p.stdout], daemon=True).start()
            return p, re.search(r"ws://[0-9.]+:[0-9]+", line).group(0)
    raise RuntimeError(f"bridge {name} exited before it listened")


class Collector:
    def __init__(self, topic):
        import rospy
        from std_msgs.msg import String
        self.got, self.first_t = [], None
        self.sub = rospy.Subscriber(topic, String, self._on, queue_size=1000)

    def _on(self, m):
        if self.first_t is None:
            self.first_t = time.monotonic()
        self.got.append(m.data)


def handled(ws):
    ws.send(json.dumps({"op": "call_service", "service": "/rosapi/get_time", "id": "sync"}))
    while json.loads(ws.recv(timeout=10)).get("id") != "sync":
        pass


def delivery(url, tag, trials):
    """-> (received by a subscriber made before the advertise, by one made right after the burst was
    handled, ms from the advertise to the first arrival at the earlier one). The two are on different
    topics: one node's subscribers of a topic share one connection."""
    from websockets.sync.client import connect
    before, during, first_ms = [], [], []
    for k in range(trials):
        for when in ("before", "after"):
            topic = f"/bench_first/{tag}/{when}{k}"
            c = Collector(topic) if when == "before" else None
            with connect(url, compression=None) as ws:
                t0 = time.monotonic()
                ws.send(json.dumps({"op": "advertise", "topic": topic, "type": "std_msgs/String"}))
                for i in range(10):
                    ws.send(json.dumps({"op": "publish", "topic": topic, "msg": {"data": str(i)}}))
                handled(ws)
                c = c or Collector(topic)
                time.sleep(1.5)
                (before if when == "before" else during).append(len(c.got))
                if when == "before" and c.first_t is not None:
                    first_ms.append((c.first_t - t0) * 1e3)
            c.sub.unregister()
    return before, during, first_ms


def ping_round(url, sub, r, span_s=2.5):
    """A new connection advertises /bench_first/ping and pings for span_s, one ping in flight (50 ms at
    most; a pong that comes later still counts as delivered). -> ([(ms since the advertise the ping was
    sent, round trip ms or None)], pings sent, pings whose pong came at all)"""
    from websockets.sync.client import connect
    out, seen = [], set()
    try:  # the other bridge's rounds left pongs here (every bridge subscribed forwards every pong)
        while True:
            sub.recv(timeout=0)
    except TimeoutError:
        pass
    with connect(url, compression=None) as ws:
        t0 = time.monotonic()
        ws.send(json.dumps({"op": "advertise", "topic": "/bench_first/ping", "type": "std_msgs/String"}))
        i = 0
        while time.monotonic() - t0 < span_s:
            token = f"{r}:{i}"
            i += 1
            ts = time.monotonic()
            ws.send('{"op":"publish","topic":"/bench_first/ping","msg":{"data":"%s"}}' % token)
            rtt = None
            deadline = ts + 0.05
            while rtt is None and time.monotonic() < deadline:
                try:
                    f = json.loads(sub.recv(timeout=max(0.001, deadline - time.monotonic())))
                except TimeoutError:
                    break
                seen.add(f.get("msg", {}).get("data"))
                if token in seen:
                    rtt = (time.monotonic() - ts) * 1e3
            out.append(((ts - t0) * 1e3, rtt))
        try:
            while True:
                seen.add(json.loads(sub.recv(timeout=0.3)).get("msg", {}).get("data"))
        except TimeoutError:
            pass
    time.sleep(0.5)  # the bridge unadvertises: the next round's advertise is a new publisher
    return out, i, len(seen & {f"{r}:{k}" for k in range(i)})


def summary(samples, lo_ms, hi_ms):
    sel = [rtt for t, rtt in samples if lo_ms <= t < hi_ms]
    ok = sorted(r for r in sel if r is not None)
    if not ok:
        return f"{len(sel)} pings, none answered"
    p99 = ok[int(0.99 * (len(ok) - 1))]
    return (f"{len(ok)}/{len(sel)} answered within 50 ms, p50 {statistics.median(ok):.3f} ms, "
            f"mean {statistics.fmean(ok):.3f} ms, p99 {p99:.3f} ms")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=20, help="bursts per bridge")
    p.add_argument("--rounds", type=int, default=6, help="ping rounds (fresh advertise each) per bridge")
    args = p.parse_args()
    from dandelion.testing.processes import stop_process_group
    from dandelion.testing.roscore import private_roscore
    with private_roscore():
        import rospy
        from std_msgs.msg import String
        rospy.init_node("bench_first_messages", disable_signals=True)
        pong = rospy.Publisher("/bench_first/pong", String, queue_size=100, tcp_nodelay=True)
        rospy.Subscriber("/bench_first/ping", String, pong.publish, queue_size=100, tcp_nodelay=True)
        procs = []
        try:
            on, url_on = start_bridge("bridge_window")
            procs.append(on)
            off, url_off = start_bridge("bridge_no_window", "--replay-window-s", "0")
            procs.append(off)
            with open("/proc/loadavg") as f:
                print(f"load average {f.read().split()[0]}")
            for label, url in (("replay window 1 s (default)", url_on), ("replay window off (before)", url_off)):
                before, during, first_ms = delivery(url, label.split()[2], args.trials)
                print(f"{label}: burst of 10 right after advertise, {args.trials} trials")
                print(f"  subscriber there before: {sum(before)}/{10 * len(before)} received "
                      f"(per trial min {min(before)}, max {max(before)})")
                print(f"  subscriber made after the burst: {sum(during)}/{10 * len(during)} received")
                if first_ms:
                    print(f"  first message at the earlier subscriber: median {statistics.median(first_ms):.1f} ms, "
                          f"max {max(first_ms):.1f} ms after the advertise")
            # Ping rounds alternate between the two bridges, so that both see the same load.
            from websockets.sync.client import connect
            conns = contextlib.ExitStack()
            subs = {u: conns.enter_context(connect(u, compression=None)) for u in (url_on, url_off)}
            for sub in subs.values():
                sub.send(json.dumps({"op": "subscribe", "topic": "/bench_first/pong", "type": "std_msgs/String"}))
            time.sleep(1.0)  # the bridges' subscribers have connected to the echo node's publisher
            res = {u: ([], 0, 0) for u in subs}
            for r in range(args.rounds):
                for u in (url_on, url_off) if r % 2 == 0 else (url_off, url_on):
                    s, sent, got = ping_round(u, subs[u], f"{u[-5:]}.{r}")
                    res[u] = (res[u][0] + s, res[u][1] + sent, res[u][2] + got)
            for label, url in (("replay window 1 s (default)", url_on), ("replay window off (before)", url_off)):
                s, sent, got = res[url]
                print(f"{label}: ping-pong on a fresh ping topic, {args.rounds} rounds: {got}/{sent} pongs came")
                print(f"  pings sent 0-0.9 s after advertise: {summary(s, 0, 900)}")
                print(f"  pings sent 1.1-2.5 s after advertise: {summary(s, 1100, 2500)}")
            conns.close()
        finally:
            for proc in procs:
                stop_process_group(proc, timeout_s=10)
            rospy.signal_shutdown("bench done")


if __name__ == "__main__":
    main()
