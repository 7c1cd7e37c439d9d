"""The ERM vibromotor a drone carries: how fast it spins for the drive it gets (first-order model, closed form).

Speed ``s`` is a fraction of the rated speed (1.0 = what the motor reaches at its rated voltage). An ERM's
vibration amplitude is the eccentric mass's centripetal force, so amplitude = rated_amplitude_g * s**2, and its
vibration frequency is the rotation rate, s * rated_speed_rpm / 60.

Drive ``u``: the voltage on the motor as a fraction of the rated voltage, or None (open circuit: it coasts).
  driven     ds/dt = (u - s) / tau_drive      back-EMF: the steady speed is proportional to the voltage
  coasting   ds/dt = -s / tau_coast           friction only
Overdrive is u > 1 (up to max_voltage_v / rated_voltage_v); active braking is u < 0 (the voltage reversed by a
bridge driver): the speed falls through 0 fast and, held too long, the motor spins up backwards (|s| vibrates).
The time constants come from the datasheet's step response: rise_time_s is rest -> 90 % of rated speed at rated
voltage, so tau_drive = rise_time_s / ln 10; stop_time_s is rated -> 10 % with the drive removed, so
tau_coast = stop_time_s / ln 10. Between changes of the drive s(t) = u + (s0 - u) exp(-t / tau) exactly, so
``ErmMotor`` is exact whatever the step, and the felt edges are the exact times |s| crosses the threshold.

Pure (no rospy); time is an argument. ``DriveSignal`` is what the firmware puts on the motor pin.
"""
from dataclasses import dataclass
import math

from dandelion.config import ConfigError, load_yaml, number, unknown_keys

LN10 = math.log(10.0)
DEFAULT_FELT_THRESHOLD = 0.5
_MOTOR_KEYS = ("part", "rated_voltage_v", "max_voltage_v", "rated_speed_rpm", "rated_amplitude_g",
               "rise_time_s", "stop_time_s")


@dataclass(frozen=True)
class MotorType:
    """One motor type as data (config/vibromotors.yaml)."""
    name: str
    part: str
    rated_voltage_v: float
    max_voltage_v: float
    rated_speed_rpm: float
    rated_amplitude_g: float
    rise_time_s: float
    stop_time_s: float

    @property
    def tau_drive_s(self) -> float:
        return self.rise_time_s / LN10

    @property
    def tau_coast_s(self) -> float:
        return self.stop_time_s / LN10

    @property
    def overdrive_ratio(self) -> float:
        """The most the drive may be, as a fraction of rated voltage (max operating / rated)."""
        return self.max_voltage_v / self.rated_voltage_v

    @property
    def rated_freq_hz(self) -> float:
        return self.rated_speed_rpm / 60.0

    def amplitude_g(self, speed: float) -> float:
        return self.rated_amplitude_g * speed * speed

    def rise_time_to(self, fraction: float, u: float = 1.0, s0: float = 0.0) -> float:
        """Closed form: time for the speed to go from s0 up to ``fraction`` under constant drive u (inf if never)."""
        if fraction <= s0:
            return 0.0
        if u <= fraction:
            return math.inf
        return self.tau_drive_s * math.log((u - s0) / (u - fraction))

    def coast_time_to(self, fraction: float, s0: float = 1.0) -> float:
        """Closed form: time for the coasting speed to fall from s0 to ``fraction``."""
        if fraction >= s0:
            return 0.0
        if fraction <= 0:
            return math.inf
        return self.tau_coast_s * math.log(s0 / fraction)

    def brake_time_to(self, fraction: float, u_brake: float = 1.0, s0: float = 1.0) -> float:
        """Closed form: time for the speed to fall from s0 to ``fraction`` under reverse drive -u_brake."""
        if fraction >= s0:
            return 0.0
        return self.tau_drive_s * math.log((s0 + u_brake) / (fraction + u_brake))

    def overdrive_time_to_rated(self, u: float = None) -> float:
        """How long overdrive u (default the maximum) takes from rest to rated speed: the kick that lands on rated."""
        u = self.overdrive_ratio if u is None else u
        return self.rise_time_to(1.0, u)


def parse_motor_type(name: str, d, source: str = "vibromotors.yaml") -> MotorType:
    key = f"types.{name}"
    if not isinstance(d, dict):
        raise ConfigError(source, key, f"must be a mapping, got {type(d).__name__}")
    unknown_keys(source, key, d, _MOTOR_KEYS)
    for k in _MOTOR_KEYS:
        if k not in d:
            raise ConfigError(source, f"{key}.{k}", "missing")
    if not isinstance(d["part"], str) or not d["part"]:
        raise ConfigError(source, f"{key}.part", f"must be a non-empty string, got {d['part']!r}")
    v = {k: number(source, f"{key}.{k}", d[k], positive=True) for k in _MOTOR_KEYS[1:]}
    if v["max_voltage_v"] < v["rated_voltage_v"]:
        raise ConfigError(source, f"{key}.max_voltage_v",
                          f"must be >= rated_voltage_v ({v['rated_voltage_v']:g}), got {v['max_voltage_v']:g}")
    return MotorType(name=name, part=d["part"], **v)


