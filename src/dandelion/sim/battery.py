"""The simulated Crazyflie's battery and power management (pm.c): charge, voltage, sag, pm.state."""
import numpy as np

PM_BATTERY, PM_CHARGING, PM_CHARGED, PM_LOW_POWER, PM_SHUTDOWN = range(5)

_OCV = np.array([[0.0, 3.00], [0.05, 3.30], [0.10, 3.50], [0.20, 3.65], [0.50, 3.80], [0.80, 4.00],
                 [1.00, 4.20]])


class Battery:
    """A 250 mAh LiPo: open-circuit voltage from the state of charge, sag under load.

    Flying at hover load empties a full battery in ``flight_time_s`` (7 min); idle drain is 1/40 of that.
    Low power: vbat < 3.2 V for 5 s (firmware PM_BAT_LOW_VOLTAGE, LOWPOWER_TIME); shutdown < 3.0 V."""

    def __init__(self, soc=1.0, flight_time_s=420.0, sag_v=0.30):
        self.soc = float(soc)
        self.flight_time_s = flight_time_s
        self.sag_v = sag_v
        self.vbat = self.ocv()
        self.charging = False
        self.state = PM_BATTERY
        self._low_since = None
        self._crit_since = None

    def ocv(self) -> float:
        return float(np.interp(self.soc, _OCV[:, 0], _OCV[:, 1]))

    def update(self, now, dt, load):
        """load: thrust / hover thrust (0 when the motors are off). vbat is low-passed (τ 0.5 s) as the
        firmware's filtered battery voltage; shutdown needs 1 s below 3.0 V."""
        drain = (load if load > 0 else 0.025) * dt / self.flight_time_s
        if self.charging:
            self.soc = min(1.0, self.soc + dt / 3600.0)
        else:
            self.soc = max(0.0, self.soc - drain)
        target = self.ocv() - self.sag_v * load
        self.vbat += (target - self.vbat) * min(1.0, dt / 0.5)
        if self.state == PM_SHUTDOWN:
            return
        if self.charging:
            self.state = PM_CHARGED if self.soc >= 1.0 else PM_CHARGING
            self._low_since = self._crit_since = None
            return
        if self.vbat < 3.0:
            self._crit_since = now if self._crit_since is None else self._crit_since
            if now - self._crit_since >= 1.0:
                self.state = PM_SHUTDOWN
                return
        else:
            self._crit_since = None
        if self.vbat < 3.2:
            self._low_since = now if self._low_since is None else self._low_since
            if now - self._low_since >= 5.0:
                self.state = PM_LOW_POWER
        else:
            self._low_since = None
            if self.state != PM_LOW_POWER:
                self.state = PM_BATTERY

    @property
    def level_pct(self) -> int:
        return int(max(0.0, min(100.0, (self.vbat - 3.0) / 1.2 * 100.0)))
