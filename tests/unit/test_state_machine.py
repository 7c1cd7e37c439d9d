"""The swarm state machine: every state × every event (table-driven), the timers, the per-drone faults,
and random event sequences that must never raise or break the machine's invariants."""
from dataclasses import replace

import pytest
from hypothesis import given, settings, strategies as st

from dandelion.core.state_machine import (
    DRONE_EVENTS, Action, ActionKind, Event, EventKind, Machine, MachineParams, SwarmState, step, run)

S, E, A = SwarmState, EventKind, ActionKind
P = MachineParams(grace_s=2.0, hold_timeout_s=2.0, takeoff_timeout_s=10.0, approach_timeout_s=15.0,
                  land_timeout_s=10.0)
N = 3
T0 = 100.0   # every state below was entered at T0; events come at T0 + 0.5 (no timer has expired)


def in_state(state: SwarmState, **kw) -> Machine:
    m = Machine.initial(N, now_s=T0)
    m = replace(m, state=state, since_s=T0, proximity=True,
                resume=(S.APPROACH if state is S.HOLD else None), **kw)
    return m


def ev(kind, drone=None):
    return Event(kind, drone=drone if drone is not None else (1 if kind in DRONE_EVENTS else None))


# Expected next state for (state, event) with proximity on, mocap fresh, no timer expired.
# Rows: state; columns in the order of EventKind.
COLS = [E.TICK, E.PROXIMITY_ENTER, E.PROXIMITY_LEAVE, E.TAKEOFF_REQUEST, E.LAND_REQUEST, E.EMERGENCY_REQUEST,
        E.RESET_REQUEST, E.TAKEOFF_DONE, E.APPROACH_DONE, E.LANDED, E.MOCAP_STALE, E.MOCAP_FRESH,
        E.LINK_LOST, E.LINK_UP, E.BATTERY_LOW, E.BATTERY_CRITICAL]
TABLE = {
    #            tick        p_enter     p_leave     takeoff     land        emerg        reset   t_done      a_done      landed  stale   fresh       link    up      bat_low     bat_crit
    S.IDLE:     [S.IDLE,     S.IDLE,     S.IDLE,     S.TAKEOFF,  S.IDLE,     S.EMERGENCY, S.IDLE, S.IDLE,     S.IDLE,     S.IDLE, S.IDLE, S.IDLE,     S.IDLE, S.IDLE, S.IDLE,     S.IDLE],
    S.TAKEOFF:  [S.TAKEOFF,  S.TAKEOFF,  S.TAKEOFF,  S.TAKEOFF,  S.LAND,     S.EMERGENCY, S.TAKEOFF, S.APPROACH, S.TAKEOFF, S.TAKEOFF, S.HOLD, S.TAKEOFF, S.LAND, S.TAKEOFF, S.TAKEOFF, S.TAKEOFF],
    S.APPROACH: [S.APPROACH, S.APPROACH, S.APPROACH, S.APPROACH, S.LAND,     S.EMERGENCY, S.APPROACH, S.APPROACH, S.FOLLOW, S.APPROACH, S.HOLD, S.APPROACH, S.LAND, S.APPROACH, S.APPROACH, S.APPROACH],
    S.FOLLOW:   [S.FOLLOW,   S.FOLLOW,   S.FOLLOW,   S.FOLLOW,   S.LAND,     S.EMERGENCY, S.FOLLOW, S.FOLLOW,   S.FOLLOW,   S.FOLLOW, S.HOLD, S.FOLLOW,   S.LAND, S.FOLLOW, S.FOLLOW,   S.FOLLOW],
    S.HOLD:     [S.HOLD,     S.HOLD,     S.HOLD,     S.HOLD,     S.LAND,     S.EMERGENCY, S.HOLD, S.HOLD,     S.HOLD,     S.HOLD, S.HOLD, S.APPROACH, S.LAND, S.HOLD, S.HOLD,     S.HOLD],
    S.LAND:     [S.LAND,     S.LAND,     S.LAND,     S.LAND,     S.LAND,     S.EMERGENCY, S.LAND, S.LAND,     S.LAND,     S.IDLE, S.LAND, S.LAND,     S.LAND, S.LAND, S.LAND,     S.LAND],
    S.EMERGENCY: [S.EMERGENCY] * 6 + [S.IDLE] + [S.EMERGENCY] * 9,
}
# The action that must come with the transition (None: no specific action required).
ACTION = {
    (S.IDLE, E.TAKEOFF_REQUEST): A.TAKEOFF,
    (S.TAKEOFF, E.TAKEOFF_DONE): A.START_APPROACH,
    (S.APPROACH, E.APPROACH_DONE): A.START_FOLLOW,
    (S.HOLD, E.MOCAP_FRESH): A.START_APPROACH,
    (S.TAKEOFF, E.BATTERY_CRITICAL): A.LAND_DRONE,
    (S.APPROACH, E.BATTERY_CRITICAL): A.LAND_DRONE,
    (S.FOLLOW, E.BATTERY_CRITICAL): A.LAND_DRONE,
    (S.HOLD, E.BATTERY_CRITICAL): A.LAND_DRONE,
}
for s in (S.TAKEOFF, S.APPROACH, S.FOLLOW, S.HOLD):
    ACTION[(s, E.LAND_REQUEST)] = ACTION[(s, E.LINK_LOST)] = A.LAND
    if s is not S.HOLD:
        ACTION[(s, E.MOCAP_STALE)] = A.HOVER
