"""The drones as the fault campaign flies them: the shared drone model behind the firmware's rules and a link.

Per drone, what the crazyflie node and the firmware would do with the swarm core's commands:
- the high-level commander flies takeoff and land (the firmware's 7th-order polynomial), and hovers at the
  end of a takeoff; a land ends with the motors off; a takeoff or land first hands a streamed drone back to
  it (the driver's notify-setpoint-stop);
- streamed setpoints go through the firmware's setpoint watchdog (dandelion.sim.watchdog): level out when
  older than 0.5 s, motors off and locked when older than 2 s;
- an emergency stop turns the motors off and locks the drone until reboot; a locked drone does not take off;
- a link that died or hangs carries nothing; one that loses packets drops each streamed setpoint with its
  loss fraction (takeoff, land and emergency stop are acknowledged commands: the radio resends them);
- a streamed setpoint takes a drone back from a land only when it comes more than the driver's
  ``land_take_back_margin_s`` (0.1 s) after that land (the crazyflie node's rule: a setpoint computed before
  or with its land never cancels it); until then the drone keeps landing;
- a critical battery cuts the motors (locked) ``battery_shutdown_s`` after the warning if still flying;
- a drone's mocap marker swap (``extpos_offset``: the reported pose minus the true one) reaches its onboard
  estimator too, over its link (the crazyflie node forwards mocap as extpos): the drone tracks its setpoint
  with its estimate off by the offset its link last carried (``estimate_offset``); a dead or hung link carries
  no extpos, so a swap that begins or ends meanwhile reaches the estimate only when the link is back.
Everything takes the campaign's clock; randomness comes from the caller's generator.
"""
import math
from typing import List, Optional

import numpy as np

from dandelion.core.dynamics import DroneDynamics, DroneModelParams
from dandelion.drivers.config import DriverSettings
from dandelion.sim.watchdog import LEVEL_OUT_DRAG_1_S, StreamWatch, stream_watch

OFF, HL, STREAM = "off", "hl", "stream"
TAKEOFF_HEIGHT_M = 0.5       # the crazyflie node's default ~takeoff_height_m
TAKEOFF_DURATION_S = 2.0
LAND_DURATION_S = 2.5
BATTERY_SHUTDOWN_S = 20.0    # the sim's battery model: shutdown ~20 s after low power at hover


def poly7(tau: float) -> float:
    """The high-level commander's rest-to-rest profile s(τ), τ in [0, 1]."""
    tau = min(max(tau, 0.0), 1.0)
    return 35 * tau ** 4 - 84 * tau ** 5 + 70 * tau ** 6 - 20 * tau ** 7


