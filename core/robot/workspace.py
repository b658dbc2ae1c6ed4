"""The robot side of the separation: the circle circumscribing the projected workspace.

The paper (Sec. IV) projects the robot's workspace onto the base XY plane and fits a
circumscribed circle; the separation ``d_s`` is measured from the person's ellipse to it.
:func:`workspace_circle_auto` builds that circle from the robot's capsules over sampled
configurations, with :func:`.circle.smallest_enclosing_circle`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .circle import Circle, smallest_enclosing_circle

__all__ = ["Circle", "smallest_enclosing_circle", "workspace_circle_auto"]

if TYPE_CHECKING:
    from .body import RobotBody

FloatArray = NDArray[np.float64]


def workspace_circle_auto(
    body: RobotBody, q_samples: FloatArray, *, polygon_sides: int = 64
) -> Circle:
    """The smallest circle enclosing the XY projection of the robot's body over q_samples.

    q_samples (M, n) [rad] in the profile's joint order. Each capsule (segment a-b, radius r)
    projects onto XY as the stadium ``conv(disc(a_xy, r) U disc(b_xy, r))``, so a circle encloses
    it iff it encloses both endpoint discs. Each disc is replaced by the vertices of its
    circumscribed regular ``polygon_sides``-gon (radius ``r / cos(pi / sides)``), which contains
    it: the result encloses every stadium and exceeds the exact smallest such circle by at most
    ``r_max (1 / cos(pi / sides) - 1)`` [m] (0.11 mm for the Panda's 9 cm capsules, 64 sides).
    """
    q = np.asarray(q_samples, dtype=np.float64)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[0] == 0:
        raise ValueError(f"q_samples must have shape (M, n) with M >= 1, got {q.shape}")
    if polygon_sides < 3:
        raise ValueError(f"polygon_sides must be >= 3, got {polygon_sides}")
    theta = 2.0 * math.pi * np.arange(polygon_sides) / polygon_sides
    ring = np.stack([np.cos(theta), np.sin(theta)], axis=1) / math.cos(math.pi / polygon_sides)
    centers: list[FloatArray] = []
    radii: list[FloatArray] = []
    for qi in q:
        caps = body.capsules(qi)
        centers.append(caps.a[:, :2])
        centers.append(caps.b[:, :2])
        radii.append(caps.radius)
        radii.append(caps.radius)
    c = np.concatenate(centers)  # (2 M K, 2)
    r = np.concatenate(radii)  # (2 M K,)
    pts = (c[:, None, :] + r[:, None, None] * ring[None, :, :]).reshape(-1, 2)
    return smallest_enclosing_circle(pts)
