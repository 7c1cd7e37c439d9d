"""The ERM vibromotor model (dandelion.sim.vibromotor) against its closed form, and its config."""
import math
import os

import pytest

from dandelion.config import ConfigError
from dandelion.sim.vibromotor import (DriveSignal, ErmMotor, MotorType, load_vibromotors, parse_vibromotors,
                                      square_wave_response)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
M = MotorType("t", "test part", rated_voltage_v=3.0, max_voltage_v=4.5, rated_speed_rpm=12000,
              rated_amplitude_g=1.0, rise_time_s=0.1, stop_time_s=0.2)


def test_shipped_config_loads_with_datasheet_figures():
    c = load_vibromotors(os.path.join(ROOT, "config", "vibromotors.yaml"))
    m = c.motor()
    assert m.name == "pmd_305_000" and "305-000" in m.part
    assert (m.rated_voltage_v, m.max_voltage_v, m.rated_amplitude_g, m.rise_time_s) == (1.3, 1.7, 0.4, 0.18)
    assert c.felt_threshold == 0.5


def test_step_response_is_the_exponential_at_any_step():
    for steps in (1, 7, 100):
        m = ErmMotor(M)
        for i in range(1, steps + 1):
            m.advance(0.05 * i / steps, 1.0)
        assert m.speed == pytest.approx(1 - math.exp(-0.05 / M.tau_drive_s), rel=1e-12)


def test_rise_and_stop_times_are_the_datasheet_points():
    m = ErmMotor(M)
    m.advance(M.rise_time_s, 1.0)
    assert m.speed == pytest.approx(0.9)
    m = ErmMotor(M)
    m.set_speed(1.0)
    m.advance(M.stop_time_s, None)
    assert m.speed == pytest.approx(0.1)


def test_felt_onset_and_offset_at_the_closed_form_crossing():
    m = ErmMotor(M, threshold=0.5)
    edges = m.advance(1.0, 1.0)
    assert len(edges) == 1 and edges[0].on
    assert edges[0].time_s == pytest.approx(M.tau_drive_s * math.log(2))
    assert edges[0].time_s == pytest.approx(M.rise_time_to(0.5))
    edges = m.advance(2.0, None)
    assert len(edges) == 1 and not edges[0].on
    assert edges[0].time_s == pytest.approx(1.0 + M.tau_coast_s * math.log(m_speed_at_1(M) / 0.5))


def m_speed_at_1(mt):
    return 1 - math.exp(-1.0 / mt.tau_drive_s)


def test_threshold_is_configurable():
    m = ErmMotor(M, threshold=0.8)
    (e,) = m.advance(1.0, 1.0)
    assert e.time_s == pytest.approx(M.tau_drive_s * math.log(1 / 0.2))


def test_overdrive_reaches_the_threshold_sooner_by_the_closed_form():
    u = M.overdrive_ratio
    assert u == 1.5
    m = ErmMotor(M)
    (e,) = m.advance(1.0, u)
    assert e.time_s == pytest.approx(M.tau_drive_s * math.log(u / (u - 0.5)))
    assert e.time_s < M.rise_time_to(0.5)
    # The kick that lands on rated speed: u + (0 - u) e^(-t/tau) = 1.
    t = M.overdrive_time_to_rated()
    m = ErmMotor(M)
    m.advance(t, u)
    assert m.speed == pytest.approx(1.0)


def test_braking_stops_sooner_than_coasting_and_too_long_spins_backwards():
    m = ErmMotor(M)
    m.set_speed(1.0)
    (off,) = m.advance(M.tau_drive_s, -1.0)
    assert not off.on
    assert off.time_s == pytest.approx(M.tau_drive_s * math.log(2 / 1.5))
    assert off.time_s < M.coast_time_to(0.5)
    # Held for a second, the bridge drives the motor up to rated speed backwards: felt again.
    m = ErmMotor(M)
    m.set_speed(1.0)
    edges = m.advance(1.0, -1.0)
    assert [e.on for e in edges] == [False, True]
    assert edges[1].time_s == pytest.approx(M.tau_drive_s * math.log(2 / 0.5))
    assert m.speed == pytest.approx(-1 + 2 * math.exp(-1.0 / M.tau_drive_s))


