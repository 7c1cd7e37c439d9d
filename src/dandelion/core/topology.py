"""Topologies as data (docs/control.md "Cascade rule"): graphs over the hand H and drones D1..DN, oriented away from the
hand by breadth-first depth.

Built-in (three drones, paper Fig. 5): star H–D1, H–D2, H–D3; ring H–D1–D2–D3–H; tree H–D2, D2–D1, D2–D3.
For N drones the star generalizes to H–Di, the ring to H–D1–…–DN–H, the tree to H–D(mid) with the others
hanging from it. Invalid graphs (unknown node, self-loop, duplicate edge, a drone not connected to the hand)
raise TopologyError naming the problem.
"""
from collections import deque
from dataclasses import dataclass

import numpy as np

HAND = -1  # node index of the hand
HAND_NAMES = ("H", "hand")


class TopologyError(ValueError):
    pass


def _star(n):
    return tuple(("H", f"D{i}") for i in range(1, n + 1))


def _ring(n):
    names = ["H"] + [f"D{i}" for i in range(1, n + 1)] + ["H"]
    return tuple(zip(names[:-1], names[1:])) if n > 1 else (("H", "D1"),)


def _tree(n):
    mid = (n + 1) // 2 if n > 1 else 1   # D2 for three drones
    return (("H", f"D{mid}"),) + tuple((f"D{mid}", f"D{i}") for i in range(1, n + 1) if i != mid)


BUILTIN = {"star": _star, "ring": _ring, "tree": _tree}


def builtin_edges(name: str, n_drones: int):
    if name not in BUILTIN:
        raise TopologyError(f"unknown topology {name!r} (built-in: {', '.join(BUILTIN)})")
    return BUILTIN[name](n_drones)


def parse_node(name, n_drones: int) -> int:
    """'H' or 'hand' -> HAND (−1); 'D<k>' (1 ≤ k ≤ n_drones) -> k − 1."""
    if isinstance(name, str):
        s = name.strip()
        if s in HAND_NAMES:
            return HAND
        if s[:1] in ("D", "d") and s[1:].isdigit():
            k = int(s[1:])
            if 1 <= k <= n_drones:
                return k - 1
            raise TopologyError(f"unknown node {name!r}: there are {n_drones} drones (D1..D{n_drones})")
    raise TopologyError(f"unknown node {name!r}: expected H (the hand) or D1..D{n_drones}")


@dataclass(frozen=True)
class Topology:
    """An oriented graph. Links are (parent, child) with parent = HAND or a drone index; every drone has at
    least one incoming link. ``levels[d]`` holds the indices of links whose child has depth d+1, in two groups:
    ``levels[d] = (forward, lateral)`` — forward links come from depth d (the hand or drones already computed
    this step), lateral links come from a drone at the same depth (the partner's previous-step reference)."""
    name: str
    n_drones: int
    edges: tuple
    depth: np.ndarray          # (N,) int, 1 = directly linked to the hand
    parent: np.ndarray         # (L,) int, HAND or drone index
    child: np.ndarray          # (L,) int
    levels: tuple

    @classmethod
    def from_edges(cls, name: str, edges, n_drones: int) -> "Topology":
        if n_drones < 1:
            raise TopologyError(f"topology {name!r}: needs at least one drone, got {n_drones}")
        pairs, seen = [], set()
        for e in edges:
            if not isinstance(e, (list, tuple)) or len(e) != 2:
                raise TopologyError(f"topology {name!r}: edge {e!r} must be a pair of nodes")
            a, b = parse_node(e[0], n_drones), parse_node(e[1], n_drones)
            if a == b:
                raise TopologyError(f"topology {name!r}: self-loop {e[0]}–{e[1]}")
            key = frozenset((a, b))
            if key in seen:
                raise TopologyError(f"topology {name!r}: duplicate edge {e[0]}–{e[1]}")
            seen.add(key)
            pairs.append((a, b))
        adj = {HAND: []}
        for i in range(n_drones):
            adj[i] = []
        for a, b in pairs:
            adj[a].append(b)
            adj[b].append(a)
        depth = {HAND: 0}
        q = deque([HAND])
        while q:
            u = q.popleft()
            for w in adj[u]:
                if w not in depth:
                    depth[w] = depth[u] + 1
                    q.append(w)
        missing = [f"D{i + 1}" for i in range(n_drones) if i not in depth]
        if missing:
            raise TopologyError(f"topology {name!r}: not connected to the hand: {', '.join(missing)}")
        links = []
        for a, b in pairs:
            if depth[a] < depth[b]:
                links.append((a, b))
            elif depth[b] < depth[a]:
                links.append((b, a))
            else:  # same depth: both drones see each other's previous-step reference
                links.append((a, b))
                links.append((b, a))
        links.sort(key=lambda pc: (depth[pc[1]], pc[1], pc[0]))
        parent = np.array([p for p, _ in links], dtype=int)
        child = np.array([c for _, c in links], dtype=int)
        dep = np.array([depth[i] for i in range(n_drones)], dtype=int)
        levels = []
        for d in range(1, int(dep.max()) + 1):
            idx = np.flatnonzero(np.array([depth[c] == d for c in child]))
            fwd = idx[[depth[parent[k]] == d - 1 for k in idx]] if len(idx) else idx
            lat = idx[[depth[parent[k]] == d for k in idx]] if len(idx) else idx
            levels.append((np.asarray(fwd, int), np.asarray(lat, int)))
        names = tuple((("H" if a == HAND else f"D{a + 1}"), ("H" if b == HAND else f"D{b + 1}")) for a, b in pairs)
        return cls(name, n_drones, names, dep, parent, child, tuple(levels))

    @classmethod
    def named(cls, name: str, n_drones: int, graphs=None) -> "Topology":
        """A built-in topology or one from config (``graphs``: {name: edges})."""
        graphs = graphs or {}
        if name in graphs:
            return cls.from_edges(name, graphs[name], n_drones)
        if name in BUILTIN:
            return cls.from_edges(name, builtin_edges(name, n_drones), n_drones)
        raise TopologyError(f"unknown topology {name!r} (built-in: {', '.join(BUILTIN)}; "
                            f"from config: {', '.join(graphs) or 'none'})")

    @property
    def n_links(self) -> int:
        return len(self.parent)

    def incoming_count(self) -> np.ndarray:
        return np.bincount(self.child, minlength=self.n_drones)
