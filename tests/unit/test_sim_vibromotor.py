"""The vibromotor inside the software Crazyflie (stepped time): its speed follows the motor pin, felt onsets and
offsets at the closed-form times, the modified firmware's vibro.kick / vibro.brake, the stock firmware without."""
import math

import pytest

from dandelion.sim import testing as T
from dandelion.sim.server import SimServer
from dandelion.sim.vibromotor import MotorType

M = MotorType("t", "test part", rated_voltage_v=3.0, max_voltage_v=4.5, rated_speed_rpm=12000,
              rated_amplitude_g=1.0, rise_time_s=0.1, stop_time_s=0.2)


def new(firmware="dandelion", **kw):
    return SimServer(ids=[1, 2], base_port=0, firmware=firmware, motor_type=M, **kw)


def write(s, drone, name, value):
    return s.inject(drone, T.param_write(s.param_toc, name, value))


def pulse(s, on_s, off_s, freq_hz=50.0):
    """vibro.freq on for on_s, then off for off_s (stepped); returns (t_on, t_off)."""
    t_on = s.now()
    write(s, 1, "vibro.freq", freq_hz)
    s.step(on_s)
    t_off = s.now()
    write(s, 1, "vibro.freq", 0.0)
    s.step(off_s)
    return t_on, t_off


def test_no_motor_model_no_felt_edges():
    s = SimServer(ids=[1], base_port=0, firmware="dandelion")
    write(s, 1, "vibro.freq", 100.0)
    s.step(0.5)
    assert s.felt_edges() == [] and s.speed(1) == 0.0


def test_felt_onset_and_offset_of_a_continuous_drive_at_the_closed_form():
    s = new()
    speeds = []
    s.add_speed_listener(lambda t, sp: speeds.append((t, sp)))
    s.step(0.013)
    write(s, 1, "vibro.duty", 100)                 # continuous drive: one step up
    t_on, t_off = pulse(s, 0.5, 0.5)
    on, off = s.felt_edges(1)
    assert on.on and on.time_s == pytest.approx(t_on + M.rise_time_to(0.5), abs=1e-9)
    s_end = 1 - math.exp(-(t_off - t_on) / M.tau_drive_s)
    assert not off.on and off.time_s == pytest.approx(t_off + M.coast_time_to(0.5, s_end), abs=1e-9)
    assert s.felt_edges(2) == []
    # One speed sample per drone per physics tick (500 Hz), the closed form at each.
    assert len(speeds) == pytest.approx(1.013 * 500, abs=2)
    t, sp = next((t, sp) for t, sp in speeds if t > t_on + 0.1)
    assert sp[0] == pytest.approx(1 - math.exp(-(t - t_on) / M.tau_drive_s), rel=1e-9) and sp[1] == 0.0


def test_kick_and_brake_params_shape_the_drive():
    s = new()
    write(s, 1, "vibro.duty", 100)
    write(s, 1, "vibro.kick", 40)
    write(s, 1, "vibro.brake", 30)
    assert s.param(1, "vibro.kick") == 40 and s.param(1, "vibro.brake") == 30
    t_on, t_off = pulse(s, 1.0, 1.0)
    on, off = s.felt_edges(1)
    u = M.overdrive_ratio
    assert on.time_s - t_on == pytest.approx(M.rise_time_to(0.5, u), abs=1e-9)   # within the 40 ms kick
    assert on.time_s - t_on < M.rise_time_to(0.5)
    assert off.time_s - t_off == pytest.approx(M.brake_time_to(0.5, 1.0, s0=1.0), abs=1e-6)
    assert off.time_s - t_off < M.coast_time_to(0.5)
    assert s.speed(1) == 0.0                         # braked 30 ms, then coasted to rest


def test_kick_and_brake_clamped_with_a_warning(caplog):
    s = new()
    write(s, 1, "vibro.kick", 5000)
    assert s.param(1, "vibro.kick") == 1000 and "clamped" in caplog.text


def test_stock_firmware_has_no_kick_params_and_its_tone_drives_the_motor():
    s = new(firmware="stock")
    assert "vibro.kick" not in s.param_toc.index
    write(s, 1, "sound.freq", 100)
    write(s, 1, "sound.effect", 12)
    s.step(1.0)
    on = s.felt_edges(1)[0]       # then a few more while the 100 Hz ripple straddles the threshold
    # 100 Hz at 50 %: the motor climbs to tau_c / (tau_d + tau_c) of rated, slower than a continuous drive.
    assert on.on and on.time_s > M.rise_time_to(0.5)
    assert s.speed(1) == pytest.approx(M.tau_coast_s / (M.tau_drive_s + M.tau_coast_s), abs=0.03)


def test_felt_onsets_follow_the_command_order_across_drones():
    s = new()
    write(s, 2, "vibro.freq", 8.0)
    s.step(0.1)
    write(s, 1, "vibro.freq", 8.0)
    s.step(0.5)
    firsts = {d: min(e.time_s for e in s.felt_edges(d) if e.on) for d in ("cf1", "cf2")}
    assert firsts["cf2"] + 0.1 == pytest.approx(firsts["cf1"], abs=1e-6)