for s in TABLE:
    if s is not S.EMERGENCY:
        ACTION[(s, E.EMERGENCY_REQUEST)] = A.EMERGENCY_STOP


def test_table_covers_every_state_and_event():
    assert set(TABLE) == set(S)
    assert set(COLS) == set(E) and len(COLS) == len(E)
    assert all(len(row) == len(COLS) for row in TABLE.values())


@pytest.mark.parametrize("state", list(S), ids=lambda s: s.value)
@pytest.mark.parametrize("kind", COLS, ids=lambda k: k.value)
def test_every_state_answers_every_event(state, kind):
    m = in_state(state)
    m2, actions = step(m, ev(kind), T0 + 0.5, P)
    expected = TABLE[state][COLS.index(kind)]
    assert m2.state is expected, f"{state.value} + {kind.value}: got {m2.state.value}, expected {expected.value}"
    assert all(isinstance(a, Action) for a in actions)
    want = ACTION.get((state, kind))
    if want is not None:
        assert want in [a.kind for a in actions], f"{state.value} + {kind.value}: actions {actions}"
    if m2.state is not state:
        assert m2.since_s == T0 + 0.5 and kind.value in m2.last_event
    else:
        # Nothing that moves drones may come out of an event the state ignores.
        moving = {A.TAKEOFF, A.START_APPROACH, A.START_FOLLOW, A.HOVER, A.LAND, A.EMERGENCY_STOP}
        if want is None:
            assert not moving & {a.kind for a in actions}, actions


def test_an_ignored_event_is_logged_with_its_name():
    m, actions = step(in_state(S.IDLE), Event(E.LAND_REQUEST), T0 + 1, P)
    assert m.state is S.IDLE
    assert [a.kind for a in actions] == [A.LOG] and "land_request" in actions[0].reason and "IDLE" in actions[0].reason


def test_malformed_events_are_logged_not_raised():
    m = in_state(S.FOLLOW)
    for bad in (None, "land", 42, Event(E.LINK_LOST, drone=7), Event(E.BATTERY_CRITICAL, drone=-1),
                Event(E.LINK_LOST, drone=None), Event(E.LINK_LOST, drone="1")):
        m2, actions = step(m, bad, T0 + 1, P)
        assert m2 is m and [a.kind for a in actions] == [A.LOG], (bad, actions)


