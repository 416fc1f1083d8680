"""``ratetable profile`` summary: rounding never shows an optimum on the wrong side of its bound."""

from __future__ import annotations

import numpy as np

from ratetable.cli.profile import same_decimals


def test_printed_order_is_the_true_order():
    """The issue's case: 0.309975 against 0.31 was printed '0.309975' and '0.31' (%.6g)."""
    assert same_decimals(0.309975, 0.31, 0.35) == ["0.309975", "0.310000", "0.350000"]
    rng = np.random.default_rng(5)
    for _ in range(2000):
        lo = 10 ** rng.uniform(-4, 2)
        opt = lo * (1 + rng.choice([-1, 1]) * 10 ** rng.uniform(-9, -1))
        a, b = same_decimals(opt, lo)
        assert (float(a) < float(b)) == (opt < lo) and (float(a) > float(b)) == (opt > lo), (opt, lo, a, b)
        assert len(a.split(".")[-1]) == len(b.split(".")[-1])  # one number of decimals for both
