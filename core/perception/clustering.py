"""Splitting the remaining points into separate people: grid connected components in XY.

Points are binned into square XY cells of side ``tolerance_m``; two occupied cells are linked
when they touch (8-neighbourhood), and each connected component of cells is one cluster. Two
points closer than ``tolerance_m`` always fall in the same or touching cells, so they are never
split; two points up to ``2 sqrt(2) tolerance_m`` apart may be joined. Joining two people only
enlarges their ellipse (a conservative separation), so the grid's coarseness errs on the safe
side. Clusters with fewer than ``min_points`` points are dropped as noise.

Cell keys are packed into int64, sorted to list the occupied cells, and a union-find over the
sorted keys (neighbours by binary search,
:func:`svcctl.core.perception.clustering.cell_components_kernel`) labels the cell graph, all
in one compiled call (:func:`cluster_labels_kernel`; :func:`cluster_xy_reference` is the same
with ``np.unique``). Cost O(N log N).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..compiled import jit

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_SPAN = np.int64(1 << 31)


@dataclass(frozen=True)
class Clusters:
    """Cluster labels for N points: ``labels`` (N,) in 0..n_clusters-1, or -1 for dropped
    points; clusters are numbered by decreasing size. ``sizes`` (n_clusters,) point counts."""

    labels: IntArray
    sizes: IntArray

    @property
    def n_clusters(self) -> int:
        return int(self.sizes.shape[0])

    def members(self, k: int) -> IntArray:
        """Indices of the points of cluster k."""
        out: IntArray = np.flatnonzero(self.labels == k).astype(np.int64)
        return out


def cluster_xy(points: FloatArray, tolerance_m: float, min_points: int = 1) -> Clusters:
    """Connected components of points (N, 2+) [m] on an XY grid of cell ``tolerance_m`` [m].

    Only the first two columns are used. ``min_points`` >= 1: smaller clusters get label -1.
    """
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] < 2:
        raise ValueError(f"points must have shape (N, 2) or (N, 3), got {p.shape}")
    if not tolerance_m > 0.0:
        raise ValueError(f"tolerance_m must be > 0, got {tolerance_m}")
    if min_points < 1:
        raise ValueError(f"min_points must be >= 1, got {min_points}")
    n = p.shape[0]
    if n == 0:
        return Clusters(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    labels = np.empty(n, dtype=np.int64)
    sizes = cluster_labels_kernel(
        np.ascontiguousarray(p[:, :2], dtype=np.float64), float(tolerance_m), int(_SPAN),
        int(min_points), labels,
    )  # fmt: skip
    if sizes.shape[0] == 1 and sizes[0] < 0:
        raise ValueError("points too far from the origin for the clustering grid")
    return Clusters(labels=labels, sizes=sizes)


def cluster_xy_reference(points: FloatArray, tolerance_m: float, min_points: int = 1) -> Clusters:
    """:func:`cluster_xy` in numpy (``np.unique`` over the packed cell keys, then the compiled
    union-find): the readable reference of
    :func:`svcctl.core.perception.clustering.cluster_labels_kernel`. Arguments as there,
    validated by it."""
    p = np.asarray(points)
    n = p.shape[0]
    if n == 0:
        return Clusters(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    ij = np.floor(p[:, :2] / tolerance_m).astype(np.int64)
    if np.any(np.abs(ij) >= _SPAN // 2 - 2):
        raise ValueError("points too far from the origin for the clustering grid")
    keys = ij[:, 0] * _SPAN + ij[:, 1]
    cells, inverse = np.unique(keys, return_inverse=True)
    inverse = inverse.reshape(-1)
    m = cells.shape[0]
    comp = np.empty(m, dtype=np.int64)
    n_comp = cell_components_kernel(cells, int(_SPAN), comp)
    point_comp = comp[inverse]
    counts = np.bincount(point_comp, minlength=n_comp)
    order = np.argsort(-counts, kind="stable")
    keep = order[counts[order] >= min_points]
    relabel = np.full(n_comp, -1, dtype=np.int64)
    relabel[keep] = np.arange(keep.shape[0], dtype=np.int64)
    labels = relabel[point_comp]
    return Clusters(labels=labels, sizes=counts[keep].astype(np.int64))


def cell_components_reference(cells: IntArray, span: int) -> tuple[int, IntArray]:
    """Connected components of occupied grid cells under the 8-neighbourhood, readable: the
    cells ``cells`` (M,) (sorted unique keys ``i * span + j``) searched breadth first, each new
    component started at the first cell not yet labelled, so labels 0..n-1 come in order of
    each component's first cell. Returns (n, labels (M,)).

    Compiled: :func:`cell_components_kernel` (union-find over binary searches).
    """
    where = {int(key): c for c, key in enumerate(cells)}  # key -> position
    labels = np.full(len(cells), -1, dtype=np.int64)
    n = 0
    for start in range(len(cells)):
        if labels[start] >= 0:
            continue
        labels[start] = n
        queue = [start]
        while queue:
            c = queue.pop()
            i, j = divmod(int(cells[c]), span)
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    nb = where.get((i + di) * span + (j + dj))
                    if nb is not None and labels[nb] < 0:
                        labels[nb] = n
                        queue.append(nb)
        n += 1
    return n, labels


# Compiled kernels: each transcribes the readable reference its docstring names.


@jit
def _root(parent: Any, a: int) -> int:
    """Union-find root of a, halving the path on the way."""
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@jit
def cell_components_kernel(cells: Any, span: int, comp: Any) -> int:
    """Connected components of occupied grid cells under the 8-neighbourhood.

    ``cells`` (M,) sorted unique keys ``i * span + j`` (:mod:`svcctl.core.perception.clustering`);
    neighbours are found by binary search and joined by union-find. ``comp`` (M,) gets labels
    0..n-1 numbered in order of each component's first cell (as scipy's
    ``connected_components`` numbers them); returns n. Readable reference:
    :func:`cell_components_reference`.
    """
    m = cells.shape[0]
    parent = np.arange(m)
    for c in range(m):
        i = cells[c] // span
        j = cells[c] - i * span
        for d in range(4):  # half of the 8-neighbourhood: each pair once
            di, dj = (1, 0) if d == 0 else (0, 1) if d == 1 else (1, 1) if d == 2 else (1, -1)
            key = (i + di) * span + (j + dj)
            pos = np.searchsorted(cells, key)
            if pos < m and cells[pos] == key:
                ra, rb = _root(parent, c), _root(parent, pos)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    n = 0
    label = np.full(m, -1, dtype=np.int64)
    for c in range(m):
        r = _root(parent, c)
        if label[r] < 0:
            label[r] = n
            n += 1
        comp[c] = label[r]
    return n


@jit
def cluster_labels_kernel(xy: Any, tol: float, span: int, min_points: int, labels: Any) -> Any:
    """:func:`svcctl.core.perception.clustering.cluster_xy_reference` in one compiled call:
    the same cell keys ``floor(x / tol) span + floor(y / tol)`` of the points xy (N, 2), the
    sorted unique cells and each point's cell, the components of
    :func:`cell_components_kernel`, numbered by decreasing size (ties: by first cell), those
    below ``min_points`` labelled -1. Fills ``labels`` (N,) and returns the kept sizes; a
    single -1 when a cell index reaches ``span // 2 - 2`` (too far from the origin)."""
    n = xy.shape[0]
    keys = np.empty(n, dtype=np.int64)
    limit = span // 2 - 2
    for k in range(n):
        fi = np.floor(xy[k, 0] / tol)
        fj = np.floor(xy[k, 1] / tol)
        if abs(fi) >= limit or abs(fj) >= limit:
            return np.full(1, -1, dtype=np.int64)
        keys[k] = int(fi) * span + int(fj)
    order = np.argsort(keys)
    inverse = np.empty(n, dtype=np.int64)
    cells = np.empty(n, dtype=np.int64)
    m = 0
    for a in range(n):
        key = keys[order[a]]
        if m == 0 or cells[m - 1] != key:
            cells[m] = key
            m += 1
        inverse[order[a]] = m - 1
    comp = np.empty(m, dtype=np.int64)
    n_comp = cell_components_kernel(cells[:m], span, comp)
    counts = np.zeros(n_comp, dtype=np.int64)
    for k in range(n):
        counts[comp[inverse[k]]] += 1
    # by decreasing size, ties by component number (a stable sort of -counts): unique keys
    rank = np.argsort(-counts * n_comp + np.arange(n_comp))
    relabel = np.full(n_comp, -1, dtype=np.int64)
    kept = 0
    for c in rank:
        if counts[c] >= min_points:
            relabel[c] = kept
            kept += 1
    sizes = np.empty(kept, dtype=np.int64)
    for c in range(n_comp):
        if relabel[c] >= 0:
            sizes[relabel[c]] = counts[c]
    for k in range(n):
        labels[k] = relabel[comp[inverse[k]]]
    return sizes