def test_full_session_by_proximity():
    m = Machine.initial(N, now_s=0.0)
    m, log = run(m, [
        (1.0, Event(E.PROXIMITY_ENTER)), (4.0, Event(E.TAKEOFF_DONE)), (9.0, Event(E.APPROACH_DONE)),
        (30.0, Event(E.PROXIMITY_LEAVE)), (31.0, Event(E.TICK)), (32.1, Event(E.TICK)),
        (37.0, Event(E.LANDED))], P)
    states = [to for _, frm, to, _ in log if to is not frm]
    assert states == [S.TAKEOFF, S.APPROACH, S.FOLLOW, S.LAND, S.IDLE]
    assert log[5][3][0].kind is A.LAND and "proximity gone" in log[5][3][0].reason


def test_proximity_back_within_grace_keeps_the_session():
    m = in_state(S.FOLLOW)
    m, _ = step(m, Event(E.PROXIMITY_LEAVE), 10.0, P)
    m, _ = step(m, Event(E.TICK), 11.5, P)
    m, _ = step(m, Event(E.PROXIMITY_ENTER), 11.9, P)
    m, _ = step(m, Event(E.TICK), 20.0, P)
    assert m.state is S.FOLLOW and m.left_at_s is None
    # A second leave starts a fresh grace period.
    m, _ = step(m, Event(E.PROXIMITY_LEAVE), 21.0, P)
    m, _ = step(m, Event(E.TICK), 22.9, P)
    assert m.state is S.FOLLOW
    m, _ = step(m, Event(E.TICK), 23.0, P)
    assert m.state is S.LAND


def test_no_new_session_while_proximity_stays_on_after_a_land_command():
    m = in_state(S.FOLLOW)
    m, _ = step(m, Event(E.LAND_REQUEST), 10.0, P)
    m, _ = step(m, Event(E.LANDED), 14.0, P)
    m, acts = step(m, Event(E.PROXIMITY_ENTER), 15.0, P)   # a repeated "true" is not a rising edge
    assert m.state is S.IDLE
    m, _ = step(m, Event(E.PROXIMITY_LEAVE), 16.0, P)
    m, acts = step(m, Event(E.PROXIMITY_ENTER), 17.0, P)
    assert m.state is S.TAKEOFF and acts[0].kind is A.TAKEOFF


def test_forced_session_ignores_proximity_and_ends_by_land():
    m = Machine.initial(N)
    m, acts = step(m, Event(E.TAKEOFF_REQUEST), 1.0, P)
    assert m.state is S.TAKEOFF and m.forced
    m, _ = step(m, Event(E.PROXIMITY_LEAVE), 2.0, P)
    m, _ = step(m, Event(E.TICK), 9.0, P)
    assert m.state is S.TAKEOFF
    m, _ = step(m, Event(E.LAND_REQUEST), 9.5, P)
    assert m.state is S.LAND and not m.forced


def test_takeoff_waits_for_fresh_mocap():
    m = Machine.initial(N)
    m, _ = step(m, Event(E.MOCAP_STALE), 0.5, P)
    m, acts = step(m, Event(E.PROXIMITY_ENTER), 1.0, P)
    assert m.state is S.IDLE and "refused" in acts[0].reason
    m, acts = step(m, Event(E.MOCAP_FRESH), 2.0, P)
    assert m.state is S.TAKEOFF and acts[0].kind is A.TAKEOFF
    # ... but not if proximity went away meanwhile.
    m = Machine.initial(N)
    for t, k in ((0.5, E.MOCAP_STALE), (1.0, E.PROXIMITY_ENTER), (1.5, E.PROXIMITY_LEAVE), (2.0, E.MOCAP_FRESH)):
        m, _ = step(m, Event(k), t, P)
    assert m.state is S.IDLE


def test_hold_lands_when_mocap_stays_stale_and_resumes_when_fresh():
    m = in_state(S.FOLLOW)
    m, acts = step(m, Event(E.MOCAP_STALE, detail="hand"), 10.0, P)
    assert m.state is S.HOLD and acts[0].kind is A.HOVER and m.resume is S.APPROACH
    m, _ = step(m, Event(E.TICK), 11.9, P)
    assert m.state is S.HOLD
    m2, acts = step(m, Event(E.MOCAP_FRESH), 11.95, P)
    assert m2.state is S.APPROACH and acts[0].kind is A.START_APPROACH
    m3, acts = step(m, Event(E.TICK), 12.0, P)
    assert m3.state is S.LAND and acts[0].kind is A.LAND and "stale" in acts[0].reason


