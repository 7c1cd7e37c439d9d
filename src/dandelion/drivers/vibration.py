"""One drone's vibromotor (docs/driver.md "Vibration"): which interface the firmware offers, and switching it.

- modified (dandelion) firmware, found by its ``vibro.freq`` param: every frequency is one param write;
- stock firmware, Bitcraze's buzzer deck: the firmware's tone (``sound.effect`` 12 + ``sound.freq``) from
  ``vibration_min_firmware_hz``, below that a host-side gate switching the effect on and off (GatePlan) from
  the scheduler thread at absolute times;
- none: neither param, no vibration.

Param writes go through the ``write`` function given (fire-and-forget, True when queued); nothing here
talks to cflib directly, so the logic runs against a fake link and a stepped clock in the unit tests.
"""
import enum
import math
import threading
from collections import deque
from typing import Callable

from dandelion.drivers.base import HealthEventKind
from dandelion.drivers.config import DriverSettings
from dandelion.drivers.scheduler import GatePlan

VIBRO_FREQ_PARAM = "vibro.freq"     # the dandelion firmware's vibromotor frequency (float32 Hz, 0 = off)
VIBRO_KICK_PARAM = "vibro.kick"     # its overdrive at onset (uint16 ms, 0 = off)
VIBRO_BRAKE_PARAM = "vibro.brake"   # its reverse-drive brake at offset (uint16 ms, 0 = off)
SOUND_EFFECT_PARAM = "sound.effect"
SOUND_FREQ_PARAM = "sound.freq"


class _Text(str, enum.Enum):
    """A str enum that prints as its value (in f-strings and logs, on every Python version)."""

    def __str__(self):
        return self.value

    def __format__(self, spec):
        return format(self.value, spec)


class VibrationActuator(_Text):
    """The vibromotor interface picked at connect (DroneHealth.vibration_actuator)."""
    UNKNOWN = ""            # not connected yet
    MODIFIED = "modified"   # vibro.freq
    STOCK = "stock"         # the buzzer deck's sound.effect / sound.freq
    NONE = "none"


class VibrationMode(_Text):
    """What set_vibration did, and what the motor is doing (DroneHealth.vibration_mode)."""
    OFF = "off"
    MODIFIED = "modified"         # one vibro.freq write
    FIRMWARE = "firmware"         # the buzzer deck's tone at the frequency
    GATED = "gated"               # host-side gate of a carrier tone
    UNAVAILABLE = "unavailable"   # no link, or no interface
    REFUSED = "refused"           # bad command (returned only; the motor's mode is unchanged)


