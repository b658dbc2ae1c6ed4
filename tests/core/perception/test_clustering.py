"""Grid connected components in XY."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import cdist

from svcctl.core.perception import cluster_xy


def test_two_blobs_and_noise() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal([1.0, 0.0, 1.0], 0.1, size=(400, 3))
    b = rng.normal([-1.0, 1.5, 1.0], 0.1, size=(200, 3))
    noise = np.array([[3.0, 3.0, 1.0], [3.05, 3.0, 1.0]])
    cl = cluster_xy(np.vstack([a, b, noise]), 0.15, min_points=5)
    assert cl.n_clusters == 2
    assert cl.sizes.tolist() == [400, 200]  # by decreasing size
    assert set(cl.labels[:400]) == {0}
    assert set(cl.labels[400:600]) == {1}
    assert set(cl.labels[600:]) == {-1}
    np.testing.assert_array_equal(cl.members(1), np.arange(400, 600))


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=1, max_size=60),
    st.floats(0.05, 1.0),
)
def test_never_splits_points_closer_than_the_tolerance(
    pts: list[tuple[float, float]], tol: float
) -> None:
    p = np.array(pts)
    cl = cluster_xy(p, tol)
    close = cdist(p, p) < tol
    _, exact = connected_components(close, directed=False)
    for i, j in zip(*np.nonzero(close), strict=True):
        assert cl.labels[i] == cl.labels[j]
    # and joins only points chained within 2 sqrt(2) tol
    loose = cdist(p, p) <= 2 * np.sqrt(2) * tol + 1e-12
    _, coarse = connected_components(loose, directed=False)
    for i, j in itertools_pairs(len(p)):
        if cl.labels[i] == cl.labels[j]:
            assert coarse[i] == coarse[j]
    assert cl.n_clusters <= len(set(exact.tolist()))


def itertools_pairs(n: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(n) for j in range(i + 1, n)]


def test_empty_and_errors() -> None:
    cl = cluster_xy(np.zeros((0, 3)), 0.1)
    assert cl.n_clusters == 0
    with pytest.raises(ValueError, match="tolerance_m must be > 0"):
        cluster_xy(np.zeros((3, 3)), 0.0)
    with pytest.raises(ValueError, match="min_points must be >= 1"):
        cluster_xy(np.zeros((3, 3)), 0.1, min_points=0)
    with pytest.raises(ValueError, match=r"shape \(N, 2\) or \(N, 3\)"):
        cluster_xy(np.zeros(3), 0.1)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(-6, 6), st.integers(-6, 6)), min_size=1, max_size=80, unique=True
    )
)
def test_cell_components_match_scipy(ij: list[tuple[int, int]]) -> None:
    from svcctl.core.perception.clustering import (
        cell_components_kernel,
        cell_components_reference,
    )

    span = 1 << 31
    pairs = np.array(sorted(ij), dtype=np.int64)  # sorted (i, j): the order of their keys
    cells = pairs[:, 0] * span + pairs[:, 1]
    assert np.all(np.diff(cells) > 0)
    comp = np.empty(cells.shape[0], dtype=np.int64)
    n = cell_components_kernel(cells, span, comp)
    ci, cj = pairs[:, 0], pairs[:, 1]
    touching = (np.abs(ci[:, None] - ci[None, :]) <= 1) & (np.abs(cj[:, None] - cj[None, :]) <= 1)
    n_ref, ref = connected_components(touching, directed=False)
    assert n == n_ref
    np.testing.assert_array_equal(comp, ref)  # numbered alike: by each component's first cell
    n_read, readable = cell_components_reference(cells, span)  # and the readable reference
    assert n_read == n
    np.testing.assert_array_equal(readable, comp)