@dataclass(frozen=True)
class VibromotorConfig:
    types: dict
    default: str
    felt_threshold: float

    def motor(self, name: str = None) -> MotorType:
        """A motor type by name (default: the config's default); ConfigError naming the known ones."""
        n = self.default if name in (None, "") else name
        if n not in self.types:
            raise ConfigError("vibromotors", "motor type", f"unknown {n!r} (known: {', '.join(sorted(self.types))})")
        return self.types[n]


def parse_vibromotors(data: dict, source: str = "vibromotors.yaml") -> VibromotorConfig:
    unknown_keys(source, "", data, ("types", "default", "felt_threshold"))
    types = data.get("types")
    if not isinstance(types, dict) or not types:
        raise ConfigError(source, "types", "must be a non-empty mapping of motor types")
    parsed = {str(n): parse_motor_type(str(n), d, source) for n, d in types.items()}
    default = data.get("default", next(iter(parsed)))
    if default not in parsed:
        raise ConfigError(source, "default", f"names no motor type: {default!r} (known: {', '.join(sorted(parsed))})")
    th = number(source, "felt_threshold", data.get("felt_threshold", DEFAULT_FELT_THRESHOLD), positive=True, hi=1.0)
    return VibromotorConfig(types=parsed, default=default, felt_threshold=th)


def load_vibromotors(path: str) -> VibromotorConfig:
    return parse_vibromotors(load_yaml(path), source=path)


@dataclass(frozen=True)
class FeltEdge:
    """|speed| crossed the felt threshold: on = felt onset (rising), off = felt offset. Time in the drive's clock."""
    drone: str
    time_s: float
    on: bool
    speed: float


class ErmMotor:
    """One motor's speed, advanced exactly through piecewise-constant drive."""

    def __init__(self, mtype: MotorType, threshold: float = DEFAULT_FELT_THRESHOLD, t0: float = 0.0,
                 drone: str = ""):
        if not (0 < threshold <= 1):
            raise ValueError(f"felt threshold must be in (0, 1] of rated speed, got {threshold!r}")
        self.type = mtype
        self.threshold = float(threshold)
        self.drone = drone
        self.t = float(t0)
        self.speed = 0.0
        self.felt = False

    @property
    def amplitude_g(self) -> float:
        return self.type.amplitude_g(self.speed)

    def set_speed(self, speed: float):
        """Start from a given speed (tests, benches); felt follows it."""
        self.speed = float(speed)
        self.felt = abs(self.speed) >= self.threshold

    def advance(self, t1: float, u) -> list:
        """Hold drive u (fraction of rated voltage, None = coast) from self.t to t1; returns the FeltEdges."""
        dt = t1 - self.t
        if not dt > 0:
            return []
        if u is None:
            tau, target = self.type.tau_coast_s, 0.0
        else:
            tau, target = self.type.tau_drive_s, float(u)
        s0 = self.speed
        s1 = target + (s0 - target) * math.exp(-dt / tau)
        edges = []
        th = self.threshold
        # The segment is monotonic (an exponential toward target): each of +th, -th is crossed at most once.
        for level in ((-th, th) if s1 >= s0 else (th, -th)):   # in time order
            if s1 >= s0:
                crossed = s0 < level <= s1
                on = level > 0
            else:
                crossed = s0 > level >= s1
                on = level < 0
            if not crossed or on == self.felt:
                continue
            tc = self.t + tau * math.log((s0 - target) / (level - target))
            self.felt = on
            edges.append(FeltEdge(self.drone, min(max(tc, self.t), t1), on, level))
        self.speed = s1
        self.t = t1
        return sorted(edges, key=lambda e: e.time_s)

    def run(self, t1: float, drive: "DriveSignal") -> list:
        """Advance to t1 through the drive signal's changes (square-wave edges, overdrive, brake)."""
        edges = []
        while self.t < t1:
            if self._jump_periods(t1, drive):
                continue
            tn = min(drive.next_change(self.t), t1)
            if tn <= self.t:
                tn = min(self.t + 1e-6, t1)
            edges += self.advance(tn, drive.level(0.5 * (self.t + tn)))
        return edges


    def _jump_periods(self, t1, drive) -> bool:
        """A fast square wave (a kHz tone) would cost two segments per period: over whole periods the speed map
        is affine (s -> a s + b, exact), so jump as many periods as stay clear of the threshold."""
        w = drive.plain_square(self.t, t1)
        if w is None:
            return False
        period, n_max = w
        if n_max < 4:
            return False
        on_s, off_s = drive.duty * period, (1 - drive.duty) * period
        ed, ec = math.exp(-on_s / self.type.tau_drive_s), math.exp(-off_s / self.type.tau_coast_s)
        a, b = ed * ec, (1 - ed) * ec                 # s after one period from its start (on phase first)
        ripple = max(1 - ed, 1 - ec) * (1 + abs(self.speed))   # bound of the swing inside one period
        th = self.threshold
        n = n_max
        while n >= 4:
            an = a ** n
            s_n = an * self.speed + b * (1 - an) / (1 - a)
            lo, hi = min(self.speed, s_n) - ripple, max(self.speed, s_n) + ripple
            if not (lo <= th <= hi or lo <= -th <= hi):
                self.speed, self.t = s_n, self.t + n * period
                return True
            n //= 2
        return False


