"""CRTP port 13 (platform) and the console's boot text of the software Crazyflie (platformservice.c,
system.c).

Version channel 1: [0] -> [0, int32 protocol version 12]; [1] -> [1, firmware version string];
[2] -> [2, device type name "Crazyflie 2.1"]. Platform channel 0 (the deprecated path cflib still uses
for firmware older than protocol 12): [1, arm] -> [1, success, armed]; [2] crash recovery -> [2, success,
not crashed]; [0, on] continuous wave and [3, ok] user notification are answered as the firmware
(echo; empty). The boot text is what system.c prints at start, held in the console queue until a client
is connected, then sent on port 0 in 30-byte packets (so a client sees it once, on its first connect).
"""
import struct

from . import protocol as P
from . import stock_toc

DEVICE_TYPE_NAME = "Crazyflie 2.1"
FIRMWARE_VERSION = stock_toc.RELEASE            # the release the TOCs follow
FLASH_KB = 1024


def boot_text(drone: str, cpu_id: int) -> str:
    return (
        "SYS: ----------------------------\n"
        f"SYS: {DEVICE_TYPE_NAME} is up and running!\n"
        f"SYS: Build dandelion-sim:{drone} ({FIRMWARE_VERSION}) MODIFIED\n"
        f"SYS: I am 0x{cpu_id:024X} and I have {FLASH_KB}KB of flash!\n"
        "CFGBLK: v1, verification [OK]\n"
        "DECK_CORE: 1 deck(s) found\n"
        "DECK_CORE: Calling INIT on driver bcBuzzer for deck 0\n"
        "IMU: BMI088: Using I2C interface.\n"
        "ESTIMATOR: Using Complementary (1) estimator\n"
        "CONTROLLER: Using PID (1) controller\n"
        "MTR-DRV: Using brushed motor driver\n"
        "SYS: About to run tests in system.c.\n"
        "SYS: Self test passed!\n"
        "STAB: Wait for sensor calibration...\n"
        "STAB: Ready to fly.\n")


def console_packets(text: str):
    data = text.encode()
    return [P.packet(P.PORT_CONSOLE, 0, data[i:i + P.MAX_PAYLOAD]) for i in range(0, len(data), P.MAX_PAYLOAD)]


class PlatformPort:
    def __init__(self, fw):
        self.fw = fw

    def handle(self, ch, p, now):
        fw = self.fw
        if ch == 1 and p:
            if p[0] == 0:
                return [P.packet(P.PORT_PLATFORM, 1, struct.pack("<Bi", 0, P.PROTOCOL_VERSION))]
            if p[0] == 1:
                return [P.packet(P.PORT_PLATFORM, 1, b"\x01" + FIRMWARE_VERSION.encode()[:P.MAX_PAYLOAD - 1])]
            if p[0] == 2:
                return [P.packet(P.PORT_PLATFORM, 1, b"\x02" + DEVICE_TYPE_NAME.encode())]
            return []
        if ch == 0 and p:
            cmd = p[0]
            if cmd == 0:                                   # continuous wave (radio test): echoed
                return [P.packet(P.PORT_PLATFORM, 0, bytes(p))]
            if cmd == 1:                                   # deprecated arming request
                if len(p) < 2:
                    return [P.packet(P.PORT_PLATFORM, 0, bytes([1, 0, int(fw.armed)]))]
                ok = fw.supervisor.arm(bool(p[1]))
                return [P.packet(P.PORT_PLATFORM, 0, bytes([1, int(ok), int(fw.armed)]))]
            if cmd == 2:                                   # deprecated crash recovery
                ok = fw.supervisor.recover()
                return [P.packet(P.PORT_PLATFORM, 0, bytes([2, int(ok), int(not fw.crashed)]))]
            if cmd == 3:                                   # user notification: an empty packet back
                return [P.packet(P.PORT_PLATFORM, 0, b"")]
        return []
