"""The browser lab page (unity_bridge/web/) in real headless Chromium, served by a standalone bridge, with
raw websocket clients playing the ROS side: no request leaves this machine, the state and the haptics log
follow what is published, the virtual hand is published as HandPosePublisher.cs does, the emergency stop
calls the service from the button and from Escape, takeoff, land, reset and the topology select call theirs,
two hands (each hand's state shown, the left hand's pose and contacts with Contact.hand "left"; an old client's
Contact without `hand` arrives with hand ""), and the page survives the bridge restarting.
The whole simulated session from the page is tests/ros/browser_lab.test."""
import asyncio
import json
import os
import time

import pytest
from websockets.asyncio.client import connect

from bridge_support import HERE, Raw, start_bridge
from lab_page import CHROMIUM, LabPage

TESTIDS = ("connection", "state", "takeoff", "land", "reset", "emergency", "topology", "run-demo", "haptics-log",
           "hand", "hands")
WEB_MODULES = os.path.join(os.path.dirname(os.path.dirname(HERE)), "unity_bridge", "web", "node_modules")


def hand_state(name, state, valid=True, y=0.0):
    return {"name": name, "state": state, "topology": "star", "last_event": "", "hand_valid": valid,
            "hand": {"position": {"x": -0.8, "y": y, "z": 0.7}, "orientation": {"w": 1.0}}, "drones": []}


def swarm_state(state, n=2):
    drone = {"name": "", "id": 0, "finger": "", "position": {"x": 0.0, "y": 0.0, "z": 0.5},
             "error": {"x": 0.01, "y": 0.0, "z": 0.0}, "link_up": True, "vibrating": False}
    drones = [{**drone, "name": f"cf{i + 1}", "id": i + 1, "finger": ["index", "middle"][i % 2]} for i in range(n)]
    return {"header": {"frame_id": "world"}, "state": state, "topology": "star", "last_event": f"test {state}",
            "hand_valid": True, "hand": {"position": {"x": -0.8, "y": 0.0, "z": 0.7}, "orientation": {"w": 1.0}},
            "drones": drones}


async def publish_until(raw, topic, msg, page, js, tries=60):
    """Publish ``msg`` until the page shows it (the ROS connection inside the bridge takes a moment)."""
    for _ in range(tries):
        await raw.send({"op": "publish", "topic": topic, "msg": msg})
        await asyncio.sleep(0.1)
        if page.do("eval", js=js):
            return
    raise AssertionError(f"the page never showed {js} after publishing on {topic}")


@pytest.fixture
def page(tmp_path):
    if not os.path.exists(os.path.join(HERE, "node_modules", "playwright-core", "package.json")) or \
            not os.path.exists(os.path.join(WEB_MODULES, "three", "package.json")):
        pytest.fail("npm packages missing (tests/bridge, unity_bridge/web); run `make setup` (tools/npm-setup.sh)")
    if not os.path.exists(CHROMIUM):
        pytest.fail(f"Debian package chromium is missing ({CHROMIUM}); run `make setup`")
    p = LabPage(tmp_path / "profile")
    try:
        yield p
    finally:
        p.close()


