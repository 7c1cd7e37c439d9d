"""The buzzer deck driving a vibromotor (firmware sound_cf2.c, buzzdeck.c, piezo.c; docs/crtp.md "The buzzer deck").

``sound.effect`` 0 is off; effect 12 is a constant 50 % square wave at ``sound.freq`` Hz. The deck makes
it with a 16-bit timer prescaler of ``329500 // freq``: the value is truncated to 16 bits exactly as the
firmware's uint16 does, so nothing below 329500/65535 ≈ 5.03 Hz can be rendered (3 Hz wraps round to
7.4 Hz, 5 Hz to 905 Hz). The sound task runs from a 10 ms FreeRTOS timer, so a param change shows on the
motor at the first 10 ms tick at or after the param's arrival. Other effects are melodies for a piezo; they are not modelled (rendered as
off, with a warning once).

Edges: every change of (on, rendered frequency) is recorded with the monotonic time at which the sim
rendered it. Time is injected (``update(now)``).

The *dandelion* firmware (the paper's modification, docs/sim.md "Firmware: stock or dandelion") adds a param group
``vibro``: ``vibro.freq`` (float32 Hz, 0 = off, VIBRO_MIN_HZ..VIBRO_MAX_HZ) and ``vibro.duty`` (uint8 %,
1..100). Their param callbacks (PARAM_ADD_WITH_CALLBACK) program the deck's PWM timer directly, so a write
shows on the motor at once, when the write is handled: no 10 ms sound tick (``VibroDrive``). While
``vibro.freq`` > 0 it owns the motor pin; the stock sound task's output shows again once it is 0
(``MotorOutput`` combines the two).
"""
from dataclasses import dataclass
import logging
import math

PIEZO_BASE_HZ = 329500
EFFECT_OFF = 0
EFFECT_TONE = 12
N_EFFECTS = 14
SOUND_TICK_S = 0.010
MIN_FREQ_HZ = PIEZO_BASE_HZ / 0xFFFF
# The dandelion firmware's vibro.freq range (Hz): 0.5 Hz is a 1 s on / 1 s off beat, the slowest a finger
# still reads as vibration rather than taps; 500 Hz is above what an ERM follows (its spin-up takes ms).
VIBRO_MIN_HZ = 0.5
VIBRO_MAX_HZ = 500.0
VIBRO_DUTY_DEFAULT = 50
FIRMWARES = ("stock", "dandelion")

log = logging.getLogger(__name__)


