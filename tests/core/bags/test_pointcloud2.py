"""PointCloud2 decoding against a per-point ``struct.unpack`` oracle, for any field layout."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from svcctl.core.bags.messages import typestore_for
from svcctl.core.bags.pointcloud2 import (
    CloudLayoutError,
    count_valid,
    decode_xyz,
    encode_pointcloud2,
    valid_mask,
    valid_points,
)
from svcctl.core.bags.reader import open_bags

STRUCT_CODES = {1: "b", 2: "B", 3: "h", 4: "H", 5: "i", 6: "I", 7: "f", 8: "d"}
SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}


@dataclass(frozen=True)
class Field:
    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass(frozen=True)
class Cloud:
    """A stand-in PointCloud2 (the decoder reads attributes only)."""

    height: int
    width: int
    fields: list[Field]
    is_bigendian: bool
    point_step: int
    row_step: int
    data: np.ndarray | bytes
    is_dense: bool = True


def oracle_xyz(cloud: Cloud) -> np.ndarray:
    """One point at a time with ``struct.unpack``: the reference the decoder must match."""
    order = ">" if cloud.is_bigendian else "<"
    by_name = {f.name: f for f in reversed(cloud.fields)}  # the first of a name wins
    raw = bytes(cloud.data)
    out = np.empty((cloud.height, cloud.width, 3), dtype=np.float32)
    for r in range(cloud.height):
        for c in range(cloud.width):
            base = r * cloud.row_step + c * cloud.point_step
            vals = []
            for n in "xyz":
                f = by_name[n]
                (v,) = struct.unpack_from(order + STRUCT_CODES[f.datatype], raw, base + f.offset)
                with np.errstate(over="ignore"):
                    vals.append(np.float32(v))
            if not all(math.isfinite(v) for v in vals) or all(v == 0 for v in vals):
                vals = [np.float32(np.nan)] * 3
            out[r, c] = vals
    return out if cloud.height > 1 else out.reshape(-1, 3)


@st.composite
def clouds(draw: st.DrawFn) -> Cloud:
    """Random layouts: any datatype per coordinate, any order, gaps, unaligned steps, padded
    rows, either byte order, extra fields, organized or not; some points all-zero."""
    types = {n: draw(st.sampled_from(sorted(STRUCT_CODES))) for n in "xyz"}
    order = draw(st.permutations(["x", "y", "z", "intensity"]))
    fields, offset = [], 0
    for n in order:
        offset += draw(st.integers(0, 3))  # padding before the field (unaligned on purpose)
        dt = types.get(n, 2)
        fields.append(Field(n, offset, dt))
        offset += SIZES[dt]
    point_step = offset + draw(st.integers(0, 5))
    height = draw(st.integers(1, 4))
    width = draw(st.integers(0, 6))
    row_step = width * point_step + draw(st.integers(0, 7))
    size = height * row_step
    data = bytearray(draw(st.binary(min_size=size, max_size=size)))
    for r in range(height):
        for c in range(width):
            if draw(st.integers(0, 4)) == 0:  # a "no return" point: all bytes zero
                b = r * row_step + c * point_step
                data[b : b + point_step] = bytes(point_step)
    as_bytes = draw(st.booleans())
    return Cloud(
        height=height,
        width=width,
        fields=fields,
        is_bigendian=draw(st.booleans()),
        point_step=point_step,
        row_step=row_step,
        data=bytes(data) if as_bytes else np.frombuffer(bytes(data), dtype=np.uint8),
    )


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(clouds())
def test_decoder_matches_struct_oracle_for_any_layout(cloud: Cloud) -> None:
    got = decode_xyz(cloud)
    want = oracle_xyz(cloud)
    assert got.dtype == np.float32
    assert got.shape == want.shape
    np.testing.assert_array_equal(got, want)  # NaN positions must match too


@settings(max_examples=100, deadline=None)
@given(
    st.integers(1, 5),
    st.integers(1, 7),
    st.sampled_from([12, 16]),
    st.sampled_from(["ros1", "ros2-mcap"]),
    st.data(),
)
def test_encoder_then_decoder_round_trips(
    h: int, w: int, step: int, fmt: str, data: st.DataObject
) -> None:
    floats = st.floats(-100, 100, width=32, allow_subnormal=False).filter(lambda v: v != 0)
    pts = np.array(
        data.draw(st.lists(floats, min_size=h * w * 3, max_size=h * w * 3)), dtype=np.float32
    ).reshape(h, w, 3)
    if h == 1:
        pts = pts.reshape(w, 3)
    msg = encode_pointcloud2(
        pts, typestore=typestore_for(fmt), stamp_ns=5, frame_id="cam", point_step=step
    )
    assert msg.point_step == step
    assert msg.row_step == step * w
    assert msg.is_dense
    np.testing.assert_array_equal(decode_xyz(msg), pts)


def test_no_return_points_become_nan_whatever_is_dense_says() -> None:
    pts = np.array([[1, 2, 3], [0, 0, 0], [np.nan, 1, 1], [1, np.inf, 1], [0, 0, 1e-3]], np.float32)
    msg = encode_pointcloud2(pts, typestore=typestore_for("ros2-mcap"), stamp_ns=0, frame_id="f")
    msg.is_dense = True  # lies, as the Ouster driver does
    out = decode_xyz(msg)
    assert valid_mask(out).tolist() == [True, False, False, False, True]
    assert np.isnan(out[1:4]).all()
    assert count_valid(out) == 2
    np.testing.assert_array_equal(valid_points(out), pts[[0, 4]])


def test_organized_cloud_keeps_its_grid() -> None:
    pts = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3) + 1
    msg = encode_pointcloud2(pts, typestore=typestore_for("ros1"), stamp_ns=0, frame_id="f")
    assert (msg.height, msg.width) == (2, 3)
    out = decode_xyz(msg)
    assert out.shape == (2, 3, 3)
    np.testing.assert_array_equal(out, pts)
    assert valid_points(out).shape == (6, 3)


def test_empty_cloud_decodes_to_no_points() -> None:
    msg = encode_pointcloud2(
        np.zeros((0, 3)), typestore=typestore_for("ros1"), stamp_ns=0, frame_id="f"
    )
    assert decode_xyz(msg).shape == (0, 3)


def _float_cloud(**changes: object) -> Cloud:
    base = {
        "height": 1,
        "width": 2,
        "fields": [Field("x", 0, 7), Field("y", 4, 7), Field("z", 8, 7)],
        "is_bigendian": False,
        "point_step": 12,
        "row_step": 24,
        "data": np.zeros(24, np.uint8),
    }
    base.update(changes)
    return Cloud(**base)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"fields": [Field("x", 0, 7), Field("y", 4, 7)]}, r"no field z \(fields: x, y\)"),
        (
            {"fields": [Field("x", 0, 7), Field("y", 4, 7), Field("z", 8, 9)]},
            r"field z has datatype 9",
        ),
        (
            {"fields": [Field("x", 0, 7), Field("y", 4, 7), Field("z", 10, 7)]},
            r"field z \(FLOAT32 at offset 10\) does not fit in point_step 12",
        ),
        ({"row_step": 20}, r"row_step 20 is shorter than width 2 x point_step 12"),
        ({"data": np.zeros(23, np.uint8)}, r"data has 23 bytes; 1x2 points .* need 24"),
    ],
)
def test_malformed_layouts_are_named(changes: dict[str, object], match: str) -> None:
    with pytest.raises(CloudLayoutError, match=match):
        decode_xyz(_float_cloud(**changes))


def test_encoder_rejects_bad_shapes_and_steps() -> None:
    ts = typestore_for("ros1")
    with pytest.raises(ValueError, match=r"shape \(N, 3\) or \(H, W, 3\), not \(4, 2\)"):
        encode_pointcloud2(np.zeros((4, 2)), typestore=ts, stamp_ns=0, frame_id="f")
    with pytest.raises(ValueError, match="point_step must be 12 or 16, not 20"):
        encode_pointcloud2(np.zeros((4, 3)), typestore=ts, stamp_ns=0, frame_id="f", point_step=20)


def test_real_unaligned_point_step_15_matches_oracle(realbags: Path) -> None:
    with open_bags([realbags / "ros_numpy_test.bag"]) as bags:
        (m,) = list(bags.messages(["/pointcloud"]))
    assert m.msg.point_step == 15
    assert m.msg.width == 100
    np.testing.assert_array_equal(decode_xyz(m.msg), oracle_xyz(m.msg))


def test_real_ouster_zeros_match_oracle(realbags: Path) -> None:
    with open_bags([realbags / "pointcloudset_ouster_os1_points.bag"]) as bags:
        m = next(bags.messages(["/os1_cloud_node/points"]))
    assert m.msg.is_dense
    sub = Cloud(  # first 4 rows, so the per-point oracle stays quick
        height=4,
        width=m.msg.width,
        fields=m.msg.fields,
        is_bigendian=m.msg.is_bigendian,
        point_step=m.msg.point_step,
        row_step=m.msg.row_step,
        data=m.msg.data[: 4 * m.msg.row_step],
    )
    np.testing.assert_array_equal(decode_xyz(sub), oracle_xyz(sub))
    np.testing.assert_array_equal(decode_xyz(m.msg)[:4], oracle_xyz(sub))


# --- decoding at a stride (only the pixels perception keeps) ------------------------------


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(clouds(), st.integers(1, 5))
def test_a_strided_decode_is_the_full_decode_decimated(cloud: Cloud, k: int) -> None:
    """Any layout, any stride: exactly ``decode_xyz(msg)[::k, ::k]`` (NaNs included);
    an unorganized cloud (height 1) is decoded whole."""
    full = decode_xyz(cloud)
    got = decode_xyz(cloud, k)
    want = full[::k, ::k] if cloud.height > 1 else full
    assert got.dtype == np.float32
    assert got.shape == want.shape
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("k", [2, 3, 7])
def test_a_strided_decode_of_an_encoded_kinect_frame(k: int) -> None:
    """The packed float32 x, y, z layout (12 or 16 bytes a point) at the Kinect's 512 x 424,
    odd sizes on purpose (425 rows): the strided view over the message's own buffer."""
    rng = np.random.default_rng(k)
    pts = rng.uniform(-3.0, 3.0, size=(425, 512, 3)).astype(np.float32)
    pts[rng.random((425, 512)) < 0.3] = np.nan
    pts[rng.random((425, 512)) < 0.1] = 0.0
    pts[5, 7, 1] = np.inf
    for fmt, step in (("ros1", 12), ("ros2-mcap", 16)):
        msg = encode_pointcloud2(
            pts, typestore=typestore_for(fmt), stamp_ns=1, frame_id="f", point_step=step
        )
        full = decode_xyz(msg)
        got = decode_xyz(msg, k)
        assert got.shape == (-(-425 // k), -(-512 // k), 3)
        np.testing.assert_array_equal(got, full[::k, ::k])


def test_a_strided_decode_of_a_real_organized_cloud(realbags: Path) -> None:
    """The Ouster's 2048 x 64 organized cloud, point_step 48, ~85k (0, 0, 0) points."""
    with open_bags([realbags / "pointcloudset_ouster_os1_points.bag"]) as bags:
        msgs = [m.msg for m in bags.messages(["/os1_cloud_node/points"])]
    assert len(msgs) == 2
    assert msgs[0].height == 64
    for msg in msgs:
        full = decode_xyz(msg)
        for k in (2, 3, 4):
            np.testing.assert_array_equal(decode_xyz(msg, k), full[::k, ::k])


@pytest.mark.parametrize("shift", [1, 2, 3])
@pytest.mark.parametrize(("x_at", "step", "pad"), [(0, 12, 0), (0, 16, 3), (4, 20, 4), (8, 24, 1)])
def test_packed_points_at_an_unaligned_address_decode_as_the_oracle(
    shift: int, x_at: int, step: int, pad: int
) -> None:
    """Packed float32 x, y, z whose data starts at an odd address (ROS 1 hands out its message
    buffers so): the rows read are copied to an aligned buffer first; every stride."""
    rng = np.random.default_rng(shift * 100 + step)
    h, w = 7, 9
    row = w * step + pad
    raw = np.zeros(h * row + shift, dtype=np.uint8)
    data = raw[shift:]
    data[:] = rng.integers(0, 256, size=data.size)
    pts = rng.uniform(-3.0, 3.0, size=(h, w, 3)).astype("<f4")
    pts[rng.random((h, w)) < 0.2] = np.nan
    pts[rng.random((h, w)) < 0.1] = 0.0
    for r in range(h):
        for c in range(w):
            b = r * row + c * step + x_at
            data[b : b + 12] = pts[r, c].view(np.uint8)
    fields = [Field("x", x_at, 7), Field("y", x_at + 4, 7), Field("z", x_at + 8, 7)]
    cloud = Cloud(h, w, fields, False, step, row, data)
    want = oracle_xyz(cloud)
    for k in (1, 2, 3):
        np.testing.assert_array_equal(decode_xyz(cloud, k), want[::k, ::k])


def test_a_stride_below_one_is_refused() -> None:
    with pytest.raises(ValueError, match="stride must be >= 1, not 0"):
        decode_xyz(_float_cloud(), 0)
