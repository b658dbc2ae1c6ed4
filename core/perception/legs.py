"""Legs: a scan at leg height sees a person as one or two leg clusters.

The rule (:func:`group_legs`), applied to the clusters of one frame:

1. a cluster is *leg-sized* when its points span at most ``leg_width_max_m`` (0.30 m: a shin
   seen from one side is 0.10-0.15 m wide; two legs together, or a table, are wider);
2. leg-sized clusters are paired greedily by increasing distance between their centroids, as
   long as that distance is at most ``step_length_max_m`` (0.8 m: the largest spread of the
   two ankles of a walking adult, the pairing distance of the leg_tracker package); each
   cluster is in at most one pair;
3. each pair is one person; every other cluster (an unpaired leg, or a wider cluster) is one
   person too;
4. a person's footprint is the minimum-area enclosing ellipse of its points and of a disc of
   radius ``torso_radius_m`` (0.20 m: about half an adult's chest depth plus margin) around the
   middle of its legs (of its centroid when unpaired), so that it contains both legs and the
   body between and above them. The disc enters the fit as the vertices of a regular polygon
   circumscribed about it (:data:`DISC_VERTICES` of them), so the ellipse contains the disc.

Two people whose legs are paired across them give one larger and two single-leg footprints:
every leg stays inside some footprint, and a larger footprint is only conservative.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..config.sensor_profile import LegSettings

if TYPE_CHECKING:
    from .clustering import Clusters

FloatArray = NDArray[np.float64]

__all__ = [
    "DISC_VERTICES",
    "LegSettings",
    "cluster_members",
    "disc_points",
    "group_legs",
    "pair_legs",
]

#: Vertices of the polygon circumscribed about the torso disc.
DISC_VERTICES = 12


def disc_points(center_xy: FloatArray, radius_m: float) -> FloatArray:
    """Vertices (DISC_VERTICES, 2) of a regular polygon circumscribed about the disc."""
    k = np.arange(DISC_VERTICES, dtype=np.float64)
    a = 2.0 * math.pi * k / DISC_VERTICES
    r = radius_m / math.cos(math.pi / DISC_VERTICES)
    return np.column_stack((center_xy[0] + r * np.cos(a), center_xy[1] + r * np.sin(a)))


def _span_m(xy: FloatArray) -> float:
    """Largest distance between two of the points [m] (brute force: a leg has few points)."""
    if xy.shape[0] < 2:
        return 0.0
    if xy.shape[0] > 400:  # not a leg anyway: its bounding box's diagonal bounds the span
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        return float(np.hypot(*(hi - lo)))
    d = xy[:, None, :] - xy[None, :, :]
    return float(np.sqrt((d**2).sum(axis=2).max()))


def pair_legs(
    centroids: FloatArray, leg_sized: NDArray[np.bool_], step_m: float
) -> list[list[int]]:
    """Groups of cluster indices: greedy pairs of leg-sized clusters (rule 2), then singles."""
    n = centroids.shape[0]
    legs = [int(k) for k in np.flatnonzero(leg_sized)]
    pairs: list[tuple[float, int, int]] = []
    for a_i, a in enumerate(legs):
        for b in legs[a_i + 1 :]:
            d = float(np.hypot(*(centroids[a] - centroids[b])))
            if d <= step_m:
                pairs.append((d, a, b))
    pairs.sort()
    used = np.zeros(n, dtype=bool)
    groups: list[list[int]] = []
    for _, i, j in pairs:
        if not used[i] and not used[j]:
            used[i] = used[j] = True
            groups.append([i, j])
    groups.extend([k] for k in range(n) if not used[k])
    return groups


def cluster_members(points: FloatArray, clusters: Clusters) -> list[FloatArray]:
    """The points (K, 3) of each cluster, in the clusters' order (by decreasing size)."""
    if not clusters.n_clusters:
        return []
    order = np.argsort(clusters.labels, kind="stable")
    bounds = np.searchsorted(clusters.labels[order], np.arange(clusters.n_clusters + 1))
    return [points[order[bounds[k] : bounds[k + 1]]] for k in range(clusters.n_clusters)]


def group_legs(
    members: Sequence[FloatArray], legs: LegSettings | None
) -> Iterator[tuple[FloatArray, FloatArray, int]]:
    """Per person: (its points (K, 3), the body points (M, 2) its ellipse must also enclose,
    legs paired).

    Without ``legs`` every cluster is a person with no body points (legs 0); with it, the
    module docstring's rule (legs 1 or 2 for leg-sized clusters, else 0).
    """
    none = np.zeros((0, 2))
    if legs is None:
        for m in members:
            yield m, none, 0
        return
    if not members:
        return
    centroids = np.array([m[:, :2].mean(axis=0) for m in members])
    leg_sized = np.array([_span_m(m[:, :2]) <= legs.leg_width_max_m for m in members])
    for group in pair_legs(centroids, leg_sized, legs.step_length_max_m):
        pts = members[group[0]] if len(group) == 1 else np.vstack([members[k] for k in group])
        body = none
        if legs.torso_radius_m > 0.0:
            body = disc_points(centroids[group].mean(axis=0), legs.torso_radius_m)
        yield pts, body, sum(1 for k in group if leg_sized[k])
