"""When `make demo` calls a session over (dandelion.ros.session_watch.session_ended): one hand, and two."""
from dandelion.ros.session_watch import session_ended

FLIGHT = ["IDLE", "TAKEOFF", "APPROACH", "FOLLOW", "LAND", "IDLE"]


def test_one_hand_ends_back_in_idle_after_a_land():
    assert session_ended(FLIGHT, {})
    assert not session_ended(FLIGHT[:-1], {})              # still landing
    assert not session_ended(["IDLE"], {})                 # never flew
    assert not session_ended(["LAND", "IDLE"], {})         # joined during a land: not a whole session


def test_two_hands_end_when_both_sessions_have():
    # The default hand is back in IDLE while the other still follows: not over (the demo stopped here before,
    # with the second hand's drones in the air).
    assert not session_ended(FLIGHT, {"right": FLIGHT, "left": FLIGHT[:4]})
    assert not session_ended(FLIGHT, {"right": FLIGHT, "left": FLIGHT[:5]})
    assert session_ended(FLIGHT, {"right": FLIGHT, "left": FLIGHT})
    assert session_ended(FLIGHT, {"right": FLIGHT, "left": ["IDLE"]})        # a hand that never came
    assert not session_ended(["IDLE"], {"right": ["IDLE"], "left": ["IDLE"]})
