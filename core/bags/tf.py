"""A tf tree from ``/tf_static`` and ``/tf``: homogeneous transforms between named frames.

Each ``geometry_msgs/TransformStamped`` gives ``T_parent_child`` (4x4): a point ``p_c`` in the
child frame is ``p_p = T_parent_child @ [p_c; 1]`` in the parent frame, with
``T = [[R(q), t], [0, 1]]`` from the translation ``t`` [m] and the unit quaternion
``q = (x, y, z, w)``. A lookup chains the edges up to a common root:
``T_target_source = inv(T_root_target) @ T_root_source``.

Static edges hold one transform; dynamic edges keep every sample and a lookup at ``t_s`` takes
the latest sample stamped at or before ``t_s`` (no interpolation, no extrapolation), or the
latest of all when ``t_s`` is None. Frame ids are normalised: ``/map`` and ``map`` are one frame.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from .failures import bag_error
from .messages import normalise_frame, stamp_seconds

Matrix4 = npt.NDArray[np.float64]


def transform_matrix(translation: npt.ArrayLike, quaternion_xyzw: npt.ArrayLike) -> Matrix4:
    """``T = [[R(q), t], [0, 1]]`` (4x4) from ``t`` [m] (3,) and ``q = (x, y, z, w)`` (4,).

    The quaternion is normalised first; a zero quaternion is rejected.

    Raises:
        ValueError: shapes other than (3,) and (4,), or a zero or non-finite quaternion.
    """
    t = np.asarray(translation, dtype=np.float64)
    q = np.asarray(quaternion_xyzw, dtype=np.float64)
    if t.shape != (3,) or q.shape != (4,):
        raise ValueError(f"translation must be (3,) and quaternion (4,), not {t.shape}, {q.shape}")
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm) or norm < 1e-12 or not np.isfinite(t).all():
        raise ValueError(f"transform with translation {t.tolist()} and quaternion {q.tolist()}")
    x, y, z, w = q / norm
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = t
    return T


def matrix_to_quaternion(T: Matrix4) -> npt.NDArray[np.float64]:
    """The unit quaternion ``(x, y, z, w)``, ``w >= 0``, of the rotation block of ``T`` (4x4 or
    3x3), by Shepperd's method (stable for every rotation)."""
    R = np.asarray(T, dtype=np.float64)[:3, :3]
    trace = float(np.trace(R))
    diag = np.diag(R)
    k = int(np.argmax(diag))
    if trace >= diag[k]:
        w = 0.5 * np.sqrt(1.0 + trace)
        q = [(R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
             (R[1, 0] - R[0, 1]) / (4 * w), w]  # fmt: skip
    else:
        i, j, m = k, (k + 1) % 3, (k + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[m, m])
        v = np.empty(3)
        v[i] = 0.25 * s
        v[j] = (R[j, i] + R[i, j]) / s
        v[m] = (R[m, i] + R[i, m]) / s
        q = [v[0], v[1], v[2], (R[m, j] - R[j, m]) / s]
    out = np.asarray(q, dtype=np.float64)
    out /= np.linalg.norm(out)
    return -out if out[3] < 0 else out


def invert_transform(T: Matrix4) -> Matrix4:
    """``inv(T) = [[R^T, -R^T t], [0, 1]]`` for a rigid 4x4 transform."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


@dataclass
class _Edge:
    """``T_parent_child`` over time: one sample if static, time-sorted samples if dynamic."""

    parent: str
    static: bool
    times: list[float] = field(default_factory=list)
    transforms: list[Matrix4] = field(default_factory=list)

    def add(self, t_s: float, T: Matrix4) -> None:
        i = bisect_right(self.times, t_s)
        self.times.insert(i, t_s)
        self.transforms.insert(i, T)


class TfTree:
    """Frames and the transforms between them, as recorded on ``/tf_static`` and ``/tf``.

    ``source`` names where the transforms came from (the bag files) for error messages.
    """

    def __init__(self, source: str | None = None) -> None:
        self.source = source
        self._static: dict[str, _Edge] = {}
        self._dynamic: dict[str, _Edge] = {}

    def add(
        self, parent: str, child: str, T_parent_child: Matrix4, *, t_s: float, static: bool
    ) -> None:
        """Record ``T_parent_child`` stamped ``t_s`` [s]; a static edge keeps only the last one.

        A child re-parented by a later message keeps the new parent only (as tf2 does).
        """
        parent, child = normalise_frame(parent), normalise_frame(child)
        T = np.asarray(T_parent_child, dtype=np.float64).reshape(4, 4)
        if static:
            self._static[child] = _Edge(parent, True, [t_s], [T])
            return
        edge = self._dynamic.get(child)
        if edge is None or edge.parent != parent:
            edge = self._dynamic[child] = _Edge(parent, False)
        edge.add(t_s, T)

    def add_message(self, msg: Any, *, static: bool) -> None:
        """Record every transform of a ``tf2_msgs/TFMessage`` (or legacy ``tf/tfMessage``).

        Raises:
            ValueError: a transform with a zero or non-finite quaternion or translation.
        """
        for ts in msg.transforms:
            tr, rot = ts.transform.translation, ts.transform.rotation
            T = transform_matrix([tr.x, tr.y, tr.z], [rot.x, rot.y, rot.z, rot.w])
            self.add(
                ts.header.frame_id,
                ts.child_frame_id,
                T,
                t_s=stamp_seconds(ts.header.stamp),
                static=static,
            )

    def frames(self) -> list[str]:
        """Every frame named in the tree, sorted."""
        names = set(self._static) | set(self._dynamic)
        names |= {e.parent for e in self._static.values()}
        names |= {e.parent for e in self._dynamic.values()}
        return sorted(names)

    def __len__(self) -> int:
        """The number of edges (child frames with a parent)."""
        return len(set(self._static) | set(self._dynamic))

    def _edge_transform(self, child: str, edge: _Edge, t_s: float | None) -> Matrix4:
        if edge.static or t_s is None:
            return edge.transforms[-1]
        i = bisect_right(edge.times, t_s + 1e-9)
        if i == 0:
            raise bag_error(
                self.source,
                f"no transform {edge.parent} -> {child} at or before t = {t_s:.6f} s "
                f"(the first is stamped {edge.times[0]:.6f} s)",
            )
        return edge.transforms[i - 1]

    def _chain_to_root(self, frame: str, t_s: float | None) -> tuple[list[str], Matrix4]:
        """The frames from ``frame`` up to its root, and ``T_root_frame``."""
        chain = [frame]
        T = np.eye(4)
        while True:
            child = chain[-1]
            edge = self._static.get(child) or self._dynamic.get(child)
            if edge is None:
                return chain, T
            if edge.parent in chain:
                loop = " -> ".join([*chain, edge.parent])
                raise bag_error(self.source, f"tf frames form a loop: {loop}")
            T = self._edge_transform(child, edge, t_s) @ T
            chain.append(edge.parent)

    def lookup(self, target: str, source: str, t_s: float | None = None) -> Matrix4:
        """``T_target_source`` (4x4): maps points in ``source`` to ``target`` at time ``t_s`` [s].

        Static transforms hold at any time; a dynamic one is its latest sample at or before
        ``t_s`` (or its latest at all when ``t_s`` is None).

        Raises:
            BagError: a frame the tree does not know, frames that do not connect, or no
                dynamic sample at or before ``t_s``; the message lists the known frames.
        """
        target, source = normalise_frame(target), normalise_frame(source)
        if target == source:
            return np.eye(4)
        known = self.frames()
        listing = ", ".join(known) if known else "none: no /tf or /tf_static transforms"
        for name in (target, source):
            if name not in known:
                raise bag_error(
                    self.source, f"frame {name!r} is not in the tf tree (known frames: {listing})"
                )
        chain_t, T_root_target = self._chain_to_root(target, t_s)
        chain_s, T_root_source = self._chain_to_root(source, t_s)
        if chain_t[-1] != chain_s[-1]:
            raise bag_error(
                self.source,
                f"frames {target!r} and {source!r} are not connected: {target!r} is under "
                f"{chain_t[-1]!r}, {source!r} under {chain_s[-1]!r} (known frames: {listing})",
            )
        return invert_transform(T_root_target) @ T_root_source
