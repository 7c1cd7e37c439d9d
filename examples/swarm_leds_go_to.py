#!/usr/bin/env python3
"""Four Crazyflies flown with cflib's Swarm: each lights its LEDs (led.bitmask), takes off, flies a square
with relative go_to and lands. The same script flies real drones (radio:// URIs) or the software
Crazyflies (udp:// URIs of `python -m dandelion.sim.crazyflie --count 4`).

    examples/swarm_leds_go_to.py udp://127.0.0.1:19850 udp://127.0.0.1:19851 udp://127.0.0.1:19852 udp://127.0.0.1:19853
"""
import argparse
import time

import cflib.crtp
from cflib.crazyflie.swarm import CachedCfFactory, Swarm

LED_ENABLE = 0x80
LEDS_BY_DRONE = (0x01, 0x02, 0x04, 0x08)          # blue left, green left, red left, green right


def fly(scf, leds, height_m, side_m, leg_s):
    cf = scf.cf
    cf.param.set_value("led.bitmask", LED_ENABLE | leds)
    hl = cf.high_level_commander
    hl.takeoff(height_m, 2.0)
    time.sleep(2.5)
    for dx, dy in ((side_m, 0.0), (0.0, side_m), (-side_m, 0.0), (0.0, -side_m)):
        hl.go_to(dx, dy, 0.0, 0.0, leg_s, relative=True)
        time.sleep(leg_s + 0.3)
    hl.land(0.0, 2.0)
    time.sleep(2.5)
    hl.stop()
    cf.param.set_value("led.bitmask", 0)


def run(uris, height_m=0.5, side_m=0.3, leg_s=1.5, cache_dir="./cache"):
    """Fly the pattern on every drone at once; returns when all have landed."""
    cflib.crtp.init_drivers()
    args = {uri: [LEDS_BY_DRONE[k % len(LEDS_BY_DRONE)], height_m, side_m, leg_s] for k, uri in enumerate(uris)}
    with Swarm(uris, factory=CachedCfFactory(rw_cache=cache_dir)) as swarm:
        swarm.reset_estimators()
        swarm.parallel_safe(fly, args_dict=args)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("uris", nargs="+")
    ap.add_argument("--height", type=float, default=0.5)
    ap.add_argument("--side", type=float, default=0.3)
    a = ap.parse_args()
    run(a.uris, a.height, a.side)


if __name__ == "__main__":
    main()
