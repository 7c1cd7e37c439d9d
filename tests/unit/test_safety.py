"""The safety filter: every setpoint passes it (geofence, separation, speed/accel limits, NaN rejection)."""
import numpy as np
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from dandelion.core.params import SafetyParams
from dandelion.core.safety import SafetyFilter
from dandelion.core.setpoint import SetpointMode, Setpoints

P = SafetyParams()
HAND = np.array([0.0, 0.0, 1.0])


def sp(pos, vel=None, acc=None):
    return Setpoints(np.array(pos, float), vel, acc, mode=SetpointMode.FULL_STATE)


def test_clean_setpoints_pass_unchanged():
    f = SafetyFilter(P)
    pos = [[0.1, 0.3, 1.3], [0.2, 0.0, 1.3], [0.1, -0.3, 1.3]]
    out, msgs = f.apply(sp(pos, vel=[[0.2, 0, 0]] * 3), np.array(pos), HAND, 0.01)
    assert msgs == [] and np.allclose(out.position, pos) and np.allclose(out.velocity[:, 0], 0.2)


def test_nan_holds_the_last_good_setpoint_and_says_why():
    f = SafetyFilter(P)
    pos = np.array([[0.5, 0.5, 1.3], [-0.5, 0.5, 1.3]])
    f.apply(sp(pos), pos, HAND, 0.01)
    out, msgs = f.apply(sp([[np.nan, 0, 1], [-0.5, 0.5, 1.3]], vel=[[0, np.inf, 0], [0, 0, 0]]), pos, HAND, 0.01)
    assert np.allclose(out.position[0], pos[0]) and np.allclose(out.velocity[0], 0)
    assert any("drone 1" in m and "non-finite position" in m and "last good" in m for m in msgs)


def test_nan_without_history_holds_the_current_position():
    f = SafetyFilter(P)
    out, msgs = f.apply(sp([[np.nan, np.nan, np.nan]]), [[0.3, 0.4, 1.0]], HAND, 0.01)
    assert np.allclose(out.position, [[0.3, 0.4, 1.0]]) and "current position" in msgs[0]
    f2 = SafetyFilter(P)
    out, msgs = f2.apply(sp([[np.nan, 0, 0]]), [[np.nan, 0, 0]], None, None)
    assert np.all(np.isfinite(out.position)) and any("geofence centre" in m for m in msgs)


def test_geofence_clips_and_stops_outward_velocity():
    f = SafetyFilter(P)
    out, msgs = f.apply(sp([[5.0, 0.0, 1.0]], vel=[[0.5, 0.2, 0]]), [[1.9, 0, 1]], HAND, None)
    assert out.position[0, 0] == P.geofence_max_m[0] and out.velocity[0, 0] == 0 and out.velocity[0, 1] == 0.2
    assert any("geofence" in m for m in msgs)


def test_speed_limit_on_setpoint_jumps_and_velocity():
    f = SafetyFilter(P)
    f.apply(sp([[0.0, 0.5, 1.0]]), None, HAND, 0.01)
    out, msgs = f.apply(sp([[1.0, 0.5, 1.0]], vel=[[3.0, 0, 0]]), None, HAND, 0.01)
    assert np.isclose(out.position[0, 0], P.v_max_m_s * 0.01)
    assert np.linalg.norm(out.velocity[0]) <= P.v_max_m_s + 1e-12
    assert any("jump" in m for m in msgs) and any("capped" in m for m in msgs)


def test_acceleration_limit():
    f = SafetyFilter(P)
    f.apply(sp([[0.0, 0.5, 1.0]], vel=[[0, 0, 0]]), None, HAND, 0.01)
    out, msgs = f.apply(sp([[0.0, 0.5, 1.0]], vel=[[0.9, 0, 0]], acc=[[20, 0, 0]]), None, HAND, 0.01)
    assert np.isclose(out.velocity[0, 0], P.a_max_m_s2 * 0.01)
    assert np.isclose(np.linalg.norm(out.acceleration[0]), P.a_max_m_s2)
    assert sum("m/s²" in m for m in msgs) == 2


def test_separation_from_hand_and_between_drones():
    f = SafetyFilter(P)
    out, msgs = f.apply(sp([[0.0, 0.0, 1.05], [1.0, 1.0, 1.0], [1.0, 1.05, 1.0]]), None, HAND, None)
    assert np.isclose(np.linalg.norm(out.position[0] - HAND), P.min_hand_separation_m)
    assert np.linalg.norm(out.position[1] - out.position[2]) >= P.min_drone_separation_m - 1e-9
    assert any("from the hand" in m for m in msgs) and any("drones 2 and 3" in m for m in msgs)


