"""The finite stand-ins the nodes publish instead of NaN/Inf (dandelion.core.sentinels)."""
import math

import numpy as np

from dandelion.core.sentinels import AGE_CAP_S, UNKNOWN, finite_age, finite_or, finite_vec


def test_scalars_and_ages():
    assert finite_or(2.5) == 2.5 and finite_or(math.nan) == UNKNOWN == -1.0
    assert finite_or(math.inf, 0.0) == 0.0 and finite_or(-math.inf) == UNKNOWN
    assert finite_age(0.3) == 0.3 and finite_age(math.inf) == AGE_CAP_S and finite_age(math.nan) == AGE_CAP_S


def test_vectors_are_copied_and_finite():
    v = np.array([1.0, math.nan, -math.inf])
    out = finite_vec(v)
    assert out.tolist() == [1.0, 0.0, 0.0] and math.isnan(v[1])  # the input is untouched
    assert finite_vec([math.inf], 7.0).tolist() == [7.0]
