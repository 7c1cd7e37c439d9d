"""What a cflib script meets at connect and in common use, through the real cflib 0.1.34 over UDP: the
platform's version queries, the console's boot text, cflib's link statistics (latency from its pings),
arming through the supervisor and the deprecated platform path. No assertion on wall-clock speed."""
import math


import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

from dandelion.sim.platform import DEVICE_TYPE_NAME, FIRMWARE_VERSION
from dandelion.sim.testing import wait_until

cflib.crtp.init_drivers()


def test_versions_console_boot_text_and_latency(sim):
    sim = sim(1)
    cf = Crazyflie()
    text = []
    cf.console.receivedChar.add_callback(text.append)
    latencies = []
    cf.link_statistics.latency_updated.add_callback(latencies.append)
    with SyncCrazyflie(sim.uris[0], cf=cf) as scf:
        assert scf.cf.platform.get_protocol_version() == 12
        replies = {}

        def on_version(pk):
            if pk.channel == 1:
                replies[pk.data[0]] = bytes(pk.data[1:])
        scf.cf.add_port_callback(CRTPPort.PLATFORM, on_version)
        for cmd in (1, 2):
            pk = CRTPPacket()
            pk.set_header(CRTPPort.PLATFORM, 1)
            pk.data = bytes([cmd])
            scf.cf.send_packet(pk)
        assert wait_until(lambda: 1 in replies and 2 in replies)
        assert replies[1].decode() == FIRMWARE_VERSION and replies[2].decode() == DEVICE_TYPE_NAME
        assert wait_until(lambda: "Ready to fly." in "".join(text))
        boot = "".join(text)
        assert f"{DEVICE_TYPE_NAME} is up and running!" in boot and "1024KB of flash" in boot
        assert wait_until(lambda: len(latencies) >= 3), "cflib's 10 Hz pings are echoed"
        assert all(math.isfinite(x) and x > 0 for x in latencies)
        assert scf.cf.link_statistics.latency.latency > 0
    # A second connect gets no boot text again (the console queue was drained), as on a real drone.
    cf2 = Crazyflie()
    again = []
    cf2.console.receivedChar.add_callback(again.append)
    with SyncCrazyflie(sim.uris[0], cf=cf2) as scf:
        scf.wait_for_params()
    assert "up and running" not in "".join(again)


def test_arming_via_supervisor_and_the_deprecated_platform_channel(sim):
    sim = sim(1)
    with SyncCrazyflie(sim.uris[0]) as scf:
        cf = scf.cf
        fw = sim.firmware(1)
        assert fw.armed, "a CF 2.1 auto-arms"
        cf.supervisor.send_arming_request(False)
        assert wait_until(lambda: not fw.armed)
        cf.supervisor.send_arming_request(True)
        assert wait_until(lambda: fw.armed)
        answers = []
        cf.add_port_callback(CRTPPort.PLATFORM, lambda pk: answers.append(bytes(pk.data)) if pk.channel == 0 else None)
        pk = CRTPPacket()
        pk.set_header(CRTPPort.PLATFORM, 0)
        pk.data = bytes([1, 0])                 # deprecated arming request: disarm
        cf.send_packet(pk)
        assert wait_until(lambda: answers) and answers[0] == bytes([1, 1, 0])
        assert not fw.armed
