"""The coverage plan of the fault campaign (dandelion.faults.coverage): every block of sessions draws every
fault kind and service variant the stack takes, a session's scenario does not depend on the run around it,
and the random draw's faults stay those of the headless campaign."""
import numpy as np
import pytest

from dandelion.faults import coverage as cov
from dandelion.faults import scenario as scen
from dandelion.faults.campaign import session_seed


def block_faults(seed, block, size, takes=cov.ros_takes):
    return {k: cov.scenario(seed, k, size, takes)
            for k in range(block * size, (block + 1) * size)}


@pytest.mark.parametrize("seed", [1, 2, 3, 21])
@pytest.mark.parametrize("block", [0, 1, 2])
def test_every_block_draws_every_variant_the_stack_takes(seed, block):
    out = block_faults(seed, block, cov.DEFAULT_BLOCK)
    c = cov.counts([sc.faults for sc, _ in out.values()], cov.ros_takes)
    assert c["missing"] == []
    assert all(n >= 1 for n in c["sessions_per_service"].values())
    # Only what the random draw lacked was added: one fault per missing variant.
    drawn = cov.counts([scen.Scenario.generate(session_seed(seed, k)).faults for k in out], cov.ros_takes)
    assert sum(len(a) for _, a in out.values()) == len(drawn["missing"])


def test_clock_jitter_is_no_target_through_ros_but_is_for_the_headless_campaign():
    assert "clock_jitter" not in cov.targets(cov.ros_takes)
    assert "clock_jitter" in cov.targets(cov.takes_all)
    assert "service" not in cov.targets() and set(cov.SERVICE_VARIANTS) <= set(cov.targets())


def test_a_session_alone_gets_the_scenario_it_has_in_the_run():
    seed, size = 1, cov.DEFAULT_BLOCK
    plan = cov.plan_block(seed, 1, size, cov.ros_takes)
    for k in range(size, 2 * size):
        sc, added = cov.scenario(seed, k, size, cov.ros_takes)
        again, _ = cov.scenario(seed, k, size, cov.ros_takes)
        assert [f.describe() for f in added] == [f.describe() for f in plan[k]]
        assert [f.describe() for f in sc.faults] == [f.describe() for f in again.faults]
        # The random draw's faults are all still there, unchanged; the added ones come in by script time.
        base = scen.Scenario.generate(session_seed(seed, k))
        assert sorted(f.describe() for f in sc.faults) == sorted(f.describe() for f in base.faults + added)
        ts = [f.t_s for f in sc.faults]
        assert ts == sorted(ts)
        assert (sc.n_drones, sc.topology, sc.setpoint_mode, sc.link_loss) == \
            (base.n_drones, base.topology, base.setpoint_mode, base.link_loss)


def test_without_a_plan_the_scenario_is_the_random_draw():
    sc, added = cov.scenario(1, 7, 0)
    base = scen.Scenario.generate(session_seed(1, 7))
    assert added == [] and [f.describe() for f in sc.faults] == [f.describe() for f in base.faults]


def windows(sc):
    s = sc.session
    on = min(e.t_s for e in s.events if e.kind == "proximity" and e.value)
    off = max(e.t_s for e in s.events if e.kind == "proximity" and not e.value)
    follow = min(b.t_s for b in s.barriers if b.state == "FOLLOW")
    return on, follow, off


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_added_faults_fall_where_they_mean_something_and_the_stack_takes_them(seed):
    for block in range(3):
        for k, (sc, added) in block_faults(seed, block, cov.DEFAULT_BLOCK).items():
            on, follow, off = windows(sc)
            for f in added:
                assert cov.ros_takes(f), f.describe()
                assert 0.0 <= f.t_s <= sc.session.duration_s
                v = cov.variant(f)
                if v == "takeoff":
                    assert f.t_s < on
                elif v in ("emergency", "land", "set_topology good", "set_topology bad"):
                    assert follow < f.t_s < off
                elif v == "reset":
                    stop = min(g.t_s for g in sc.faults if cov.variant(g) == "emergency")
                    assert stop < f.t_s
            services = [f for f in added if f.kind == "service" and cov.variant(f) != "reset"]
            if any(cov.variant(g) == "emergency" for g in sc.faults):
                assert len(services) <= 1 and all(cov.variant(f) == "emergency" for f in services)


def test_the_variants_of_service_calls():
    def call(name, arg=None):
        return scen.Fault("service", 1.0, 0.0, None, (name, arg))
    assert cov.variant(call("emergency")) == "emergency"
    assert cov.variant(call("set_topology", "ring")) == "set_topology good"
    assert all(cov.variant(call("set_topology", b)) == "set_topology bad" for b in scen.BAD_TOPOLOGIES)
    assert cov.variant(scen.Fault("link_die", 1.0, 0.0, 0)) == "link_die"


def test_counts_are_sessions_per_kind_and_variant_and_refused_faults_apart():
    drone_dropout = scen.Fault("mocap_dropout", 1.0, 1.0, 0)
    hand_dropout = scen.Fault("mocap_dropout", 2.0, 1.0, "hand")
    stop = scen.Fault("service", 3.0, 0.0, None, ("emergency", None))
    sessions = [[drone_dropout], [hand_dropout, hand_dropout, stop], [stop], []]
    c = cov.counts(sessions, cov.ros_takes)
    assert c["sessions_per_kind"]["mocap_dropout"] == 1          # the drone's one is not taken
    assert c["sessions_not_taken"] == {"mocap_dropout": 1}
    assert c["sessions_per_kind"]["service"] == 2 and c["sessions_per_service"]["emergency"] == 2
    assert "land" in c["missing"] and "emergency" not in c["missing"] and "mocap_dropout" not in c["missing"]
    assert cov.counts(sessions)["sessions_per_kind"]["mocap_dropout"] == 2


def test_a_fault_made_for_a_kind_has_that_kind_and_the_random_draw_s_ranges():
    rng = np.random.default_rng(5)
    for kind in scen.FAULT_KINDS:
        f = scen.make_fault(rng, kind, 10.0, 3)
        assert f.kind == kind and 0.0 <= f.t_s <= 10.0
