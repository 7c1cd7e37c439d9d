"""The generated crazyflies.yaml of the scaling benchmark: it validates as the nodes load it, and its drones
are grouped into the radios intended."""
import itertools

import numpy as np
import pytest

from dandelion.drivers.config import load_crazyflies
from dandelion.hands import ONE_HAND, check_drones
from dandelion.sim.swarm_sizes import crazyflies_dict, write_crazyflies


@pytest.mark.parametrize("n, per_radio, radios", [(1, 5, 1), (3, 5, 1), (6, 5, 2), (10, 5, 2), (20, 5, 4),
                                                  (12, 3, 4)])
def test_generated_file_validates_with_the_intended_radios(tmp_path, n, per_radio, radios):
    path = write_crazyflies(n, str(tmp_path), per_radio)
    cfg = load_crazyflies(path)
    check_drones(ONE_HAND, cfg)          # every drone serves a distinct finger of the default hand
    assert [c.id for c in cfg.crazyflies] == list(range(1, n + 1))
    assert cfg.radios == tuple(range(radios))
    for r in cfg.radios:
        ids = [c.id for c in cfg.on_radio(r).crazyflies]
        assert ids == list(range(r * per_radio + 1, min(n, (r + 1) * per_radio) + 1))
    assert [c.finger for c in cfg.crazyflies[:5]] == ["thumb", "index", "middle", "ring", "little"][:n]


def test_drones_start_apart():
    pos = np.array([d["initialPosition"] for d in crazyflies_dict(20)["crazyflies"]])
    gaps = [np.linalg.norm(a - b) for a, b in itertools.combinations(pos, 2)]
    assert min(gaps) >= 0.3 - 1e-9


@pytest.mark.parametrize("n, per_radio, what", [(0, 5, "n must"), (21, 5, "at most 4"), (3, 0, "per_radio"),
                                                (True, 5, "n must")])
def test_bad_sizes_are_named(n, per_radio, what):
    with pytest.raises(ValueError, match=what):
        crazyflies_dict(n, per_radio)