def test_a_setpoint_held_off_the_hand_carries_no_feed_forward_into_it():
    """Found by the fault campaign: the approach's setpoint was held on the keep-out sphere (0.20 m) while its
    velocity feed-forward still pointed at the hand, and the drone flew on along it to 0.144 m. A pushed row
    keeps only the part of its feed-forward that does not point in; a row outside the sphere is untouched."""
    f = SafetyFilter(P)
    inward = [[0.0, 0.1, -0.3], [0.0, 0.0, -0.3]]             # toward the hand (below), and a little sideways
    out, _ = f.apply(sp([[0.0, 0.0, 1.15], [1.0, 1.0, 1.0]], vel=inward, acc=inward), None, HAND, None)
    assert np.isclose(np.linalg.norm(out.position[0] - HAND), P.min_hand_separation_m)
    u = (out.position[0] - HAND) / np.linalg.norm(out.position[0] - HAND)
    for ff in (out.velocity[0], out.acceleration[0]):
        assert abs(ff @ u) < 1e-12 and np.allclose(ff, [0.0, 0.1, 0.0])   # no inward part, the sideways kept
    assert np.allclose(out.velocity[1], inward[1]) and np.allclose(out.acceleration[1], inward[1])
    outward = [[0.0, 0.0, 0.3], [0.0, 0.0, 0.0]]
    out, _ = SafetyFilter(P).apply(sp([[0.0, 0.0, 1.15], [1.0, 1.0, 1.0]], vel=outward), None, HAND, None)
    assert np.allclose(out.velocity[0], outward[0])           # moving away from the hand: kept


def test_a_pair_pushed_apart_carries_no_feed_forward_into_each_other():
    """Found by the fault campaign (no fault involved, seed 1: 1046): four drones' approach crossed the inner
    two; their setpoints were held 0.15 m apart while each one's velocity feed-forward still pointed at the
    other, so the drones, lagging, met at 0.098 m. Each row of a pushed pair loses the part of its feed-forward
    that points at the other and keeps the rest; a pair moving apart is untouched."""
    common = np.array([0.2, 0.0, 0.1])
    closing = np.array([0.0, 0.3, 0.0])
    vel = [common - closing, common + closing, [0.0, 0.0, 0.0]]   # drone 1 at +y flies at drone 2, and back
    out, msgs = SafetyFilter(P).apply(sp([[1.0, 1.05, 1.0], [1.0, 0.95, 1.0], [-1.0, -1.0, 1.0]], vel=vel,
                                         acc=vel), None, HAND, None)
    assert any("drones 1 and 2" in m for m in msgs)
    u = out.position[0] - out.position[1]
    assert np.isclose(np.linalg.norm(u), P.min_drone_separation_m)
    u /= np.linalg.norm(u)
    for ff in (out.velocity, out.acceleration):
        assert abs((ff[0] - ff[1]) @ u) < 1e-12                 # nothing left that closes the pair
        assert np.allclose(ff[0], common) and np.allclose(ff[1], common)   # what points elsewhere is kept
        assert np.allclose(ff[2], 0.0)
    apart = [common + closing, common - closing, [0.0, 0.0, 0.0]]
    out, _ = SafetyFilter(P).apply(sp([[1.0, 1.05, 1.0], [1.0, 0.95, 1.0], [-1.0, -1.0, 1.0]], vel=apart), None,
                                   HAND, None)
    assert np.allclose(out.velocity, apart)                    # already opening: kept


def test_a_fixed_obstacle_row_stays_and_the_other_drone_takes_the_whole_push():
    """Found by the fault campaign: a drone out of the swarm (lost link, drifting) was not avoided. Its
    measured position is now a fixed row: the other drone's setpoint ends 2 min_drone_separation_m away."""
    f = SafetyFilter(P)
    fixed = np.array([True, False, False])
    out, msgs = f.apply(sp([[1.0, 1.0, 1.0], [1.0, 1.05, 1.0], [-1.0, -1.0, 1.0]]), None, HAND, None, fixed)
    assert np.allclose(out.position[0], [1.0, 1.0, 1.0])
    assert np.isclose(np.linalg.norm(out.position[1] - out.position[0]), 2.0 * P.min_drone_separation_m)
    assert np.allclose(out.position[2], [-1.0, -1.0, 1.0])
    assert any("drone 2: 0.050 m from drone 1 (out of the swarm)" in m for m in msgs)
    # Two fixed rows are left alone.
    out, _ = SafetyFilter(P).apply(sp([[1.0, 1.0, 1.0], [1.0, 1.05, 1.0]]), None, HAND, None, [True, True])
    assert np.allclose(out.position[1], [1.0, 1.05, 1.0])


