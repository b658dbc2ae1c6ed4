"""The synthetic world: rendered scenes through perception, and the ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.robot.workspace import Circle
from svcctl.core.sensing.human import CylinderHuman
from svcctl.core.sensing.synthetic import GroundTruth, RenderedSource

CIRCLE = Circle((0.28, 0.0), 0.46)


@pytest.mark.parametrize("render_decimated", [True, False])
@pytest.mark.parametrize("sensor", ["kinect-v2", "laser-scanner"])
def test_the_robot_alone_in_view_is_nobody(sensor: str, render_decimated: bool) -> None:
    """Issue #4: a rendered scene with the robot in view and no person: the self-filter works."""
    r = resolve_pipeline(
        None, {"sensor": sensor, "perception": {"render_decimated": render_decimated}}
    )
    src = RenderedSource(r, None, CIRCLE, seed=0)
    lim = r.robot.arrays()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(lim.q_min + 0.2, lim.q_max - 0.2)
        reading = src.read(0.0, q)
        assert reading.extra["people"] == 0
        # nobody: what is left is the floor the sensor does not observe (issue 13)
        assert reading.extra["raw_separation_m"] == reading.extra["unobserved_separation_m"]
        assert reading.valid


def test_a_person_in_view_is_seen_and_never_closer_than_the_truth_allows() -> None:
    r = resolve_pipeline(None)
    spec = r.scenario.human
    assert spec is not None
    human = CylinderHuman(spec)
    src = RenderedSource(r, human, CIRCLE, seed=0)
    truth = GroundTruth(human, CIRCLE, np.array([5.0]))
    q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
    reading = src.read(5.0, q)
    assert reading.extra["people"] == 1
    raw = reading.extra["raw_separation_m"]
    assert raw - truth.samples[0] <= r.sensor.position_uncertainty_m
    assert reading.separation_m == pytest.approx(max(0.0, raw - r.sensor.position_uncertainty_m))


def test_ground_truth_is_the_body_distance_and_inf_without_a_person() -> None:
    r = resolve_pipeline(None)
    spec = r.scenario.human
    assert spec is not None
    human = CylinderHuman(spec)
    t = np.linspace(0.0, 6.0, 61)
    truth = GroundTruth(human, CIRCLE, t)
    a, _b, rad = human.capsules_batch(t)
    centers = a[:, 0, :2]
    want = np.maximum(0.0, np.linalg.norm(centers - CIRCLE.center, axis=1) - rad[0] - 0.46)
    np.testing.assert_allclose(truth.samples, want, atol=1e-12)
    assert truth.at(3.0) == pytest.approx(float(want[30]))
    assert np.all(np.isinf(GroundTruth(None, CIRCLE, t).samples))
