"""Fixtures shared by the library's tests across sub-packages."""

from __future__ import annotations

import pytest

from svcctl.core.robot.body import RobotBody
from svcctl.core.robot.profile import load_robot_profile


@pytest.fixture(scope="session")
def body() -> RobotBody:
    """The bundled Panda's body as capsules (perception's self-filter, the workspace circle)."""
    return RobotBody(load_robot_profile("franka-panda"))