def test_coincident_drones_are_separated():
    f = SafetyFilter(P)
    out, _ = f.apply(sp([[1.0, 1.0, 1.0]] * 3), None, HAND, None)
    d = np.linalg.norm(out.position[:, None] - out.position[None], axis=2) + np.eye(3)
    assert d.min() > 0.05


finite_or_not = st.one_of(st.floats(-1e6, 1e6), st.just(np.nan), st.just(np.inf), st.just(-np.inf))


@settings(max_examples=150, deadline=None)
@given(pos=arrays(float, (4, 3), elements=finite_or_not), vel=arrays(float, (4, 3), elements=finite_or_not),
       acc=arrays(float, (4, 3), elements=finite_or_not), drone=arrays(float, (4, 3), elements=finite_or_not),
       hand=arrays(float, (3,), elements=finite_or_not), dt=st.one_of(st.floats(1e-4, 1.0), st.just(np.nan)),
       prev=arrays(float, (4, 3), elements=st.floats(-3, 3)))
def test_property_never_nan_always_inside_geofence_within_limits(pos, vel, acc, drone, hand, dt, prev):
    f = SafetyFilter(P)
    f.apply(sp(prev), drone, hand, 0.01)
    out, msgs = f.apply(sp(pos, vel, acc), drone, hand, dt)
    assert isinstance(msgs, list) and all(isinstance(m, str) for m in msgs)
    for arr in (out.position, out.velocity, out.acceleration):
        assert np.all(np.isfinite(arr))
    assert np.all(out.position >= np.array(P.geofence_min_m) - 1e-12)
    assert np.all(out.position <= np.array(P.geofence_max_m) + 1e-12)
    assert np.all(np.linalg.norm(out.velocity, axis=1) <= P.v_max_m_s + 1e-9)
    assert np.all(np.linalg.norm(out.acceleration, axis=1) <= P.a_max_m_s2 + 1e-9)


def test_a_drone_trailing_a_receding_hand_is_braked_on_its_closing_speed_only():
    """A drone that follows a hand at the hand's own speed does not close on it: the braking takes off the
    speed at which the hand moves away, so following is left alone, and brakes the rest. A hand moving toward
    the drone does not loosen the bound (nor does an unknown hand velocity)."""
    f = SafetyFilter(P)
    dt = 0.01
    behind = HAND + [-0.36, 0.0, 0.0]                 # d to the keep-out 0.16 m (less the lead): allow < 0.4 m/s
    hand_v = np.array([0.64, 0.0, 0.0])               # the square's fastest segment, away from the drone

    def run(v_drone, hand_vel, reset=True):
        # The hand moves as hand_vel says (still when it is unknown), the setpoint at v_drone.
        g = SafetyFilter(P) if reset else f
        hv = np.zeros(3) if hand_vel is None else hand_vel
        raw = sp([behind], vel=[[v_drone, 0.0, 0.0]])
        g.apply(sp([behind - [v_drone * dt, 0, 0]], vel=[[v_drone, 0.0, 0.0]]), [behind], HAND - hv * dt, dt,
                hand_vel=hand_vel)
        out, msgs = g.apply(raw, [behind], HAND, dt, hand_vel=hand_vel)
        return out.velocity[0, 0], [m for m in msgs if "toward the hand" in m]

    v, msgs = run(0.64, hand_v)
    assert v == 0.64 and msgs == []                   # following the receding hand: untouched
    v, msgs = run(0.64, None)
    assert v < 0.4 and msgs                           # as if the hand stood still: braked
    v, msgs = run(0.64, -hand_v)
    assert v < 0.4 and msgs                           # the hand coming at it: braked, never loosened
    v, msgs = run(1.2, hand_v)
    assert 0.64 < v < 0.64 + 0.4 and msgs             # closing at 0.56 m/s on a receding hand: braked to
                                                      # the hand's speed plus the bound


