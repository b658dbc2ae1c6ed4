"""The per-frame normal source: unit normal values, fresh each frame, seeded."""

from __future__ import annotations

import numpy as np
import pytest

from svcctl.core.sensing.noise import NormalSource


def test_draws_are_standard_normal_and_uncorrelated_between_frames() -> None:
    src = NormalSource(seed=1, n=50_000)
    x, y = src.draw(), src.draw()
    assert x.shape == (50_000,)
    assert x.dtype == np.float32
    assert abs(float(x.mean())) < 0.02
    assert float(x.std()) == pytest.approx(1.0, abs=0.02)
    assert abs(float(np.corrcoef(x, y)[0, 1])) < 0.02
    # Tail share of a normal: P(|x| > 2) = 0.0455.
    assert float(np.mean(np.abs(x) > 2.0)) == pytest.approx(0.0455, abs=0.005)


def test_seeded() -> None:
    a, b = NormalSource(seed=4, n=1000), NormalSource(seed=4, n=1000)
    np.testing.assert_array_equal(a.draw(), b.draw())
    assert not np.array_equal(NormalSource(seed=5, n=1000).draw(), NormalSource(4, 1000).draw())
