"""Formation offsets from the hand (docs/control.md "Square experiment"): by default three points over three fingertips,
(x forward, y left) (0.10, 0.30), (0.20, 0.00), (0.10, −0.30) m, 0.3 m above the hand. World-aligned hand
frame (the hand's yaw is not applied: the paper's hand moved without turning)."""
import numpy as np

DEFAULT_XY_M = ((0.10, 0.30), (0.20, 0.00), (0.10, -0.30))
DEFAULT_HEIGHT_M = 0.30
GRID_SPACING_M = 0.25
ROW_SPACING_M = 0.30


def formation_offsets(n: int, spec=None) -> np.ndarray:
    """(n, 3) offsets in m. spec: None (defaults, below), a FormationParams, or a sequence of (x, y) / (x, y, z)
    per drone (z default: 0.3 m).

    Defaults: three drones the paper's three points; one above the hand, two the outer two of them; four or five (a hand's five
    fingertips) in two staggered rows within the same 0.6 m width, every neighbour ROW_SPACING_M apart (the
    approach field's default repulsion radius, so the drones reach their targets without pushing each other);
    more than five a GRID_SPACING_M grid (benchmarks, other studies)."""
    if n < 1:
        raise ValueError(f"formation: need at least one drone, got {n}")
    height = DEFAULT_HEIGHT_M
    if spec is None:
        pts = list(DEFAULT_XY_M)
    elif hasattr(spec, "offsets_m"):
        pts, height = list(spec.offsets_m), float(spec.height_m)
    else:
        pts = list(spec)
    if spec is None and n < 3:
        pts = [(0.20, 0.0)] if n == 1 else [(0.10, 0.30), (0.10, -0.30)]
    elif spec is None and n in (4, 5):
        # Two rows, front at x = 0.20: five = three in front (0.3 m apart) and two behind in the gaps, the rows
        # sqrt(0.3² - 0.15²) apart so that every neighbour is 0.3 m away; four = a 0.3 m square.
        s = ROW_SPACING_M
        if n == 5:
            back = 0.20 - float(np.sqrt(s ** 2 - (s / 2) ** 2))
            pts = [(0.20, s), (0.20, 0.0), (0.20, -s), (back, s / 2), (back, -s / 2)]
        else:
            pts = [(0.20, s / 2), (0.20, -s / 2), (0.20 - s, s / 2), (0.20 - s, -s / 2)]
    elif spec is None and n > 5:
        # Many drones (benchmarks, other studies): a square grid at GRID_SPACING_M, centred over the hand.
        side = int(np.ceil(np.sqrt(n)))
        k = np.arange(n)
        pts = [(GRID_SPACING_M * (i - (side - 1) / 2), GRID_SPACING_M * (j - (side - 1) / 2))
               for i, j in zip(k // side, k % side)]
    if len(pts) != n:
        raise ValueError(f"formation: {len(pts)} offsets given for {n} drones")
    out = np.zeros((n, 3))
    for i, p in enumerate(pts):
        p = np.asarray(p, float).ravel()
        if p.size not in (2, 3) or not np.all(np.isfinite(p)):
            raise ValueError(f"formation: offset {i} must be 2 or 3 finite numbers, got {p.tolist()}")
        out[i, :2] = p[:2]
        out[i, 2] = p[2] if p.size == 3 else height
    return out


def targets(hand_pos, offsets) -> np.ndarray:
    """(N, 3) points the drones should hold: hand position (3,) plus each offset."""
    return np.asarray(hand_pos, float).reshape(1, 3) + np.asarray(offsets, float).reshape(-1, 3)