def _trail_a_noisy_hand(hand_path, noise_m, seed=0, dt=0.01, hand_vel_known=True, built=True):
    """A drone's raw setpoint built as the follow controllers build it: the measured hand (true path plus
    mocap noise) plus its offset, with the hand's estimated velocity as feed-forward; 0.36 m behind the hand
    (0.12 m from the braking's keep-out, bound about 0.35 m/s). Returns the filter's braking interventions."""
    from dandelion.core.estimation import VelocityEstimator
    rng = np.random.default_rng(seed)
    f, est = SafetyFilter(P), VelocityEstimator(0.1)
    offset = np.array([-0.36, 0.0, 0.0])
    trims = []
    for k, true in enumerate(hand_path):
        hand = true + rng.normal(0.0, noise_m, 3)
        hv = est.update(k * dt, hand)
        out, msgs = f.apply(sp([hand + offset], vel=[hv]), [true + offset], hand, dt,
                            hand_vel=hv if hand_vel_known else None, hand_rows=[0 if built else -1])
        trims += [m for m in msgs if "toward" in m]
    return trims


def test_a_trailing_drone_at_a_hand_that_stops_at_a_corner_is_not_clipped():
    """The square's corner: the hand decelerates at 0.6 m/s² to a stop, waits, and leaves sideways. The
    setpoint is the measured hand plus the offset, so every step carries the hand's 1 mm mocap noise (about
    0.14 m/s in one 10 ms step): against the hand's smoothed velocity that read as closing on it at up to
    0.4 m/s and the braking clipped the step; measured against the hand's own step it is what it is, no
    closing at all. A row not said to be built on the hand, or without the hand's velocity (taken as
    still), is braked on the same stream as before."""
    dt, v0, a = 0.01, 0.64, 0.6
    t = np.arange(0.0, 4.0, dt)
    x = np.where(t < v0 / a, v0 * t - 0.5 * a * t ** 2, v0 ** 2 / (2 * a))        # brake to a stop
    y = np.where(t > 2.5, 0.5 * a * np.maximum(t - 2.5, 0.0) ** 2, 0.0)           # then off sideways
    path = HAND + np.stack([x, y, np.zeros_like(t)], axis=1)
    assert _trail_a_noisy_hand(path, 0.001) == []
    assert _trail_a_noisy_hand(path, 0.001, built=False)             # the rule itself still brakes
    assert _trail_a_noisy_hand(path, 0.001, hand_vel_known=False)


def test_a_drone_approaching_the_hand_is_braked_to_stop_outside_its_keep_out():
    """Found by the fault campaign (no fault involved): the approach's setpoint reached the hand's keep-out
    sphere with the drone flying at ~0.4 m/s; held there, the drone went on 0.05 m into it on its own
    momentum, and a drone that leads its decelerating setpoint had even less room. The speed toward the hand
    is now held to sqrt(2 a d), d the nearer of drone and setpoint to the sphere: in stepped time against the
    drone model at 25 Hz, a stream running into the hand at 0.4 m/s stops the drone outside it."""
    from dandelion.core.dynamics import DroneDynamics, DroneModelParams
    f = SafetyFilter(P)
    dt, r = 0.04, P.min_hand_separation_m
    dyn = DroneDynamics([HAND + [0.6, 0.0, 0.0]], DroneModelParams(jitter_m=0.0))
    dyn.motors_on[:] = True
    closest = np.inf
    for k in range(100):
        x = max(0.6 - 0.4 * k * dt, 0.05)          # the raw stream: at 0.4 m/s into the hand, then held inside
        raw = sp([HAND + [x, 0.0, 0.0]], vel=[[-0.4 if x > 0.05 else 0.0, 0.0, 0.0]])
        out, _ = f.apply(raw, dyn.position, HAND, dt)
        p, v, a = out.effective()
        dyn.step(dt, p, v, a)
        closest = min(closest, float(np.linalg.norm(dyn.position[0] - HAND)))
    assert closest > r, closest
    # and it got there: held where the braking leaves room for the drone's lead on a slowing setpoint
    assert abs(np.linalg.norm(dyn.position[0] - HAND) - (r + f.brake_lead_m)) < 0.01


