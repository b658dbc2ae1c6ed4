r"""The two objectives of Eq. 10: the task's desired twist (Eq. 7) and the joints' pull to the
middle of their range (Eq. 9).

.. math::

    v_{des} = \mathrm{diag}(k_p)\,(x_{traj} \ominus x) + s\,v_{traj} \qquad \text{(Eq. 7)}

    \dot q_{reg} = k_{p,reg}\,(q_{reg} - q), \quad q_{reg} = (q_{max} + q_{min}) / 2
    \qquad \text{(Eq. 9)}

``x_traj \ominus x`` is :func:`svcctl.core.robot.kinematics.pose_error` (6,) [m, rad], ``k_p``
(6,) [1/s], ``v_traj`` (6,) the trajectory's twist [m/s, rad/s] scaled by the time scaling
``s`` in [0, 1]; ``q`` (n,) [rad], ``k_p_reg`` [1/s]. Eq. 10 (:mod:`.qp`) is linear in
``v_des``, so the compiled period keeps the feedback part and ``s v_traj`` apart until ``s`` is
chosen (:func:`svcctl.core.control.qp.qp_kernel`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..compiled import jit

FloatArray = NDArray[np.float64]


def desired_twist(k_p: FloatArray, e: FloatArray, s: float, v_traj: FloatArray) -> FloatArray:
    """Eq. 7: ``v_des = k_p * e + s * v_traj`` (6,) from the pose error ``e`` (6,).

    Compiled: :func:`feedback_twist_kernel` (the feedback part; :func:`.qp.qp_kernel` adds
    ``s v_traj``)."""
    out: FloatArray = k_p * e + s * v_traj
    return out


def regularisation_velocity(
    k_p_reg: float, q_min: FloatArray, q_max: FloatArray, q: FloatArray
) -> FloatArray:
    """Eq. 9: ``qd_reg = k_p_reg (q_reg - q)`` (n,) [rad/s], ``q_reg`` the middle of each
    joint's range.

    Compiled, one joint: :func:`regularisation_velocity_1`."""
    out: FloatArray = k_p_reg * (0.5 * (q_max + q_min) - q)
    return out


@jit
def feedback_twist_kernel(k_p: FloatArray, e: FloatArray, v_fb: FloatArray) -> None:
    """:func:`desired_twist`'s feedback part ``k_p * e`` into ``v_fb`` (6,)."""
    for r in range(6):
        v_fb[r] = k_p[r] * e[r]


@jit
def regularisation_velocity_1(k_p_reg: float, q_min: float, q_max: float, q: float) -> float:
    """:func:`regularisation_velocity` for one joint [rad/s]."""
    return k_p_reg * (0.5 * (q_max + q_min) - q)