def test_hold_during_takeoff_resumes_takeoff():
    m = in_state(S.TAKEOFF)
    m, _ = step(m, Event(E.MOCAP_STALE), 10.0, P)
    m, acts = step(m, Event(E.MOCAP_FRESH), 10.5, P)
    assert m.state is S.TAKEOFF and acts[0].kind is A.TAKEOFF


def test_battery_critical_lands_that_drone_then_the_swarm():
    m = in_state(S.FOLLOW)
    m, acts = step(m, Event(E.BATTERY_CRITICAL, drone=0), 10.0, P)
    assert m.state is S.FOLLOW and acts == (Action(A.LAND_DRONE, acts[0].reason, drone=0),)
    assert m.active == {1, 2}
    m, acts = step(m, Event(E.BATTERY_CRITICAL, drone=0), 10.1, P)   # repeated: ignored
    assert m.active == {1, 2} and acts[0].kind is A.LOG
    m, _ = step(m, Event(E.BATTERY_CRITICAL, drone=1), 10.2, P)
    m, acts = step(m, Event(E.BATTERY_CRITICAL, drone=2), 10.3, P)
    assert m.state is S.LAND and acts[0].kind is A.LAND
    m, _ = step(m, Event(E.LANDED), 15.0, P)
    assert m.state is S.IDLE and m.active == {0, 1, 2}


def test_link_lost_lands_the_swarm():
    m, acts = step(in_state(S.APPROACH), Event(E.LINK_LOST, drone=2), 10.0, P)
    assert m.state is S.LAND and acts[0].kind is A.LAND and "link_lost[2]" in acts[0].reason
    # Found by the fault campaign: the land moved every active drone clear of the hand first and waited
    # (3 s) for the lost one too, which nothing could reach. It is out of the swarm now.
    assert m.active == {0, 1}


@pytest.mark.parametrize("state", [S.TAKEOFF, S.APPROACH, S.FOLLOW, S.HOLD])
def test_link_lost_with_land_drone_drops_that_drone_and_the_others_go_on(state):
    P1 = replace(P, link_loss="land_drone")
    m, acts = step(in_state(state), Event(E.LINK_LOST, drone=2), 10.0, P1)
    assert m.state is state and m.active == {0, 1} and m.down == {2}
    assert [(a.kind, a.drone) for a in acts] == [(A.LAND_DRONE, 2)] and "link lost" in acts[0].reason
    m, acts = step(m, Event(E.LINK_LOST, drone=2), 11.0, P1)        # again: nothing more
    assert m.state is state and acts[0].kind is A.LOG
    m, acts = step(m, Event(E.LINK_LOST, drone=0), 12.0, P1)
    assert m.state is state and m.active == {1}
    m, acts = step(m, Event(E.LINK_LOST, drone=1), 13.0, P1)        # the last one: the session lands
    assert m.state is S.LAND and acts[0].kind is A.LAND and "no drone left" in acts[0].reason
    m, _ = step(m, Event(E.LANDED), 16.0, P1)
    assert m.state is S.IDLE and m.down == {0, 1, 2}


