"""The ROS#-style scene (dandelion.testing.ros_sharp) against a loopback websocket server that records what it
receives: the frames are ROS#'s (binary ASCII JSON, advertise id = topic, publish id null) and the hand poses
it streams follow the scripted circle at the commanded speed, judged from the messages themselves (their
positions and header stamps)."""
import json
import math
import threading
import time

import numpy as np
import pytest

from dandelion.ros import contract
from dandelion.sim.hand import Circle
from dandelion.sim.session import SessionBuilder
from dandelion.testing.ros_sharp import RosSharpClient, Scene

RADIUS_M, SPEED_M_S = 0.15, 0.25
START = np.array([-0.5, 0.0, 0.7])


@pytest.fixture
def recorder():
    """A websocket server on 127.0.0.1 that keeps every message (raw) it receives and answers a subscribe to
    /dandelion/state with one FOLLOW state, as the bridge would relay the swarm's."""
    from websockets.sync.server import serve
    got, lock = [], threading.Lock()

    def handler(ws):
        for raw in ws:
            with lock:
                got.append(raw)
            f = json.loads(raw)
            if f.get("op") == "subscribe" and f["topic"] == contract.STATE:
                ws.send(json.dumps({"op": "publish", "topic": contract.STATE, "msg": {"state": "FOLLOW"}}))

    server = serve(handler, "127.0.0.1", 0)
    t = threading.Thread(target=server.serve_forever, daemon=True)
    t.start()
    server.url = f"ws://127.0.0.1:{server.socket.getsockname()[1]}"
    server.got, server.lock = got, lock
    try:
        yield server
    finally:
        server.shutdown()
        t.join(timeout=5)


def test_scene_streams_the_circle_at_the_commanded_speed_in_ros_sharp_frames(recorder):
    circle = Circle(center=START, radius_m=RADIUS_M, speed_m_s=SPEED_M_S, laps=0.5, ramp_s=0.5)
    session = (SessionBuilder("circle", START).proximity(True).wait_for("FOLLOW", 10.0)
               .follow_trajectory(circle).proximity(False).build())
    client = RosSharpClient(recorder.url)
    try:
        client.subscribe(contract.STATE, "dandelion/SwarmState", throttle_rate_ms=20)
        client.advertise(contract.HAND_POSE, "geometry_msgs/PoseStamped")
        client.advertise(contract.PROXIMITY, "std_msgs/Bool")
        assert client.wait(lambda: client.last(contract.STATE), 10), "no state from the server"
        scene = Scene(client, session, rate_hz=100.0).start()
        while not (scene.clock.done or scene.error):    # ends: the barrier's own timeout lets the clock go on
            time.sleep(0.05)
        scene.stop.set()
        scene.thread.join(timeout=5)
        assert scene.error is None
        assert scene.clock.timed_out == []       # the barrier was released by the FOLLOW state it received
    finally:
        client.close()
    with recorder.lock:
        raw = list(recorder.got)
    assert all(isinstance(r, bytes) for r in raw), "ROS# sends binary frames"
    frames = [json.loads(r.decode("ascii")) for r in raw]
    adv = [f for f in frames if f["op"] == "advertise"]
    assert {f["topic"] for f in adv} == {contract.HAND_POSE, contract.PROXIMITY}
    assert all(f["id"] == f["topic"] for f in adv)
    pubs = [f for f in frames if f["op"] == "publish"]
    assert all(f["id"] is None for f in pubs)
    prox = [f["msg"]["data"] for f in pubs if f["topic"] == contract.PROXIMITY]
    assert prox == [True, False]
    hand = [f["msg"] for f in pubs if f["topic"] == contract.HAND_POSE]
    assert all(m["header"]["frame_id"] == "world" for m in hand)
    assert [m["header"]["seq"] for m in hand] == sorted({m["header"]["seq"] for m in hand})
    stamp = np.array([m["header"]["stamp"]["secs"] + m["header"]["stamp"]["nsecs"] * 1e-9 for m in hand])
    pos = np.array([[m["pose"]["position"][k] for k in "xyz"] for m in hand])
    assert np.all(np.diff(stamp) >= 0)
    # Every pose on the circle: it starts at START, so its centre is START - (r, 0, 0); z constant.
    centre = START - [RADIUS_M, 0.0, 0.0]
    r = np.linalg.norm(pos[:, :2] - centre[:2], axis=1)
    assert np.allclose(r, RADIUS_M, atol=1e-9) and np.allclose(pos[:, 2], START[2])
    # Between the ramps the angle advances at speed / radius per second of stamp: the slope of a line fitted
    # to the unwrapped angle against the stamps, over the poses whose angle is past the ramp-in's and short of
    # the ramp-out's (in angle, not time: from the messages).
    ang = np.unwrap(np.arctan2(pos[:, 1] - centre[1], pos[:, 0] - centre[0]))
    w = SPEED_M_S / RADIUS_M
    ramp_rad = 0.5 * w * circle.ramp_s
    total = w * (circle.duration_s - circle.ramp_s)
    steady = (ang > ang[0] + ramp_rad + 0.05) & (ang < ang[0] + total - ramp_rad - 0.05)
    assert steady.sum() > 50
    slope = np.polyfit(stamp[steady] - stamp[0], ang[steady], 1)[0]
    assert slope * RADIUS_M == pytest.approx(SPEED_M_S, rel=0.05)
    assert ang[-1] - ang[0] == pytest.approx(total, abs=1e-6)       # the half lap, ramps included
    assert math.isclose(np.linalg.norm(pos[-1, :2] - pos[0, :2]), 2 * RADIUS_M, rel_tol=1e-6)
