"""Shared fixtures for the synthetic sensors: simple profiles built in memory."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from svcctl.core.config.sensor_profile import (
    SensorProfile,
    load_sensor_profile,
    parse_sensor_profile,
)


def camera_profile(**camera: Any) -> SensorProfile:
    """A small depth camera at the base origin + 2 m up, looking along base +x (optical z).

    Optical axes in the base frame: z (forward) = +x, x (right) = -y, y (down) = -z.
    """
    spec: dict[str, Any] = {
        "width_px": 160,
        "height_px": 120,
        "fov_horizontal_deg": 60.0,
        "fov_vertical_deg": 46.0,
        "range_min_m": 0.3,
        "range_max_m": 8.0,
        "noise_std_m": 0.0,
        "noise_growth_per_m": 0.0,
    }
    spec.update(camera)
    return parse_sensor_profile(
        {
            "name": "test-camera",
            "kind": "depth_camera",
            "source": "test",
            "rate_hz": 30.0,
            "t_acq_s": 0.03,
            "frame_id": "cam",
            "camera": spec,
            # R = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]] (columns: optical x, y, z in base)
            "extrinsic": {"xyz_m": [0.0, 0.0, 2.0], "quat_xyzw": [0.5, -0.5, 0.5, -0.5]},
        }
    )


@pytest.fixture
def make_camera() -> Callable[..., SensorProfile]:
    """:func:`camera_profile` with camera fields overridden by keyword."""
    return camera_profile


@pytest.fixture
def small_camera() -> SensorProfile:
    return camera_profile()


@pytest.fixture
def kinect() -> SensorProfile:
    return load_sensor_profile("kinect-v2")


@pytest.fixture
def scanner_profile() -> SensorProfile:
    return load_sensor_profile("laser-scanner")
