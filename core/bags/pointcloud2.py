"""``sensor_msgs/PointCloud2`` to xyz and back, for any field layout, without per-point Python.

A PointCloud2 is ``height`` rows of ``width`` points; point ``(r, c)`` starts at byte
``r * row_step + c * point_step`` of ``data``, and field ``f`` of it at ``+ f.offset``, stored
as ``f.datatype`` (INT8 .. FLOAT64) in the byte order ``is_bigendian`` says. Decoding builds a
numpy structured dtype for x, y, z at their offsets and lays it over ``data`` with those two
strides, so padding, unaligned ``point_step`` (e.g. 15), ``row_step`` padding and big-endian
data cost nothing extra.

Points without a return are NaN in the output, whatever ``is_dense`` claims: any coordinate
NaN or +-Inf, and the exact ``(0, 0, 0)`` many drivers (Ouster) write for "no return". An
organized cloud (``height > 1``) keeps its ``(H, W, 3)`` shape so pixel neighbourhoods survive.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt

from ..compiled import jit
from .messages import POINTCLOUD2, make_header

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

#: ``sensor_msgs/PointField`` datatype constants -> numpy type codes (byte order added later).
POINTFIELD_DTYPES: dict[int, str] = {
    1: "i1",  # INT8
    2: "u1",  # UINT8
    3: "i2",  # INT16
    4: "u2",  # UINT16
    5: "i4",  # INT32
    6: "u4",  # UINT32
    7: "f4",  # FLOAT32
    8: "f8",  # FLOAT64
}
POINTFIELD_NAMES: dict[int, str] = {
    1: "INT8",
    2: "UINT8",
    3: "INT16",
    4: "UINT16",
    5: "INT32",
    6: "UINT32",
    7: "FLOAT32",
    8: "FLOAT64",
}
FLOAT32 = 7

Points = npt.NDArray[np.float32]


class CloudLayoutError(ValueError):
    """A PointCloud2 whose fields, steps or data length do not describe a readable cloud."""


class PointFieldLike(Protocol):
    """The parts of ``sensor_msgs/PointField`` the decoder reads."""

    @property
    def name(self) -> str: ...
    @property
    def offset(self) -> int: ...
    @property
    def datatype(self) -> int: ...


class PointCloud2Like(Protocol):
    """The parts of ``sensor_msgs/PointCloud2`` the decoder reads (any typestore's class)."""

    @property
    def height(self) -> int: ...
    @property
    def width(self) -> int: ...
    @property
    def fields(self) -> Sequence[PointFieldLike]: ...
    @property
    def is_bigendian(self) -> bool: ...
    @property
    def point_step(self) -> int: ...
    @property
    def row_step(self) -> int: ...
    @property
    def data(self) -> npt.NDArray[np.uint8] | bytes: ...


def xyz_dtype(
    fields: Sequence[PointFieldLike], point_step: int, is_bigendian: bool
) -> np.dtype[Any]:
    """The structured dtype of fields x, y, z at their offsets (itemsize: the end of the last).

    Raises:
        CloudLayoutError: a field is missing, has an unknown datatype, or ends past
            ``point_step``.
    """
    layout = tuple((str(f.name), int(f.offset), int(f.datatype)) for f in fields)
    return _xyz_dtype(layout, int(point_step), bool(is_bigendian))


@lru_cache(maxsize=64)
def _xyz_dtype(
    layout: tuple[tuple[str, int, int], ...], point_step: int, is_bigendian: bool
) -> np.dtype[Any]:
    """:func:`xyz_dtype` of the fields' (name, offset, datatype), cached: a topic's clouds
    share one layout."""
    first: dict[str, tuple[str, int, int]] = {}
    for f in layout:
        first.setdefault(f[0], f)  # like PCL, the first field of a name wins
    missing = [n for n in ("x", "y", "z") if n not in first]
    if missing:
        have = ", ".join(f[0] for f in layout) or "none"
        raise CloudLayoutError(f"PointCloud2 has no field {', '.join(missing)} (fields: {have})")
    order = ">" if is_bigendian else "<"
    formats: list[np.dtype[Any]] = []
    offsets: list[int] = []
    for n in ("x", "y", "z"):
        _, offset, datatype = first[n]
        code = POINTFIELD_DTYPES.get(datatype)
        if code is None:
            raise CloudLayoutError(
                f"PointCloud2 field {n} has datatype {datatype}; expected 1-8 (INT8..FLOAT64)"
            )
        dt = np.dtype(order + code)
        if offset < 0 or offset + dt.itemsize > point_step:
            raise CloudLayoutError(
                f"PointCloud2 field {n} ({POINTFIELD_NAMES[datatype]} at offset {offset}) "
                f"does not fit in point_step {point_step}"
            )
        formats.append(dt)
        offsets.append(offset)
    itemsize = max(o + dt.itemsize for o, dt in zip(offsets, formats, strict=True))
    return np.dtype(
        {"names": ["x", "y", "z"], "formats": formats, "offsets": offsets, "itemsize": itemsize}
    )


def decode_xyz(msg: PointCloud2Like, stride: int = 1) -> Points:
    """The cloud's points as float32 xyz [m]: ``(H, W, 3)`` if ``height > 1``, else ``(W, 3)``.

    Points without a return (any coordinate NaN/Inf, or exactly ``(0, 0, 0)``) are all-NaN
    rows, kept in place: use :func:`valid_mask` / :func:`valid_points` to drop them.

    ``stride`` k (organized clouds only; an unorganized cloud is decoded whole): decode only
    every k-th row and column, ``(ceil(H / k), ceil(W / k), 3)``, exactly
    ``decode_xyz(msg)[::k, ::k]`` without reading the skipped points (the structured view's
    strides become ``k * row_step`` and ``k * point_step``).

    Raises:
        CloudLayoutError: fields, steps and data length that do not describe a cloud.
        ValueError: ``stride < 1``.

    Compiled: :func:`decode_xyz_kernel`, :func:`decode_xyz_bytes_kernel`.
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, not {stride}")
    h, w = int(msg.height), int(msg.width)
    step, row = int(msg.point_step), int(msg.row_step)
    dtype = xyz_dtype(msg.fields, step, bool(msg.is_bigendian))
    k = stride if h > 1 else 1
    h_out, w_out = -(-h // k), -(-w // k)
    shape: tuple[int, ...] = (h_out, w_out, 3) if h > 1 else (h * w, 3)
    if h == 0 or w == 0:
        return np.empty(shape, dtype=np.float32)
    if row < w * step:
        raise CloudLayoutError(
            f"PointCloud2 row_step {row} is shorter than width {w} x point_step {step}"
        )
    raw = msg.data
    buf = (
        np.frombuffer(raw, dtype=np.uint8)
        if isinstance(raw, bytes | bytearray | memoryview)
        else np.ascontiguousarray(raw, dtype=np.uint8).reshape(-1)
    )
    need = (h - 1) * row + (w - 1) * step + dtype.itemsize
    if buf.size < need:
        raise CloudLayoutError(
            f"PointCloud2 data has {buf.size} bytes; {h}x{w} points with point_step {step} and "
            f"row_step {row} need {need}"
        )
    strides = (k * row, k * step)
    fields: dict[str, Any] = dict(dtype.fields or {})
    offsets = [int(fields[n][1]) for n in ("x", "y", "z")]
    packed = all(fields[n][0] == np.dtype(np.float32) for n in ("x", "y", "z"))
    if packed and offsets[1:] == [offsets[0] + 4, offsets[0] + 8]:
        # native float32 x, y, z side by side (the usual layout): one strided copy
        view = np.ndarray(
            shape=(h_out, w_out, 3),
            dtype=np.float32,
            buffer=buf,
            offset=offsets[0],
            strides=(*strides, 4),
        )
        out = np.empty((h_out, w_out, 3), dtype=np.float32)
        # copy and mark the no-return points in one compiled pass
        if view.flags.aligned:
            decode_xyz_kernel(view, out)
            return out.reshape(shape)
        if offsets[0] % 4 == 0 and strides[1] % 4 == 0:
            # e.g. ROS 1, whose data sits at any offset: the rows read copied to an aligned
            # buffer first (one memcpy each, ~2.5x faster than reading bytes for a Kinect cloud)
            span = (w_out - 1) * strides[1] + offsets[0] + 12  # the bytes of a row read
            rows = np.ndarray((h_out, span), np.uint8, buffer=buf, strides=(strides[0], 1))
            aligned = np.empty((h_out, -(-span // 4) * 4), dtype=np.uint8)
            aligned[:, :span] = rows
            view = np.ndarray(
                shape=(h_out, w_out, 3), dtype=np.float32, buffer=aligned,
                offset=offsets[0], strides=(aligned.shape[1], strides[1], 4),
            )  # fmt: skip
            decode_xyz_kernel(view, out)
            return out.reshape(shape)
        if sys.byteorder == "little":  # an odd offset or point step: read byte by byte
            decode_xyz_bytes_kernel(buf, offsets[0], strides[0], strides[1], out)
            return out.reshape(shape)
        out[...] = view
    else:
        rec = np.ndarray(shape=(h_out, w_out), dtype=dtype, buffer=buf, offset=0, strides=strides)
        out = np.empty((h_out, w_out, 3), dtype=np.float32)
        with np.errstate(over="ignore", invalid="ignore"):  # float64 beyond float32: inf, NaN
            for i, n in enumerate(("x", "y", "z")):
                out[..., i] = rec[n]
    x, y, z = out[..., 0], out[..., 1], out[..., 2]
    no_return = ~(np.isfinite(x) & np.isfinite(y) & np.isfinite(z))
    no_return |= (x == 0.0) & (y == 0.0) & (z == 0.0)
    for column in (x, y, z):
        column[no_return] = np.nan
    return out.reshape(shape)


def valid_mask(points: npt.NDArray[np.floating[Any]]) -> npt.NDArray[np.bool_]:
    """Which points are real returns (all three coordinates finite); shape ``points.shape[:-1]``."""
    mask: npt.NDArray[np.bool_] = np.isfinite(points).all(axis=-1)
    return mask


def count_valid(points: npt.NDArray[np.floating[Any]]) -> int:
    """How many points are real returns (decoded no-return points are NaN)."""
    return int(np.count_nonzero(valid_mask(points)))


def valid_points(points: npt.NDArray[np.floating[Any]]) -> Points:
    """The real returns as a flat ``(M, 3)`` float32 array (organized layout dropped)."""
    flat = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    return flat[valid_mask(flat)]


def encode_pointcloud2(
    points: npt.ArrayLike,
    *,
    typestore: Typestore,
    stamp_ns: int,
    frame_id: str,
    point_step: int = 16,
) -> Any:
    """A ``sensor_msgs/msg/PointCloud2`` of ``typestore`` holding ``points`` [m].

    ``points`` is ``(N, 3)`` (an unorganized cloud, ``height = 1``) or ``(H, W, 3)`` (organized).
    Fields x, y, z are little-endian FLOAT32 at offsets 0, 4, 8; ``point_step`` is 16 (4 bytes
    of zero padding, the PCL layout) or 12. ``is_dense`` is true iff every coordinate is finite.

    Raises:
        ValueError: a shape other than ``(N, 3)`` / ``(H, W, 3)``, or another point_step.
    """
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim == 2 and pts.shape[1] == 3:
        h, w = 1, pts.shape[0]
    elif pts.ndim == 3 and pts.shape[2] == 3:
        h, w = pts.shape[0], pts.shape[1]
    else:
        raise ValueError(f"points must have shape (N, 3) or (H, W, 3), not {pts.shape}")
    if point_step not in (12, 16):
        raise ValueError(f"point_step must be 12 or 16, not {point_step}")
    packed = np.zeros((h, w, point_step // 4), dtype="<f4")
    packed[..., :3] = pts.reshape(h, w, 3)
    point_field = typestore.types["sensor_msgs/msg/PointField"]
    fields = [
        point_field(name=n, offset=4 * i, datatype=FLOAT32, count=1)
        for i, n in enumerate(("x", "y", "z"))
    ]
    return typestore.types[POINTCLOUD2](
        header=make_header(typestore, stamp_ns, frame_id),
        height=h,
        width=w,
        fields=fields,
        is_bigendian=False,
        point_step=point_step,
        row_step=point_step * w,
        data=packed.reshape(-1).view(np.uint8),
        is_dense=bool(np.isfinite(pts).all()),
    )


# Compiled kernels: each transcribes the readable reference its docstring names.


@jit
def _store_point(out: Any, i: int, j: int, x: float, y: float, z: float) -> None:
    """``out[i, j] = (x, y, z)``, or all-NaN for a point without a return (a coordinate
    NaN/Inf, or exactly (0, 0, 0)), as :func:`svcctl.core.bags.pointcloud2.decode_xyz` marks it."""
    if (
        math.isfinite(x)
        and math.isfinite(y)
        and math.isfinite(z)
        and not (x == 0.0 and y == 0.0 and z == 0.0)
    ):
        out[i, j, 0], out[i, j, 1], out[i, j, 2] = x, y, z
    else:
        nan = np.float32(np.nan)
        out[i, j, 0], out[i, j, 1], out[i, j, 2] = nan, nan, nan


@jit
def decode_xyz_kernel(view: Any, out: Any) -> None:
    """:func:`svcctl.core.bags.pointcloud2.decode_xyz`'s packed float32 path in one pass:
    copy the (strided) view (H, W, 3) into ``out`` (H, W, 3), no-return points all-NaN
    (:func:`_store_point`)."""
    for i in range(view.shape[0]):
        for j in range(view.shape[1]):
            x, y, z = view[i, j, 0], view[i, j, 1], view[i, j, 2]
            _store_point(out, i, j, x, y, z)


@jit
def decode_xyz_bytes_kernel(buf: Any, offset: int, row_stride: int, point_stride: int,
                            out: Any) -> None:  # fmt: skip
    """:func:`decode_xyz`'s packed float32 path like :func:`decode_xyz_kernel`, reading little-endian float32 x, y, z straight from the message
    bytes ``buf`` (uint8): point (i, j) starts at ``offset + i * row_stride + j * point_stride``.
    Each coordinate is assembled from its four bytes, so the buffer may have any alignment (ROS 1
    messages place ``data`` at arbitrary offsets). For little-endian machines."""
    word = np.empty(3, dtype=np.uint32)
    xyz = word.view(np.float32)
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            o = offset + i * row_stride + j * point_stride
            for c in range(3):
                b = o + 4 * c
                word[c] = (
                    np.uint32(buf[b])
                    | (np.uint32(buf[b + 1]) << np.uint32(8))
                    | (np.uint32(buf[b + 2]) << np.uint32(16))
                    | (np.uint32(buf[b + 3]) << np.uint32(24))
                )
            x, y, z = xyz[0], xyz[1], xyz[2]
            _store_point(out, i, j, x, y, z)