def test_a_link_back_after_the_drone_left_the_swarm_lands_it():
    """Found by the fault campaign: a hung link that comes back after the drone was dropped left it flying
    on its last setpoint, uncommanded, until its firmware's watchdog cut the motors in the air."""
    P1 = replace(P, link_loss="land_drone")
    m, _ = step(in_state(S.FOLLOW), Event(E.LINK_LOST, drone=2), 10.0, P1)
    m, acts = step(m, Event(E.LINK_UP, drone=2), 11.0, P1)
    assert m.state is S.FOLLOW and m.active == {0, 1} and m.down == frozenset()
    assert (acts[0].kind, acts[0].drone) == (A.LAND_DRONE, 2)
    # land_swarm: the swarm's land missed it; it gets its own.
    m, _ = step(in_state(S.FOLLOW), Event(E.LINK_LOST, drone=1), 10.0, P)
    assert m.state is S.LAND
    m, acts = step(m, Event(E.LINK_UP, drone=1), 11.0, P)
    assert (acts[0].kind, acts[0].drone) == (A.LAND_DRONE, 1)
    # EMERGENCY: the stop is sent again.
    m, _ = step(in_state(S.EMERGENCY), Event(E.LINK_LOST, drone=0), 10.0, P)
    m, acts = step(m, Event(E.LINK_UP, drone=0), 11.0, P)
    assert m.state is S.EMERGENCY and acts[0].kind is A.EMERGENCY_STOP
    # On the ground nothing is sent.
    m, _ = step(Machine.initial(N), Event(E.LINK_LOST, drone=0), 1.0, P)
    m, acts = step(m, Event(E.LINK_UP, drone=0), 2.0, P)
    assert [a.kind for a in acts] == [A.LOG]


def test_a_critical_battery_sits_the_next_sessions_out_until_its_link_comes_back():
    """Found by the fault campaign: a critical battery reported on the ground was only logged (and one
    reported in flight forgotten at the session's end), so that drone took off with the next session."""
    m, acts = step(Machine.initial(N), Event(E.BATTERY_CRITICAL, drone=1), 1.0, P)
    assert m.state is S.IDLE and m.down == {1} and acts[0].kind is A.LOG
    m, acts = step(m, Event(E.TAKEOFF_REQUEST), 2.0, P)
    assert m.state is S.TAKEOFF and m.active == {0, 2}
    m, _ = step(m, Event(E.BATTERY_CRITICAL, drone=2), 3.0, P)          # in flight: landed alone
    m, _ = step(m, Event(E.LAND_REQUEST), 4.0, P)
    m, _ = step(m, Event(E.LANDED), 7.0, P)
    m, _ = step(m, Event(E.LINK_LOST, drone=1), 8.0, P)                 # battery swap: power cycle
    m, _ = step(m, Event(E.LINK_UP, drone=1), 30.0, P)
    m, _ = step(m, Event(E.TAKEOFF_REQUEST), 31.0, P)
    assert m.active == {0, 1}


def test_a_link_lost_while_landing_takes_that_drone_out_of_the_swarm():
    """Found by the fault campaign: a drone whose link died during the land's clearing stayed a member, so
    the others' clearing setpoints did not keep off it (0.099 m)."""
    m, _ = step(in_state(S.LAND), Event(E.LINK_LOST, drone=2), 10.0, P)
    assert m.state is S.LAND and m.active == {0, 1} and m.down == {2}


def test_link_loss_policy_is_validated():
    with pytest.raises(ValueError, match="link_loss must be one of land_swarm, land_drone"):
        MachineParams(link_loss="land_some").validate()
    assert MachineParams(link_loss="land_drone").validate().link_loss == "land_drone"


def test_a_drone_with_its_link_down_sits_the_session_out():
    m = Machine.initial(N)
    m, acts = step(m, Event(E.LINK_LOST, drone=1), 0.5, P)
    assert m.state is S.IDLE and m.down == {1}
    m, acts = step(m, Event(E.PROXIMITY_ENTER), 1.0, P)
    assert m.state is S.TAKEOFF and m.active == {0, 2} and "link down" in acts[0].reason
    # Its link is gone already: losing it again in flight does not land the others.
    m, acts = step(m, Event(E.LINK_LOST, drone=1), 2.0, P)
    assert m.state is S.TAKEOFF and acts[0].kind is A.LOG
    m, _ = step(m, Event(E.LAND_REQUEST), 3.0, P)
    m, _ = step(m, Event(E.LANDED), 6.0, P)
    m, acts = step(m, Event(E.LINK_UP, drone=1), 7.0, P)
    assert m.down == frozenset() and acts[0].kind is A.LOG
    m, _ = step(m, Event(E.PROXIMITY_LEAVE), 8.0, P)
    m, _ = step(m, Event(E.PROXIMITY_ENTER), 9.0, P)
    assert m.state is S.TAKEOFF and m.active == {0, 1, 2}
    # No drone with a link: no takeoff.
    m = Machine.initial(1)
    m, _ = step(m, Event(E.LINK_LOST, drone=0), 0.5, P)
    m, acts = step(m, Event(E.TAKEOFF_REQUEST), 1.0, P)
    assert m.state is S.IDLE and "no drone has a link" in acts[0].reason


