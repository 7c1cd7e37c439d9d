import numpy as np
import pytest

from dandelion.core.formation import formation_offsets, targets
from dandelion.core.params import FormationParams


def test_default_three_fingertips():
    o = formation_offsets(3)
    assert np.allclose(o, [[0.10, 0.30, 0.3], [0.20, 0.00, 0.3], [0.10, -0.30, 0.3]])
    assert np.allclose(targets([1, 2, 1], o), o + [1, 2, 1])


@pytest.mark.parametrize("n", [1, 2, 5, 10, 100])
def test_any_number_of_drones_distinct_points(n):
    o = formation_offsets(n)
    assert o.shape == (n, 3) and np.all(np.isfinite(o))
    if n > 1:
        d = np.linalg.norm(o[:, None] - o[None], axis=2) + np.eye(n)
        assert d.min() > 0


def test_offsets_from_config():
    spec = FormationParams.from_dict({"offsets_m": [[0, 0.2], [0, -0.2, 0.5]], "height_m": 0.4})
    assert np.allclose(formation_offsets(2, spec), [[0, 0.2, 0.4], [0, -0.2, 0.5]])


def test_bad_offsets():
    with pytest.raises(ValueError, match="3 offsets given for 2 drones"):
        formation_offsets(2, [(0, 0), (1, 1), (2, 2)])
    with pytest.raises(ValueError, match="finite"):
        formation_offsets(1, [(float("nan"), 0)])
    with pytest.raises(ValueError, match="at least one drone"):
        formation_offsets(0)


@pytest.mark.parametrize("n", [2, 4, 5])
def test_up_to_a_hands_five_drones_sit_outside_each_others_repulsion(n):
    from dandelion.core.params import ApfParams, SafetyParams
    o = formation_offsets(n)
    d = np.linalg.norm(o[:, None] - o[None], axis=2) + 10 * np.eye(n)
    assert d.min() >= ApfParams().radius_m - 1e-9
    # and every target keeps the hand separation (the hand at the origin) with a margin
    assert np.linalg.norm(o, axis=1).min() > SafetyParams().min_hand_separation_m + 0.1