def rendered_frequency_hz(freq_param: int) -> float:
    """The square-wave frequency the deck really makes for ``sound.freq`` (0.0 = no output)."""
    f = int(freq_param)
    if f <= 0:
        return 0.0
    prescaler = (PIEZO_BASE_HZ // f) & 0xFFFF
    if prescaler == 0:
        return 0.0
    return PIEZO_BASE_HZ / prescaler


@dataclass(frozen=True)
class VibrationEdge:
    """One on/off (or frequency) change of a drone's vibromotor.

    time_s: monotonic time (s) the sim rendered it; freq_hz: rendered square-wave frequency while on
    (0 when off); requested_hz: the param behind it (``sound.freq``, or ``vibro.freq`` when source is
    "vibro"); effect: ``sound.effect`` (-1 for vibro edges); duty: fraction of a period the motor is driven."""
    drone: str
    time_s: float
    on: bool
    freq_hz: float
    requested_hz: float
    effect: int
    source: str = "sound"
    duty: float = 0.5


class BuzzerDeck:
    """The deck's state and its edges. Param changes are queued with the time they reached the firmware
    (``set_params(..., now=)``); ``update(now)`` renders every change whose sound tick has come, each at
    the first 10 ms tick (grid anchored at boot) at or after its arrival — so an edge never precedes the
    command, and a late physics thread delays the report of an edge, never its time stamp."""

    def __init__(self, drone: str, tick_s: float = SOUND_TICK_S, boot_time_s: float = 0.0):
        self.drone = drone
        self.tick_s = float(tick_s)
        self.boot_time_s = float(boot_time_s)
        self.effect = EFFECT_OFF
        self.freq = 4000
        self.on = False
        self.freq_hz = 0.0
        self.since_s = None
        self._pending = []          # (arrival time s, effect, freq) not rendered yet
        self._warned = set()

    def set_params(self, effect=None, freq=None, now=None):
        if effect is None and freq is None:
            return
        last_e, last_f = self._pending[-1][1:] if self._pending else (self.effect, self.freq)
        e = last_e if effect is None else int(effect)
        f = last_f if freq is None else int(freq)
        if now is None:
            self.effect, self.freq = e, f       # no time given: applies at the next update
            self._pending.append((-math.inf, e, f))
        else:
            self._pending.append((float(now), e, f))

    def _tick_at(self, t: float) -> float:
        """The first sound-timer tick at or after t."""
        if self.tick_s <= 0 or not math.isfinite(t):
            return t
        k = math.ceil((t - self.boot_time_s) / self.tick_s - 1e-9)
        return self.boot_time_s + k * self.tick_s

    def _target(self, effect, freq):
        if effect == EFFECT_TONE:
            f = rendered_frequency_hz(freq)
            if f > 0 and abs(f - freq) > 0.01 * max(freq, 1) and ("freq", freq) not in self._warned:
                self._warned.add(("freq", freq))
                log.warning("%s: sound.freq=%d Hz cannot be rendered by the buzzer deck (16-bit prescaler); "
                            "the motor runs at %.2f Hz", self.drone, freq, f)
            return (f > 0), f
        if effect != EFFECT_OFF and ("effect", effect) not in self._warned:
            self._warned.add(("effect", effect))
            log.warning("%s: sound.effect=%d is a piezo melody, not modelled for the vibromotor (off)",
                        self.drone, effect)
        return False, 0.0

    def update(self, now: float):
        """Render the queued changes whose tick is <= now; returns the list of VibrationEdges made."""
        edges = []
        while self._pending:
            t_arr, e, f = self._pending[0]
            tick = self._tick_at(t_arr) if math.isfinite(t_arr) else now
            if tick > now + 1e-9:
                break
            # Several changes in one tick: the sound task sees only the last one.
            j = 1
            while j < len(self._pending) and (not math.isfinite(self._pending[j][0])
                                              or self._tick_at(self._pending[j][0]) <= tick + 1e-9):
                _, e, f = self._pending[j]
                j += 1
            del self._pending[:j]
            self.effect, self.freq = e, f
            on, fr = self._target(e, f)
            if on == self.on and (not on or fr == self.freq_hz):
                continue
            self.on, self.freq_hz, self.since_s = on, (fr if on else 0.0), tick
            edges.append(VibrationEdge(self.drone, tick, on, self.freq_hz, f, e))
        return edges

    def level(self, t: float) -> bool:
        """Instantaneous square-wave output at time t (True = motor driven), 50 % duty."""
        if not self.on or self.since_s is None or self.freq_hz <= 0:
            return False
        phase = ((t - self.since_s) * self.freq_hz) % 1.0
        return phase < 0.5


class VibroDrive:
    """The dandelion firmware's ``vibro.freq`` / ``vibro.duty`` callbacks: applied when the write is
    handled. ``set_freq``/``set_duty`` return (applied value, problem or None): NaN, infinite and negative
    frequencies are refused (the value stays), others are clamped into range; the caller warns."""

    def __init__(self):
        self.freq_hz = 0.0
        self.duty_pct = VIBRO_DUTY_DEFAULT

    def set_freq(self, value):
        v = float(value)
        if not math.isfinite(v) or v < 0:
            return self.freq_hz, f"refused (not a frequency >= 0); keeping {self.freq_hz:g} Hz"
        if v == 0:
            self.freq_hz = 0.0
            return 0.0, None
        c = min(max(v, VIBRO_MIN_HZ), VIBRO_MAX_HZ)
        self.freq_hz = c
        if c != v:
            return c, f"outside {VIBRO_MIN_HZ:g}..{VIBRO_MAX_HZ:g} Hz: clamped to {c:g} Hz"
        return c, None

    def set_duty(self, value):
        v = int(value)
        c = min(max(v, 1), 100)
        self.duty_pct = c
        return c, (None if c == v else f"outside 1..100 %: clamped to {c} %")


class MotorOutput:
    """What the vibromotor pin does: the vibro drive while vibro.freq > 0, else the sound task's output.
    ``show`` returns an edge when (on, frequency) changes, else None."""

    def __init__(self, drone: str):
        self.drone = drone
        self.on = False
        self.freq_hz = 0.0
        self.duty = 0.5
        self.since_s = None

    def show(self, t, on, freq_hz, duty, requested, effect, source):
        freq_hz = freq_hz if on else 0.0
        self.duty = duty
        if on == self.on and freq_hz == self.freq_hz:
            return None
        if self.since_s is not None and t < self.since_s:
            # A sound tick rendered late by the physics thread after a vibro write the I/O thread already
            # showed: the pin changes now, not in the past (edges stay in time order).
            t = self.since_s
        self.on, self.freq_hz, self.since_s = on, freq_hz, t
        return VibrationEdge(self.drone, t, on, freq_hz, requested, effect, source, duty)

    def level(self, t: float) -> bool:
        """Instantaneous square-wave output at time t (True = motor driven)."""
        if not self.on or self.since_s is None or self.freq_hz <= 0:
            return False
        return ((t - self.since_s) * self.freq_hz) % 1.0 < self.duty