def test_drive_signal_square_wave_kick_and_brake():
    d = DriveSignal()
    d.set(1.0, True, 10.0, 0.5, kick_s=0.02, kick_u=1.5)
    assert d.level(1.01) == 1.5                    # kick
    assert d.level(1.03) == 1.0 and d.level(1.07) is None and d.level(1.12) == 1.0
    assert d.next_change(1.0) == pytest.approx(1.02)
    assert d.next_change(1.03) == pytest.approx(1.05)
    assert d.next_change(1.06) == pytest.approx(1.10)
    d.set(2.0, False, 0.0, 0.5, brake_s=0.03, brake_u=1.0)
    assert d.level(2.01) == -1.0 and d.level(2.04) is None
    assert d.next_change(2.0) == pytest.approx(2.03)


def test_square_wave_through_run_matches_piecewise_closed_form():
    """Two periods of 5 Hz, 50 %: on 0.1 s, off 0.1 s; the speed after each phase by hand."""
    m = ErmMotor(M)
    d = DriveSignal()
    d.set(0.0, True, 5.0, 0.5)
    m.run(0.4, d)
    s = 0.0
    for _ in range(2):
        s = 1 + (s - 1) * math.exp(-0.1 / M.tau_drive_s)
        s = s * math.exp(-0.1 / M.tau_coast_s)
    assert m.speed == pytest.approx(s, rel=1e-9)


def test_100hz_switching_never_stops_the_motor():
    r = square_wave_response(M, 100.0, 0.5)
    tau_d, tau_c = M.tau_drive_s, M.tau_coast_s
    # Averaged over a period the motor sits at tau_c / (tau_d + tau_c) of rated; the ripple is a few %.
    assert r["mean"] == pytest.approx(tau_c / (tau_d + tau_c), abs=0.01)
    assert r["max"] - r["min"] < 0.05
    slow = square_wave_response(M, 3.3, 0.5)
    assert slow["min"] < 0.25 and slow["max"] > 0.85     # 3.3 Hz: distinct pulses


@pytest.mark.parametrize("patch,key", [
    ({"types": {}}, "types"),
    ({"types": {"a": {"part": "x"}}}, "types.a.rated_voltage_v"),
    ({"default": "zz"}, "default"),
    ({"felt_threshold": 1.5}, "felt_threshold"),
    ({"felt_threshold": 0}, "felt_threshold"),
    ({"typos": 1}, "typos"),
    ({"types": {"a": dict(part="x", rated_voltage_v=3, max_voltage_v=2, rated_speed_rpm=1, rated_amplitude_g=1,
                          rise_time_s=0.1, stop_time_s=0.1)}, "default": "a"}, "types.a.max_voltage_v"),
    ({"types": {"a": dict(part="x", rated_voltage_v=3, max_voltage_v=3, rated_speed_rpm=1, rated_amplitude_g=1,
                          rise_time_s=-0.1, stop_time_s=0.1)}, "default": "a"}, "types.a.rise_time_s"),
])
def test_config_errors_name_the_key(patch, key):
    base = {"default": "a", "types": {"a": dict(part="x", rated_voltage_v=3, max_voltage_v=3, rated_speed_rpm=1,
                                                rated_amplitude_g=1, rise_time_s=0.1, stop_time_s=0.1)}}
    base.update(patch)
    with pytest.raises(ConfigError) as ei:
        parse_vibromotors(base, "v.yaml")
    assert ei.value.key == key and "v.yaml" in str(ei.value)


def test_bad_threshold_refused():
    with pytest.raises(ValueError, match="threshold"):
        ErmMotor(M, threshold=0.0)


@pytest.mark.parametrize("duty", [0.5, 0.8])
def test_kilohertz_tone_jumps_whole_periods_exactly(duty):
    """A 4 kHz tone (the stock deck's carrier) is jumped period by period in closed form; speed and felt onset
    equal a phase-by-phase integration."""
    f, T_end = 4000.0, 0.3
    m = ErmMotor(M)
    d = DriveSignal()
    d.set(0.0, True, f, duty)
    edges = m.run(T_end, d)
    ref = ErmMotor(M)
    ref_edges = []
    for k in range(int(T_end * f)):
        ref_edges += ref.advance((k + duty) / f, 1.0)
        ref_edges += ref.advance((k + 1) / f, None)
    assert m.speed == pytest.approx(ref.speed, rel=1e-9)
    assert [e.on for e in edges] == [e.on for e in ref_edges]
    for a, b in zip(edges, ref_edges):
        assert a.time_s == pytest.approx(b.time_s, abs=1e-9)
    if duty == 0.5:
        # Half the drive on average: from rest the motor tends to tau_c/(tau_c + tau_d) only
        assert m.speed == pytest.approx(M.tau_coast_s / (M.tau_drive_s + M.tau_coast_s), abs=0.01)
    else:
        assert edges and edges[0].on
