"""Pure driver pieces with injected time: the link watchdog, battery/supervisor state, the gate plan,
the scheduler heap."""
import math

import pytest

from dandelion.drivers.base import BatteryState, HealthEventKind, LinkState
from dandelion.drivers.health import HealthMonitor
from dandelion.drivers.scheduler import GatePlan, Scheduler


def mon(**kw):
    m = HealthMonitor(link_timeout_s=kw.get("timeout", 0.5), battery_low_v=3.4, battery_critical_v=3.1,
                      confirm_samples=kw.get("confirm", 3))
    m.link_up(0.0)
    return m


def test_watchdog_declares_dead_after_timeout_and_restores():
    m = mon()
    assert m.check(0.4) == [] and m.link_state is LinkState.UP
    m.packet(0.45)
    assert m.check(0.9) == []  # 0.45 s since the last packet
    (kind, msg), = m.check(0.96)
    assert kind is HealthEventKind.LINK_DEAD and "0.51 s" in msg and m.link_state is LinkState.DEAD
    assert m.check(2.0) == []  # reported once
    (kind, _), = m.packet(2.1)
    assert kind is HealthEventKind.LINK_RESTORED and m.link_state is LinkState.UP


def test_connection_lost_is_final_and_reported_once():
    m = mon()
    (kind, msg), = m.lost("UdpDriver: Could not send\nException: refused")
    assert kind is HealthEventKind.LINK_LOST and msg == "UdpDriver: Could not send"
    assert m.lost("again") == [] and m.check(10.0) == [] and m.link_state is LinkState.LOST


def test_battery_needs_consecutive_samples_and_only_escalates():
    m = mon()
    assert m.battery(3.35, 0, 0.0) == [] and m.battery(3.35, 0, 0.1) == []
    assert m.battery(3.9, 0, 0.2) == []              # one good sample resets the count (a load dip)
    assert m.battery(3.35, 0, 0.3) == [] and m.battery(3.35, 0, 0.4) == []
    (kind, msg), = m.battery(3.35, 0, 0.5)
    assert kind is HealthEventKind.BATTERY_LOW and "3.35 V" in msg and m.battery_state is BatteryState.LOW
    assert m.battery(4.1, 0, 0.6) == [] and m.battery_state is BatteryState.LOW
    for t in (0.7, 0.8):
        assert m.battery(3.0, 0, t) == []
    (kind, _), = m.battery(3.0, 0, 0.9)
    assert kind is HealthEventKind.BATTERY_CRITICAL and m.battery_state is BatteryState.CRITICAL
    assert m.battery(3.0, 0, 1.0) == []


def test_pm_state_shutdown_is_critical_even_with_good_voltage():
    m = mon(confirm=1)
    (kind, _), = m.battery(3.7, 4, 0.0)
    assert kind is HealthEventKind.BATTERY_CRITICAL


def test_supervisor_bits_appearing():
    m = mon()
    assert m.supervisor(1 << 4, 0.0) == []           # flying is not a problem
    (kind, msg), = m.supervisor((1 << 4) | (1 << 7), 0.1)
    assert kind is HealthEventKind.SUPERVISOR and "crashed" in msg
    assert m.supervisor((1 << 4) | (1 << 7), 0.2) == []


def test_gate_plan_edges_half_period_and_closing_off():
    plan = GatePlan(10.0, 3.3, duration_s=1.0)
    edges = list(plan.edges())
    half = 0.5 / 3.3
    # on at 0, off at T/2, on at T, off at 1.5T, on at 2T (0.606 s), off at 2.5T (0.758 s), on at 3T (0.909 s),
    # then the closing off at the duration's end (1.0 s).
    assert [on for _, on in edges] == [True, False] * 4
    for k, (t, on) in enumerate(edges[:-1]):
        assert t == pytest.approx(10.0 + k * half)
    assert edges[-1] == (pytest.approx(11.0), False)
    endless = GatePlan(0.0, 2.0)
    assert endless.edge(1000) == (pytest.approx(250.0), True)
    with pytest.raises(ValueError):
        GatePlan(0.0, float("nan"))
    exact = list(GatePlan(0.0, 2.0, duration_s=1.0).edges())  # ends on a natural off edge
    assert [on for _, on in exact] == [True, False, True, False] and exact[-1][0] == pytest.approx(0.75)


def test_scheduler_orders_and_cancels():
    s = Scheduler()
    out = []
    s.call_at(2.0, out.append, "b")
    j = s.call_at(1.0, out.append, "x")
    s.call_at(0.5, out.append, "a")
    j.cancel()
    assert s.next_time() == 0.5 and len(s) == 2
    for job in s.pop_due(1.5):
        job.fn(*job.args)
    assert out == ["a"]
    for job in s.pop_due(2.0):
        job.fn(*job.args)
    assert out == ["a", "b"] and s.next_time() is None


def test_decompress_quaternion_inverts_cflibs_compression():
    from cflib.utils.encoding import compress_quaternion
    from dandelion.compressed_quaternion import decompress_quaternion
    for q in [(0.0, 0.0, 0.0, 1.0), (0.1, -0.2, 0.3, math.sqrt(1 - 0.14)), (0.5, 0.5, -0.5, 0.5)]:
        back = decompress_quaternion(compress_quaternion(q))
        dot = abs(sum(a * b for a, b in zip(q, back)))  # q and -q are the same rotation
        assert dot == pytest.approx(1.0, abs=2e-3)


def test_link_state_groups_take_members_and_the_values_messages_carry():
    from dandelion.drivers.base import LINK_DOWN, LINK_OPEN, LinkState
    assert LinkState.LOST in LINK_DOWN and "lost" in LINK_DOWN and "failed" in LINK_DOWN
    assert "up" not in LINK_DOWN and "connecting" not in LINK_DOWN
    assert "dead" in LINK_OPEN and LinkState.UP in LINK_OPEN and "lost" not in LINK_OPEN