class Plant:
    def __init__(self, start, rng: np.random.Generator, substep_s: float = 0.01,
                 take_back_margin_s: float = DriverSettings().land_take_back_margin_s):
        self.dyn = DroneDynamics(start, DroneModelParams(max_substep_s=substep_s),
                                 seed=int(rng.integers(2 ** 31)))
        self.rng = rng
        n = self.n = self.dyn.n
        self.mode = [OFF] * n
        self.plan = [None] * n                  # HL: (t0, from (3,), to (3,), duration, motors off at the end)
        self.ref = self.dyn.position.copy()
        self.vref = np.zeros((n, 3))
        self.aff = np.zeros((n, 3))
        self.stream_t = np.full(n, -math.inf)   # when the last streamed setpoint arrived
        self.locked = np.zeros(n, bool)
        self.lock_reason = [""] * n
        self.link = ["ok"] * n                  # ok | dead | hung
        self.loss = np.zeros(n)                 # fraction of streamed setpoints lost
        self.shutdown_at = [None] * n           # battery: motors off at this time
        self.events: List[tuple] = []           # (t, drone, what) for the report
        self.extpos_offset = np.zeros((n, 3))    # the mocap's report minus the truth (a marker swap)
        self.estimate_offset = np.zeros((n, 3))  # the onboard estimate's error: the extpos_offset its link last carried
        self.take_back_margin_s = take_back_margin_s
        self.land_t = np.full(n, -math.inf)     # when each drone's last land arrived
        self.held_back = 0                      # setpoints that came too soon after a land to take the drone back

    # -- what reaches a drone ----------------------------------------------------------------------------
    def reachable(self, i: int) -> bool:
        return self.link[i] == "ok"

    def flying(self) -> np.ndarray:
        return self.dyn.motors_on & (self.dyn.position[:, 2] > 0.02)

    def airborne(self) -> np.ndarray:
        """Off the floor (motors on or falling)."""
        return self.dyn.position[:, 2] > 0.02

    def _lock(self, i: int, now: float, why: str):
        if self.dyn.motors_on[i] or not self.locked[i]:
            self.events.append((now, i, f"motors off, locked: {why}"))
        self.dyn.motors_on[i] = False
        self.mode[i], self.plan[i] = OFF, None
        self.locked[i] = True
        self.lock_reason[i] = why

    def takeoff(self, now: float, drones=None):
        for i in (range(self.n) if drones is None else drones):
            if not self.reachable(i) or self.locked[i]:
                continue
            p = self.dyn.position[i] if self.mode[i] == OFF else self.ref[i]
            self.plan[i] = (now, p.copy(), np.array([p[0], p[1], TAKEOFF_HEIGHT_M]), TAKEOFF_DURATION_S, False)
            self.mode[i] = HL
            self.dyn.motors_on[i] = True

    def land(self, now: float, drones=None):
        for i in (range(self.n) if drones is None else drones):
            if not self.reachable(i) or not self.dyn.motors_on[i]:
                continue
            p = self.ref[i].copy()
            self.plan[i] = (now, p, np.array([p[0], p[1], 0.0]), LAND_DURATION_S, True)
            self.mode[i] = HL
            self.land_t[i] = now

    def emergency_stop(self, now: float):
        for i in range(self.n):
            if self.reachable(i):
                self._lock(i, now, "emergency stop")

    def stream(self, now: float, i: int, p, v, a) -> bool:
        """A streamed setpoint for drone i; False when the link lost it."""
        if not self.reachable(i) or (self.loss[i] > 0 and self.rng.random() < self.loss[i]):
            return False
        if self.locked[i]:
            return True
        if self.mode[i] == OFF and not self.dyn.motors_on[i]:
            return True                          # a setpoint to a drone on the floor: the firmware ignores it
        if self.mode[i] == HL and self.plan[i][4] and now <= self.land_t[i] + self.take_back_margin_s:
            self.held_back += 1                  # the driver keeps it landing: too soon after its land
            return True
        self.mode[i], self.plan[i] = STREAM, None
        self.ref[i], self.vref[i], self.aff[i] = p, v, a
        self.stream_t[i] = now
        return True

    def battery_critical(self, now: float, i: int):
        if self.shutdown_at[i] is None:
            self.shutdown_at[i] = now + BATTERY_SHUTDOWN_S

    # -- time ------------------------------------------------------------------------------------------
    def stream_age_s(self, now: float, i: int) -> float:
        return now - self.stream_t[i] if self.mode[i] == STREAM else 0.0

    def step(self, now: float, dt: float):
        ref, vref, aff = self.ref.copy(), self.vref.copy(), self.aff.copy()
        dyn = self.dyn
        carried = np.array(self.link) == "ok"               # the links that carry extpos (reachable)
        self.estimate_offset[carried] = self.extpos_offset[carried]
        for i in range(self.n):
            if self.shutdown_at[i] is not None and now >= self.shutdown_at[i] and dyn.motors_on[i]:
                self._lock(i, now, "battery shutdown")
            m = self.mode[i]
            if m == HL:
                t0, a, b, dur, off = self.plan[i]
                s = poly7((now - t0) / dur)
                self.ref[i] = ref[i] = a + (b - a) * s
                vref[i] = aff[i] = 0.0
                if off and now - t0 >= dur:
                    dyn.motors_on[i] = False
                    self.mode[i], self.plan[i] = OFF, None
            elif m == STREAM:
                w = stream_watch(now - self.stream_t[i])
                if w is StreamWatch.SHUTDOWN:
                    self._lock(i, now, "setpoint watchdog: no setpoint for 2 s")
                elif w is StreamWatch.LEVEL_OUT:
                    # No horizontal position control: hold the current xy with a velocity reference that
                    # leaves only the firmware's drag (a = −0.3 v); the height loop keeps its setpoint.
                    k = 2 * dyn.params.zeta_xy * dyn.params.omega_xy
                    ref[i, :2] = dyn.position[i, :2]
                    vref[i, :2] = dyn.velocity[i, :2] * (1 - LEVEL_OUT_DRAG_1_S / k)
                    aff[i, :2] = 0.0
        if not dyn.motors_on.any() and not self.airborne().any() and not dyn.velocity.any():
            return                               # everything rests on the floor: nothing would change
        # The onboard controller tracks its estimate: an estimate off by e puts the drone at ref − e.
        dyn.step(dt, ref - self.estimate_offset, vref, aff)