def test_the_page_against_a_bridge(roscore, page):
    bridge = start_bridge()
    port = bridge.port
    try:
        page.do("goto", url=f"http://127.0.0.1:{port}/")
        page.wait_text("connection", "connected")
        for testid in TESTIDS:
            assert page.do("eval", js=f"!!document.querySelector('[data-testid=\"{testid}\"]')"), testid
        assert page.do("eval", js="document.querySelector('[data-testid=\"topology\"]').tagName") == "SELECT"
        # Headless Chromium has no GPU: the view says so and keeps to the software cap.
        renderer = page.do("eval", js="window.lab.view.glRenderer")
        assert "swiftshader" in renderer.lower() or "llvmpipe" in renderer.lower(), renderer
        assert page.text("render") == "view: software WebGL, at most 10 fps"

        async def ros_side():
            raw = Raw(await connect(f"ws://127.0.0.1:{port}", max_size=None))
            await raw.send({"op": "advertise", "topic": "/dandelion/state", "type": "dandelion/SwarmState"})
            await raw.send({"op": "advertise", "topic": "/dandelion/haptics/played", "type": "dandelion/HapticsPlayed"})
            await publish_until(raw, "/dandelion/state", swarm_state("HOLD"), page,
                                "document.querySelector('[data-testid=state]').textContent === 'HOLD'")
            played = {"pattern": "RF", "surface": "wood", "texture": "rigid", "direction": "forward",
                      "freq_hz": 100.0, "fingers": ["index", "middle"], "planned_onset_s": [0.0, 0.15],
                      "sent_onset_s": [0.001, float("nan")]}
            await publish_until(raw, "/dandelion/haptics/played", played, page,
                                "document.querySelector('[data-testid=haptics-log]').children.length >= 1")
            await raw.send({"op": "publish", "topic": "/dandelion/haptics/played", "msg": {**played, "pattern": "SL"}})
            # The virtual hand: geometry_msgs/PoseStamped in frame "world"; W held moves it forward (+x).
            await raw.send({"op": "subscribe", "topic": "/dandelion/hand", "type": "geometry_msgs/PoseStamped"})
            first, _ = await raw.recv_until(lambda f: f.get("topic") == "/dandelion/hand", 15)
            page.do("keydown", key="w")
            await asyncio.sleep(1.0)
            page.do("keyup", key="w")
            later, end = None, time.monotonic() + 1.0  # the newest pose: drain what was queued meanwhile
            while time.monotonic() < end or later is None:
                later, _ = await raw.recv_until(lambda f: f.get("topic") == "/dandelion/hand", 5)
            # The emergency stop: a client-advertised std_srvs/Trigger stands in for the swarm node's.
            await raw.send({"op": "advertise_service", "service": "/dandelion/emergency", "type": "std_srvs/Trigger"})
            await asyncio.sleep(0.5)
            calls = []
            for how in ("button", "escape"):
                if how == "button":
                    page.do("click", testid="emergency")
                else:
                    page.do("press", key="Escape")
                call, _ = await raw.recv_until(lambda f: f.get("op") == "call_service", 10)
                calls.append(call["service"])
                await raw.send({"op": "service_response", "id": call.get("id"), "service": call["service"],
                                "values": {"success": True, "message": f"stopped by {how}"}, "result": True})
                page.do("wait", js=f"document.getElementById('service-result').textContent.includes('{how}')")
            # takeoff, land, reset (std_srvs/Trigger) and the topology select (dandelion/SetTopology).
            for name in ("takeoff", "land", "reset"):
                await raw.send({"op": "advertise_service", "service": f"/dandelion/{name}", "type": "std_srvs/Trigger"})
            await raw.send({"op": "advertise_service", "service": "/dandelion/set_topology",
                            "type": "dandelion/SetTopology"})
            await asyncio.sleep(0.5)
            for name in ("takeoff", "land", "reset", "topology"):
                if name == "topology":
                    page.do("select", testid="topology", value="ring")
                else:
                    page.do("click", testid=name)
                call, _ = await raw.recv_until(lambda f: f.get("op") == "call_service", 10)
                calls.append((call["service"], call.get("args") or {}))
                await raw.send({"op": "service_response", "id": call.get("id"), "service": call["service"],
                                "values": {"success": True, "message": f"did {name}"}, "result": True})
                page.do("wait", js=f"document.getElementById('service-result').textContent.includes('did {name}')")
            await raw.ws.close()
            return first, later, calls

        first, later, calls = asyncio.run(ros_side())
        assert first["msg"]["header"]["frame_id"] == "world"
        assert later["msg"]["pose"]["position"]["x"] > first["msg"]["pose"]["position"]["x"] + 0.1
        assert calls == ["/dandelion/emergency", "/dandelion/emergency", ("/dandelion/takeoff", {}),
                         ("/dandelion/land", {}), ("/dandelion/reset", {}),
                         ("/dandelion/set_topology", {"topology": "ring"})]
        page.do("wait", js="document.querySelector('[data-testid=haptics-log]').children.length === 2")
        patterns = page.do("eval", js="[...document.querySelector('[data-testid=haptics-log]').children]"
                                      ".map((li) => li.dataset.pattern)")
        assert patterns == ["RF", "SL"]
        assert "sent 0.001 -" in page.do("eval", js="document.querySelector('[data-testid=haptics-log]').textContent")

        # Two hands: SwarmState.hands names them; the page shows each hand's state, adds a virtual left hand on
        # /dandelion/left/hand, and the keys move the hand chosen in the select: its contact carries hand "left"
        # through the bridge and ROS. A Contact from an old client (no `hand` field) arrives as hand "".
        async def two_hands():
            raw = Raw(await connect(f"ws://127.0.0.1:{port}", max_size=None))
            old = Raw(await connect(f"ws://127.0.0.1:{port}", max_size=None))
            await raw.send({"op": "advertise", "topic": "/dandelion/state", "type": "dandelion/SwarmState"})
            await raw.send({"op": "advertise", "topic": "/dandelion/haptics/played", "type": "dandelion/HapticsPlayed"})
            await raw.send({"op": "subscribe", "topic": "/dandelion/contact", "type": "dandelion/Contact"})
            await raw.send({"op": "subscribe", "topic": "/dandelion/left/hand", "type": "geometry_msgs/PoseStamped"})
            state = {**swarm_state("FOLLOW"), "hands": [hand_state("right", "FOLLOW"),
                                                        hand_state("left", "IDLE", valid=False, y=0.3)]}
            await publish_until(raw, "/dandelion/state", state, page,
                                "document.querySelector('[data-testid=hands]').textContent.includes('left IDLE')")
            shown = page.text("hands")
            options = page.do("eval", js="[...document.querySelector('[data-testid=hand]').options]"
                                         ".map((o) => [o.value, o.textContent])")
            left_pose, _ = await raw.recv_until(lambda f: f.get("topic") == "/dandelion/left/hand", 15)
            page.do("select", testid="hand", value="left")
            page.do("keydown", key="w")      # the left hand starts in front of the sponge: forward into it
            try:
                # First the predicted BEGIN (the page's default 0.15 s ahead, as ContactPublisher.cs), then the
                # touch's own BEGIN.
                predicted, _ = await raw.recv_until(lambda f: f.get("topic") == "/dandelion/contact"
                                                    and f["msg"]["event"] == 0, 30)
                begin, _ = await raw.recv_until(lambda f: f.get("topic") == "/dandelion/contact"
                                                and f["msg"]["event"] == 0, 10)
            finally:
                page.do("keyup", key="w")
            await old.send({"op": "advertise", "topic": "/dandelion/contact", "type": "dandelion/Contact"})
            legacy = None
            for _ in range(50):               # until the bridge's ROS publisher is connected to the subscriber
                await old.send({"op": "publish", "topic": "/dandelion/contact",
                                "msg": {"event": 0, "surface": "wood", "direction": "right", "fingers": []}})
                try:
                    legacy, _ = await raw.recv_until(lambda f: f.get("topic") == "/dandelion/contact"
                                                     and f["msg"]["surface"] == "wood", 0.2)
                    break
                except AssertionError:
                    pass
            await publish_until(raw, "/dandelion/haptics/played",
                                {"pattern": "SF", "surface": "sponge", "texture": "soft", "direction": "forward",
                                 "freq_hz": 3.3, "hand": "left", "fingers": ["index"], "planned_onset_s": [0.0],
                                 "sent_onset_s": [0.001]}, page,
                                "[...document.querySelector('[data-testid=haptics-log]').children]"
                                ".some((li) => li.dataset.hand === 'left')")
            await raw.ws.close()
            await old.ws.close()
            return shown, options, left_pose, predicted, begin, legacy

        shown, options, left_pose, predicted, begin, legacy = asyncio.run(two_hands())
        assert shown == "right FOLLOW | left IDLE (hand LOST)"
        assert options == [["", "right (default)"], ["left", "left"]]
        assert left_pose["msg"]["header"]["frame_id"] == "world"
        assert abs(left_pose["msg"]["pose"]["position"]["y"] - 0.3) < 1e-6
        assert (predicted["msg"]["hand"], predicted["msg"]["surface"]) == ("left", "sponge")
        assert 0.0 < predicted["msg"]["time_to_contact_s"] <= 0.15 + 1e-6, predicted["msg"]   # a float32
        assert (begin["msg"]["hand"], begin["msg"]["surface"]) == ("left", "sponge")
        assert begin["msg"]["time_to_contact_s"] == 0.0, begin["msg"]
        assert legacy is not None, "the old client's Contact never arrived"
        assert (legacy["msg"]["hand"], legacy["msg"]["time_to_contact_s"]) == ("", 0.0)
        assert "left: SF" in page.do("eval", js="document.querySelector('[data-testid=haptics-log]').textContent")

        # The bridge restarts on the same port: the page shows it lost the connection, reconnects by itself
        # and subscribes again.
        bridge.stop()
        page.wait_text("connection", "disconnected", timeout_s=15)
        bridge = start_bridge("--port", str(port))
        page.wait_text("connection", "connected", timeout_s=30)

        async def after_restart():
            raw = Raw(await connect(f"ws://127.0.0.1:{port}", max_size=None))
            await raw.send({"op": "advertise", "topic": "/dandelion/state", "type": "dandelion/SwarmState"})
            await publish_until(raw, "/dandelion/state", swarm_state("FOLLOW"), page,
                                "document.querySelector('[data-testid=state]').textContent === 'FOLLOW'")
            await raw.ws.close()

        asyncio.run(after_restart())
        assert page.do("eval", js="window.lab.conn.attempts") >= 2
        timeline = page.do("eval", js="[...document.getElementById('timeline').children].map((li) => li.dataset.state)")
        assert timeline == ["HOLD", "FOLLOW"]

        # Nothing left this machine: every request went to the bridge that served the page.
        requests = page.do("requests")
        local = (f"http://127.0.0.1:{port}/", f"ws://127.0.0.1:{port}/")
        assert requests and all(u.startswith(local) for u in requests), [u for u in requests if not u.startswith(local)]
        assert any(u.endswith("/vendor/three/build/three.module.js") for u in requests)
        assert any(u.endswith("/vendor/roslib/dist/RosLib.js") for u in requests)
        errors = [line for line in page.do("console") if line.startswith("pageerror")]
        assert not errors, errors

        # ?max_fps= sets the cap: the frames counted over a span never exceed it (a slow machine draws fewer).
        page.do("goto", url=f"http://127.0.0.1:{port}/?max_fps=2")
        page.wait_text("connection", "connected")
        assert page.text("render") == "view: software WebGL, at most 2 fps"
        count = "({f: window.lab.view.frames, t: performance.now()})"
        f0 = page.do("eval", js=count)
        time.sleep(3.0)
        page.do("wait", js=f"window.lab.view.frames > {f0['f']}")     # it does draw
        f1 = page.do("eval", js=count)
        assert f1["f"] - f0["f"] <= 2 * (f1["t"] - f0["t"]) / 1000.0 + 1, (f0, f1)
    finally:
        bridge.stop()
