"""Topologies as data (docs/control.md "Cascade rule")."""
import numpy as np
import pytest

from dandelion.core.topology import HAND, Topology, TopologyError


def test_builtin_depths_match_the_documented_graphs():
    assert Topology.named("star", 3).depth.tolist() == [1, 1, 1]
    assert Topology.named("ring", 3).depth.tolist() == [1, 2, 1]    # H–D1–D2–D3–H
    assert Topology.named("tree", 3).depth.tolist() == [2, 1, 2]    # H–D2, D2–D1, D2–D3


def test_ring_gives_the_middle_drone_two_parents():
    t = Topology.named("ring", 3)
    assert t.incoming_count().tolist() == [1, 2, 1]
    parents_of_d2 = sorted(t.parent[t.child == 1].tolist())
    assert parents_of_d2 == [0, 2]
    # Every link points away from the hand.
    for p, c in zip(t.parent, t.child):
        assert p == HAND or t.depth[p] <= t.depth[c]


def test_same_depth_edge_becomes_two_lateral_links():
    t = Topology.from_edges("tri", [("H", "D1"), ("H", "D2"), ("D1", "D2")], 2)
    assert t.n_links == 4
    fwd, lat = t.levels[0]
    assert len(fwd) == 2 and len(lat) == 2


def test_graph_from_config_with_many_drones():
    edges = [("H", "D1")] + [(f"D{i}", f"D{i + 1}") for i in range(1, 10)]
    t = Topology.named("chain", 10, {"chain": edges})
    assert t.depth.tolist() == list(range(1, 11))
    assert Topology.named("star", 50).depth.max() == 1
    assert Topology.named("ring", 10).depth.max() == 5


@pytest.mark.parametrize("edges,n,match", [
    ([("H", "D1"), ("H", "D2")], 3, "not connected to the hand: D3"),
    ([("H", "D1"), ("D2", "D3")], 3, "not connected to the hand: D2, D3"),
    ([("H", "D1"), ("H", "D4")], 3, "unknown node 'D4'"),
    ([("H", "X1")], 1, "unknown node 'X1'"),
    ([("H", "D1"), ("D1", "D1")], 1, "self-loop"),
    ([("H", "D1"), ("D1", "H")], 1, "duplicate edge"),
    ([("H", "D1"), ("H", "D1")], 1, "duplicate edge"),
    ([("H", "D1", "D2")], 2, "pair"),
])
def test_invalid_graphs_are_refused_with_a_clear_message(edges, n, match):
    with pytest.raises(TopologyError, match=match):
        Topology.from_edges("bad", edges, n)


def test_unknown_topology_name():
    with pytest.raises(TopologyError, match="unknown topology 'mesh'"):
        Topology.named("mesh", 3)