class Vibromotor:
    """The vibromotor of one drone. Thread-safe; ``command`` never raises on bad input (it returns REFUSED
    and emits command_failed). ``sent`` records (t_s, on, freq_hz) of every edge written, for tests/bench."""

    def __init__(self, settings: DriverSettings, scheduler, clock: Callable[[], float],
                 write: Callable[[str, object], bool], emit: Callable[[HealthEventKind, str], None]):
        self.settings, self.sched, self.clock, self._write, self._emit = settings, scheduler, clock, write, emit
        self._lock = threading.RLock()
        self.actuator = VibrationActuator.UNKNOWN
        self.mode = VibrationMode.OFF
        self.freq_hz = 0.0
        self._gen = 0           # the gate's generation: a new command cancels the old gate's jobs
        self._jobs = []
        self.sent = deque(maxlen=10000)

    # ---- connect -------------------------------------------------------------------------------------
    def pick(self, has_param: Callable[[str], bool]) -> str:
        """modified | stock | none from the param TOC and settings.vibration_actuator; returns the reason."""
        want = self.settings.vibration_actuator
        has_vibro = has_param(VIBRO_FREQ_PARAM)
        has_sound = has_param(SOUND_EFFECT_PARAM) and has_param(SOUND_FREQ_PARAM)
        if has_vibro and want in ("auto", "modified"):
            self.actuator = VibrationActuator.MODIFIED
            return f"modified firmware ({VIBRO_FREQ_PARAM} in the param TOC): every frequency set directly"
        if want == "modified":
            self.actuator = VibrationActuator.NONE
            self._emit(HealthEventKind.COMMAND_FAILED, f"vibration_actuator=modified but {VIBRO_FREQ_PARAM} is not in "
                                                       f"the param TOC (stock firmware?): no vibration")
            return "none (modified firmware required, not found)"
        self.actuator = VibrationActuator.STOCK if has_sound else VibrationActuator.NONE
        if not has_sound:
            return "none (neither vibro.freq nor sound.effect/sound.freq in the param TOC)"
        forced = " (forced by vibration_actuator=stock)" if has_vibro else ""
        return (f"stock buzzer deck{forced}: sound.effect {self.settings.vibration_effect} from "
                f"{self.settings.vibration_min_firmware_hz:g} Hz, host gating below")

    def shaping(self):
        """The modified firmware's onset overdrive and offset brake to write, confirmed, at connect:
        [(param, ms)]; empty on the stock firmware, which cannot shape the drive."""
        if self.actuator is not VibrationActuator.MODIFIED:
            return []
        s = self.settings
        return [(VIBRO_KICK_PARAM, int(s.vibration_kick_ms)), (VIBRO_BRAKE_PARAM, int(s.vibration_brake_ms))]

    # ---- commands ------------------------------------------------------------------------------------
    def command(self, on: bool, freq_hz: float = 0.0, duration_s: float = 0.0) -> VibrationMode:
        """Switch the motor by the interface picked at connect: modified firmware: vibro.freq = freq_hz
        (vibration_modified_min_hz..max_hz), one write; stock: firmware tone at freq_hz >=
        vibration_min_firmware_hz, below that a host-side gate at freq_hz, 50 % duty. duration_s > 0: off
        after it (0: until the next command). The caller checks that the link is usable."""
        s = self.settings
        if self.actuator not in (VibrationActuator.MODIFIED, VibrationActuator.STOCK):
            self.mode = VibrationMode.UNAVAILABLE
            self._emit(HealthEventKind.COMMAND_FAILED, "vibration: no vibromotor interface (vibro.freq or "
                                                       "sound.effect/sound.freq) in the param TOC")
            return VibrationMode.UNAVAILABLE
        try:
            freq_hz, duration_s = float(freq_hz), float(duration_s)
        except (TypeError, ValueError):
            return VibrationMode.REFUSED
        if not (math.isfinite(freq_hz) and math.isfinite(duration_s)) or duration_s < 0 or (on and freq_hz <= 0):
            self._emit(HealthEventKind.COMMAND_FAILED,
                       f"vibration refused: freq {freq_hz!r} Hz, duration {duration_s!r} s")
            return VibrationMode.REFUSED
        now = self.clock()
        with self._lock:
            self.cancel()
            gen = self._gen
            if not on:
                self._edge(gen, False, 0.0)
                self.mode = VibrationMode.OFF
                return VibrationMode.OFF
            if self.actuator is VibrationActuator.MODIFIED:
                lo, hi = s.vibration_modified_min_hz, s.vibration_modified_max_hz
                if not lo <= freq_hz <= hi:
                    self._emit(HealthEventKind.COMMAND_FAILED, f"vibration refused: {freq_hz:g} Hz outside the "
                                                               f"modified firmware's {lo:g}..{hi:g} Hz")
                    return VibrationMode.REFUSED
                self.mode = VibrationMode.MODIFIED
                self._on_for(gen, now, freq_hz, duration_s)
                return VibrationMode.MODIFIED
            if freq_hz >= s.vibration_min_firmware_hz:
                if freq_hz > 65535:
                    return VibrationMode.REFUSED
                self._write(SOUND_FREQ_PARAM, int(round(freq_hz)))
                self._on_for(gen, now, freq_hz, duration_s)
                self.mode = VibrationMode.FIRMWARE
                return VibrationMode.FIRMWARE
            self._write(SOUND_FREQ_PARAM, int(s.vibration_gate_carrier_hz))
            self.mode = VibrationMode.GATED
            self.freq_hz = freq_hz
            self._schedule_gate(gen, GatePlan(now, freq_hz, duration_s), 0)
            return VibrationMode.GATED

    def cancel(self):
        """Cancel a running gate or pending off edge (the motor stays as it is)."""
        with self._lock:
            self._gen += 1
            for j in self._jobs:
                j.cancel()
            self._jobs = []

    @property
    def running(self) -> bool:
        return self.mode not in (VibrationMode.OFF, VibrationMode.UNAVAILABLE)

    def stop_later(self):
        """Emergency stop: cancel, and switch the motor off from the scheduler thread (never from the
        caller's, which may be cflib's)."""
        with self._lock:
            self.cancel()
            if self.running:
                self.sched.call_later(0.0, self.write_motor, False)
                self.mode = VibrationMode.OFF

    def write_motor(self, on: bool, freq_hz: float = 0.0) -> bool:
        """One fire-and-forget param write that switches the motor: vibro.freq (modified firmware, 0 = off)
        or sound.effect (stock; the frequency is sound.freq, written before)."""
        if self.actuator is VibrationActuator.MODIFIED:
            return self._write(VIBRO_FREQ_PARAM, float(freq_hz) if on else 0.0)
        if self.actuator is VibrationActuator.STOCK:
            return self._write(SOUND_EFFECT_PARAM, self.settings.vibration_effect if on else 0)
        return False

    # ---- internals -----------------------------------------------------------------------------------
    def _on_for(self, gen, now, freq_hz, duration_s):
        self._edge(gen, True, freq_hz)
        if duration_s > 0:
            self._jobs.append(self.sched.call_at(now + duration_s, self._edge, gen, False, 0.0))

    def _schedule_gate(self, gen, plan: GatePlan, k: int):
        e = plan.edge(k)
        if e is None:
            return
        t, on = e

        def fire():
            with self._lock:
                if gen != self._gen:
                    return
                self._edge(gen, on, plan.freq_hz if on else 0.0)
                self._schedule_gate(gen, plan, k + 1)
                if not on and plan.edge(k + 1) is None:
                    self.mode = VibrationMode.OFF
        # Schedule only the next edge: a later command cancels by generation; times stay t0 + k/2f (no drift).
        self._jobs = [j for j in self._jobs if not j.cancelled][-4:]
        self._jobs.append(self.sched.call_at(t, fire))

    def _edge(self, gen, on: bool, freq_hz: float):
        with self._lock:
            if gen != self._gen:
                return
            t = self.clock()  # before the write: cflib's param thread may send it before this thread resumes
            if self.write_motor(on, freq_hz):
                self.sent.append((t, on, freq_hz))
            self.freq_hz = freq_hz if on else 0.0
            if not on and self.mode in (VibrationMode.FIRMWARE, VibrationMode.MODIFIED):
                self.mode = VibrationMode.OFF