class DriveSignal:
    """What the firmware puts on the motor: a square wave at rated voltage (on, freq_hz, duty from since_s;
    coasting in its off phases), an overdrive window at onset (continuous drive at ``kick_u``) and a brake
    window after the offset (reverse drive at -``brake_u``). Windows are (start_s, end_s) or None."""

    def __init__(self):
        self.on = False
        self.freq_hz = 0.0
        self.duty = 0.5
        self.since_s = 0.0
        self.kick = None
        self.kick_u = 1.0
        self.brake = None
        self.brake_u = 1.0

    def set(self, t: float, on: bool, freq_hz: float, duty: float, kick_s: float = 0.0, kick_u: float = 1.0,
            brake_s: float = 0.0, brake_u: float = 1.0):
        """The pin changes at t. An off -> on change starts a kick of kick_s (if > 0); on -> off a brake of brake_s."""
        was_on, old_hz = self.on, self.freq_hz
        self.on, self.freq_hz, self.duty = bool(on), float(freq_hz), float(duty)
        if on and not was_on:
            self.since_s = t
            self.brake = None
            self.kick = (t, t + kick_s) if kick_s > 0 else None
            self.kick_u = kick_u
        elif on and self.freq_hz != old_hz:
            self.since_s = t
        elif was_on and not on:
            self.kick = None
            self.brake = (t, t + brake_s) if brake_s > 0 else None
            self.brake_u = brake_u

    def idle(self, t: float) -> bool:
        """Nothing drives the motor from t on (off, any brake window over)."""
        return not self.on and (self.brake is None or t >= self.brake[1])

    def level(self, t: float):
        if self.brake is not None and self.brake[0] <= t < self.brake[1]:
            return -self.brake_u
        if not self.on:
            return None
        if self.kick is not None and self.kick[0] <= t < self.kick[1]:
            return self.kick_u
        if self.freq_hz <= 0:
            return 1.0
        return 1.0 if ((t - self.since_s) * self.freq_hz) % 1.0 < self.duty else None

    def plain_square(self, t: float, t1: float):
        """(period, whole periods until t1 or the next window) if t sits on a period start of a plain square wave
        (no kick or brake ahead before then), else None."""
        if not (self.on and self.freq_hz > 0 and 0 < self.duty < 1):
            return None
        period = 1.0 / self.freq_hz
        k = (t - self.since_s) / period
        if abs(k - round(k)) > 1e-6:
            return None
        end = t1
        for w in (self.kick, self.brake):
            if w is not None and w[1] > t:
                if w[0] <= t:
                    return None
                end = min(end, w[0])
        return period, int((end - t) / period + 1e-9)

    def next_change(self, t: float) -> float:
        """The first time after t at which level() may change."""
        cands = [w[k] for w in (self.kick, self.brake) if w is not None for k in (0, 1) if w[k] > t + 1e-12]
        if self.on and self.freq_hz > 0 and 0 < self.duty < 1:
            period = 1.0 / self.freq_hz
            n = math.floor((t - self.since_s) / period)
            for edge in (n + self.duty, n + 1.0, n + 1.0 + self.duty):
                te = self.since_s + edge * period
                if te > t + 1e-12:
                    cands.append(te)
                    break
        return min(cands) if cands else math.inf


def square_wave_response(mtype: MotorType, freq_hz: float, duty: float = 0.5, duration_s: float = None,
                         kick_s: float = 0.0, kick_u: float = None, threshold: float = DEFAULT_FELT_THRESHOLD,
                         dt_s: float = 0.0005):
    """Drive the motor from rest with a square wave (the patterns' switching) for duration_s (default: long
    enough for the periodic steady state) and return a dict: samples (t, speed) every dt_s, first felt onset,
    and the steady-state min/max/mean speed and the amplitudes over the last period."""
    if duration_s is None:
        duration_s = max(10 * (mtype.tau_drive_s + mtype.tau_coast_s), 5.0 / freq_hz)
    m = ErmMotor(mtype, threshold)
    d = DriveSignal()
    d.set(0.0, True, freq_hz, duty, kick_s=kick_s,
          kick_u=mtype.overdrive_ratio if kick_u is None else kick_u)
    samples, edges = [], []
    n = int(round(duration_s / dt_s))
    for i in range(1, n + 1):
        edges += m.run(i * dt_s, d)
        samples.append((i * dt_s, m.speed))
    last = [s for t, s in samples if t > duration_s - 1.0 / freq_hz]
    onset = next((e.time_s for e in edges if e.on), math.inf)
    return {"samples": samples, "felt_onset_s": onset, "edges": edges,
            "min": min(last), "max": max(last), "mean": sum(last) / len(last),
            "amp_min_g": mtype.amplitude_g(min(last)), "amp_max_g": mtype.amplitude_g(max(last))}
