"""The holdability check's kept steady states (profiles/limits.py): per model parameters and rate, the
decisions and figures of a fresh evaluation."""

from __future__ import annotations

import numpy as np
import pytest

from ratetable.profiles import InfeasibleProfileError, Limits
from ratetable.profiles import limits as L
from ratetable.profiles.inverse import steady_state


def test_kept_steady_state_is_a_fresh_one_per_parameters_and_rate(plant):
    lim = Limits.from_plant(plant)
    weak = plant.with_params({"kt": plant.param("kt") / 400})  # the same friction needs 400x the current
    for p in (plant, weak):
        for w in (0.0, 0.7, -2.5):
            ss = steady_state(p, w, L.angle_grid())
            fresh = (float(np.nanmax(np.abs(ss.i))), bool(np.all(ss.ok)), float(np.max(np.abs(ss.v))))
            np.testing.assert_equal(L._holding(p, w), fresh)  # NaN voltage where out of reach
            np.testing.assert_equal(L._holding(p, w), fresh)  # and again, from the cache
    L.check_rate_holdable(plant, lim, 0.7)
    # the weak motor's rate is refused, first and second time, though the strong one's passed just before
    for _ in range(2):
        with pytest.raises(InfeasibleProfileError, match="current"):
            L.check_rate_holdable(weak, lim, 0.7)
    assert len(L._HOLD_CACHE) <= L.HOLD_CACHE_SIZE