def _held_drone_and_a_hand_coming(lead_s, speed_m_s=0.2, mode=SetpointMode.POSITION, built=False):
    """A drone held (a constant position setpoint, as HOLD streams) 0.30 m from a hand that comes straight at
    it at speed_m_s for 1.5 s, in stepped time at 25 Hz against the drone model; the filter is given the
    hand's velocity. Returns the drone's smallest true distance to the hand and the last hand notes."""
    from dataclasses import replace
    from dandelion.core.dynamics import DroneDynamics, DroneModelParams
    f = SafetyFilter(replace(P, hand_lead_s=lead_s))
    dt = 0.04
    held = HAND + [0.30, 0.0, 0.0]
    dyn = DroneDynamics([held], DroneModelParams(jitter_m=0.0))
    dyn.motors_on[:] = True
    hv = np.array([speed_m_s, 0.0, 0.0])
    closest, notes = np.inf, []
    for k in range(60):
        t = k * dt
        hand = HAND + hv * min(t, 1.5)
        raw = Setpoints(np.array([held]), mode=mode)
        out, msgs = f.apply(raw, dyn.position, hand, dt, hand_vel=hv if t < 1.5 else np.zeros(3),
                            hand_rows=[0 if built else -1])
        notes += [m for m in msgs if "pushed out" in m]
        p, v, a = out.effective()
        dyn.step(dt, p, v, a)
        closest = min(closest, float(np.linalg.norm(dyn.position[0] - hand)))
    return closest, notes


def test_a_hand_coming_at_a_held_drone_pushes_its_setpoint_ahead_by_the_drone_s_lag():
    """Found by the fault campaign (seed 1: 4624, 8715, 9822): the filter kept a held drone's setpoint on the
    keep-out sphere of a hand coming at it at 0.12–0.2 m/s, and the drone, in position mode 2ζ/ω ≈ 0.5 s ×
    the speed behind a moving setpoint, ended 0.05 m inside (0.137–0.143 m from the hand). The sphere is grown
    for such a row by the hand's closing speed × hand_lead_s: the drone stays outside it."""
    r = P.min_hand_separation_m
    closest, notes = _held_drone_and_a_hand_coming(0.0)
    assert closest < r - 0.05                          # without the lead: past the campaign's 0.05 m allowance
    closest, notes = _held_drone_and_a_hand_coming(P.hand_lead_s)
    assert closest > r - 0.01, closest                 # with it: on the sphere, within a centimetre
    assert any("lead of 0.10" in m for m in notes)     # 0.5 s × 0.2 m/s
    closest, _ = _held_drone_and_a_hand_coming(P.hand_lead_s, speed_m_s=0.35)
    assert closest > r - 0.02, closest


def test_the_keep_out_s_lead_leaves_rows_that_move_with_the_hand_alone():
    """No lead for a row built on the hand (the follow formation moves with it), for a row whose own velocity
    carries it away at the hand's speed, for a hand moving away, or one of unknown velocity; and the all-clear
    screen never clears a row the lead would push."""
    f = SafetyFilter(P)
    hv = np.array([0.3, 0.0, 0.0])
    row = HAND + [0.25, 0.0, 0.0]                       # outside r, inside r + 0.5 s × 0.3 m/s
    def pushed(vel=(0.0, 0.0, 0.0), hand_vel=hv, rows=(-1,), filt=None):
        g = filt or SafetyFilter(P)
        out, msgs = g.apply(sp([row], vel=[list(vel)]), [row], HAND, 0.04, hand_vel=hand_vel, hand_rows=list(rows))
        return float(np.linalg.norm(out.position[0] - HAND)), msgs
    d, msgs = pushed()
    assert abs(d - (P.min_hand_separation_m + P.hand_lead_s * 0.3)) < 1e-9 and "lead of 0.150 m" in msgs[-1]
    assert pushed(rows=(0,))[0] == 0.25                 # built on the hand
    assert pushed(vel=(0.3, 0.0, 0.0))[0] == 0.25       # carried away at the hand's speed
    assert pushed(hand_vel=-hv)[0] == 0.25              # the hand moving away
    assert pushed(hand_vel=None)[0] == 0.25             # unknown velocity
    assert pushed(hand_vel=np.array([np.nan, 0.0, 0.0]))[0] == 0.25
    # the screen: the same row, its last output known, with the hand's velocity: never cleared unchanged
    g = SafetyFilter(P)
    g.apply(sp([row]), [row], HAND, 0.04)
    assert abs(pushed(filt=g)[0] - 0.35) < 1e-9
    # several hands: each hand's own velocity (lead_vel apart from the braking's hand_vel)
    g = SafetyFilter(P)
    far = HAND + [5.0, 5.0, 0.0]
    out, _ = g.apply(sp([row]), [row], np.array([HAND, far]), 0.04, lead_vel=np.array([hv, [0.0, 0.0, 0.0]]))
    assert abs(np.linalg.norm(out.position[0] - HAND) - 0.35) < 1e-9
