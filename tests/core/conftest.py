"""Fixtures shared by the library's tests across sub-packages."""

from __future__ import annotations

from pathlib import Path

import pytest
from support import cylinder_script

from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.robot.body import RobotBody
from svcctl.core.robot.profile import load_robot_profile
from svcctl.core.run.simulation import SimulationOutcome, run_pipeline


@pytest.fixture(scope="session")
def body() -> RobotBody:
    """The bundled Panda's body as capsules (perception's self-filter, the workspace circle)."""
    return RobotBody(load_robot_profile("franka-panda"))


@pytest.fixture
def short_script(tmp_path: Path) -> str:
    """A 1.5 s approach to 0.9 m (a cylinder person): short runs that still brake
    (tests/core/test_api.py, tests/core/report/test_mcap.py)."""
    script = tmp_path / "walk.toml"
    script.write_text(cylinder_script("walk", 1.5, [(0.0, (1.2, 0.3)), (1.0, (0.9, 0.3))]))
    return str(script)


@pytest.fixture(scope="session")
def default_run() -> SimulationOutcome:
    """The bundled default pipeline's run (the paper's experiment), built once for every test
    that reads it (tests/core/run/test_simulation.py, tests/core/report/test_paper_figures.py);
    read-only."""
    return run_pipeline(resolve_pipeline(None))
