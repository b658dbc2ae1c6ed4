"""Eq. 7 and Eq. 9 (control/objectives.py): the readable functions, their kernels, the errata."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from svcctl.core.control.objectives import (
    desired_twist,
    feedback_twist_kernel,
    regularisation_velocity,
    regularisation_velocity_1,
)
from svcctl.core.robot.profile import load_robot_profile

LIM = load_robot_profile("franka-panda").arrays()
finite = st.floats(-10.0, 10.0, allow_nan=False)


@settings(max_examples=200)
@given(st.lists(finite, min_size=13, max_size=13), st.floats(0.0, 1.0))
def test_eq7_kernel_is_the_feedback_part_and_v_des_is_linear_in_s(
    xs: list[float], s: float
) -> None:
    a = np.array(xs)
    k_p, e, v_traj = np.abs(a[:6]), a[6:12], np.full(6, a[12])
    v_fb = np.zeros(6)
    feedback_twist_kernel(k_p, e, v_fb)
    assert np.array_equal(v_fb, desired_twist(k_p, e, 0.0, np.zeros(6)))
    np.testing.assert_allclose(desired_twist(k_p, e, s, v_traj), v_fb + s * v_traj, rtol=1e-15)


@settings(max_examples=200)
@given(st.lists(st.floats(-3.0, 3.0), min_size=7, max_size=7), st.floats(0.0, 50.0))
def test_eq9_kernel_matches_and_pulls_to_the_middle_of_the_range(q: list[float], k: float) -> None:
    qa = np.array(q)
    ref = regularisation_velocity(k, LIM.q_min, LIM.q_max, qa)
    for i in range(7):
        assert regularisation_velocity_1(k, LIM.q_min[i], LIM.q_max[i], qa[i]) == ref[i]
    mid = 0.5 * (LIM.q_max + LIM.q_min)  # the errata: not (q_max - q_min) / 2
    assert np.all(regularisation_velocity(k, LIM.q_min, LIM.q_max, mid) == 0.0)
    assert np.all(np.sign(ref) * np.sign(mid - qa) >= 0.0)
