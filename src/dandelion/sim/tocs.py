"""The TOCs every simulated drone carries, and where each log variable's value comes from.

The log and param TOCs are the stock Crazyflie 2.1 ones (stock_toc.py, generated from crazyflie-firmware;
params.py for the values after boot); firmware "dandelion" adds the vibro group, so its param TOC and CRC
differ. LOG_GETTERS maps a log variable to a function of the firmware and the body's Sensors; a variable
without one reads 0 (``log_getters``).
"""
import math

from . import protocol as P
from . import stock_toc
from .buzzer import FIRMWARES, N_EFFECTS, VIBRO_DUTY_DEFAULT
from .params import stock_entries
from dandelion.compressed_quaternion import compress_quaternion


def _e(group, name, t, ro=False):
    return P.TocEntry(group, name, t, ro)


# The stock Crazyflie 2.1 TOCs (stock_toc.py, generated from crazyflie-firmware; params.py).
LOG_ENTRIES = [_e(g, n, t) for g, n, t, _by_function in stock_toc.LOGS]

# (entry, value after boot); STOCK_DEFAULTS: the static defaults the firmware answers for them.
PARAM_ENTRIES, STOCK_DEFAULTS = stock_entries(N_EFFECTS)


# The dandelion firmware's vibromotor params (PARAM_ADD_WITH_CALLBACK: applied at once, buzzer.py).
VIBRO_PARAM_ENTRIES = [
    (_e("vibro", "freq", P.P_FLOAT), 0.0),
    (_e("vibro", "duty", P.P_UINT8), VIBRO_DUTY_DEFAULT),
    # Drive shaping (vibromotor.py): at onset the motor is driven continuously at its maximum operating
    # voltage for vibro.kick ms (overdrive); at offset the bridge reverses it for vibro.brake ms. 0 = off.
    (_e("vibro", "kick", P.P_UINT16), 0),
    (_e("vibro", "brake", P.P_UINT16), 0),
]
VIBRO_SHAPE_MAX_MS = 1000


def check_firmware(firmware: str) -> str:
    if firmware not in FIRMWARES:
        raise ValueError(f"firmware must be one of {', '.join(FIRMWARES)}, got {firmware!r}")
    return firmware


def build_tocs(extra_log=(), extra_params=(), firmware: str = "stock"):
    """The log TOC and param TOC (and param defaults) every simulated drone carries.
    ``extra_*`` add entries (a changed TOC gets a new CRC); firmware "dandelion" adds the vibro group
    (so its param TOC, and CRC, differ from the stock one)."""
    log_toc = P.Toc("log", list(LOG_ENTRIES) + list(extra_log))
    pe = list(PARAM_ENTRIES) + (VIBRO_PARAM_ENTRIES if check_firmware(firmware) == "dandelion" else []) \
        + list(extra_params)
    param_toc = P.Toc("param", [e for e, _ in pe])
    P.distinct_crcs(log_toc, param_toc)
    return log_toc, param_toc, [d for _, d in pe]


def _zero(fw, s):
    return 0.0


def _tgt(i):
    return lambda fw, s: (fw._target().pos[i] if fw._target() is not None else s.est_pos[i])


def _tgv(i):
    def f(fw, s):
        t = fw._target()
        return t.vel[i] if (t is not None and t.vel is not None) else 0.0
    return f


def _ext(i):
    return lambda fw, s: fw.extpos[i] if fw.extpos is not None else 0.0


def _quat(i):
    def f(fw, s):
        half = math.radians(fw.yaw_deg) / 2
        return (0.0, 0.0, math.sin(half), math.cos(half))[i]
    return f


LOG_GETTERS = {}
for _i, _ax in enumerate("xyz"):
    LOG_GETTERS[f"stateEstimate.{_ax}"] = (lambda i: lambda fw, s: s.est_pos[i])(_i)
    LOG_GETTERS[f"stateEstimate.v{_ax}"] = (lambda i: lambda fw, s: s.est_vel[i])(_i)
    LOG_GETTERS[f"stateEstimate.a{_ax}"] = (lambda i: lambda fw, s: s.acc[i])(_i)
    LOG_GETTERS[f"kalman.state{_ax.upper()}"] = (lambda i: lambda fw, s: s.est_pos[i])(_i)
    LOG_GETTERS[f"kalman.varP{_ax.upper()}"] = lambda fw, s: s.var_p
    LOG_GETTERS[f"locSrv.{_ax}"] = _ext(_i)
    LOG_GETTERS[f"ctrltarget.{_ax}"] = _tgt(_i)
    LOG_GETTERS[f"ctrltarget.v{_ax}"] = _tgv(_i)
for _i, _q in enumerate(("qx", "qy", "qz", "qw")):
    LOG_GETTERS[f"stateEstimate.{_q}"] = _quat(_i)
for _g in ("stateEstimate", "stabilizer"):
    LOG_GETTERS[f"{_g}.roll"] = lambda fw, s: s.roll_deg
    LOG_GETTERS[f"{_g}.pitch"] = lambda fw, s: s.pitch_deg
    LOG_GETTERS[f"{_g}.yaw"] = lambda fw, s: fw.yaw_deg
LOG_GETTERS["stateEstimateZ.quat"] = lambda fw, s: compress_quaternion([_quat(i)(fw, s) for i in range(4)])
LOG_GETTERS.update({
    "ctrltarget.yaw": lambda fw, s: fw.yaw_deg,
    "stabilizer.thrust": lambda fw, s: fw._thrust(s),
    "pm.vbat": lambda fw, s: fw.battery.vbat,
    "pm.state": lambda fw, s: fw.battery.state,
    "pm.batteryLevel": lambda fw, s: fw.battery.level_pct,
    "supervisor.info": lambda fw, s: fw.supervisor.bits(),
    "sys.canfly": lambda fw, s: int(fw.can_fly),
    "sys.isFlying": lambda fw, s: int(fw.motors_on),
    "sys.isTumbled": _zero,
})
for _m in ("m1", "m2", "m3", "m4"):
    LOG_GETTERS[f"motor.{_m}"] = (lambda m: lambda fw, s: (
        fw.param(f"motorPowerSet.{m}") if fw.param("motorPowerSet.enable") == 1 else
        fw.param("motorPowerSet.m1") if fw.param("motorPowerSet.enable") in (2, 3) else fw._thrust(s)))(_m)


def log_getters(log_toc: P.Toc):
    """The value function of every entry of ``log_toc``, in TOC order."""
    return [LOG_GETTERS.get(e.full_name, _zero) for e in log_toc.entries]