def test_phase_timeouts():
    m, acts = step(in_state(S.TAKEOFF), Event(E.TICK), T0 + 10.01, P)
    assert m.state is S.LAND
    m, acts = step(in_state(S.APPROACH), Event(E.TICK), T0 + 15.01, P)
    assert m.state is S.FOLLOW and acts[0].kind is A.START_FOLLOW and "anyway" in acts[0].reason
    m, acts = step(in_state(S.LAND), Event(E.TICK), T0 + 10.01, P)
    assert m.state is S.IDLE and acts[0].kind is A.EMERGENCY_STOP


def test_emergency_is_left_only_by_reset():
    m = in_state(S.FOLLOW)
    m, acts = step(m, Event(E.EMERGENCY_REQUEST), 10.0, P)
    assert m.state is S.EMERGENCY and acts[0].kind is A.EMERGENCY_STOP
    for k in E:
        if k is not E.RESET_REQUEST:
            m2, _ = step(m, Event(k, drone=0 if k in DRONE_EVENTS else None), 11.0, P)
            assert m2.state is S.EMERGENCY
    m, _ = step(m, Event(E.RESET_REQUEST), 12.0, P)
    assert m.state is S.IDLE


def test_params_validation_names_the_key():
    with pytest.raises(ValueError, match="grace_s"):
        MachineParams(grace_s=-1).validate()
    with pytest.raises(ValueError, match="hold_timeout_s"):
        MachineParams(hold_timeout_s=float("nan")).validate()
    with pytest.raises(ValueError):
        Machine.initial(0)


events = st.builds(lambda k, d: Event(k, drone=d), st.sampled_from(list(E)),
                   st.one_of(st.none(), st.integers(-1, 4)))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 5.0), events), max_size=60))
def test_random_event_sequences_keep_the_invariants(seq):
    m = Machine.initial(N)
    t = 0.0
    for dt, e in seq:
        t += dt
        before = m
        m, acts = step(m, e, t, P)
        assert isinstance(m.state, SwarmState)
        assert m.active <= frozenset(range(N))
        if before.state is S.EMERGENCY and m.state is not S.EMERGENCY:
            assert e.kind is E.RESET_REQUEST
        if m.state is S.HOLD:
            assert m.resume in (S.TAKEOFF, S.APPROACH)
        if m.state in (S.TAKEOFF, S.APPROACH, S.FOLLOW, S.HOLD):
            assert m.active, "flying with no active drone"
        if before.state is S.IDLE and m.state is S.TAKEOFF:
            assert A.TAKEOFF in [a.kind for a in acts]


def test_proximity_before_the_hand_arrives_takes_off_once_it_does():
    # A Unity scene whose hand is not (yet) relayed: the log line the README points to, then the session
    # starts by itself when the hand's mocap turns fresh.
    m = replace(Machine.initial(N, now_s=T0), mocap_ok=False)
    m, acts = step(m, ev(E.PROXIMITY_ENTER), T0 + 0.5, P)
    assert m.state is S.IDLE
    assert [a.reason for a in acts if a.kind is A.LOG] == [
        "takeoff refused in IDLE on proximity_enter: mocap is stale; will take off when it is fresh again"]
    m, acts = step(m, ev(E.MOCAP_FRESH), T0 + 1.0, P)
    assert m.state is S.TAKEOFF and any(a.kind is A.TAKEOFF for a in acts)
