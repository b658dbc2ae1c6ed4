"""svcctl: safe velocity constraint control for human-robot workspace sharing.

Implements Joseph, Pickard, Padois, Daney, *Online velocity constraint adaptation for safe and
efficient human-robot workspace sharing* (IROS 2020). The public API::

    import svcctl
    run = svcctl.simulate(sensor="ideal", set={"trajectory.repeat": 1})  # svcctl simulate
    run.summary["compliant"], run.events[0]["kind"], run.timeseries["separation_m"]
    svcctl.replay("run.bag"), svcctl.compare(), svcctl.verify_limits("franka-panda")
    profile = svcctl.load_robot_profile("franka-panda")
    svcctl.stopping_time(profile.arrays().qd_max, profile)       # Eq. 3 -> 0.295 s
    t = svcctl.available_stop_time(t_col=0.5, dt=0.001, t_acq=0.03)   # Eq. 4
    svcctl.braking_velocity_limits(t, profile)                   # Eq. 5 [rad/s]
"""

from typing import TYPE_CHECKING, Any

from .core.braking.capability import (
    available_stop_time,
    braking_rollout,
    braking_velocity_limits,
    stopping_time,
)
from .core.config.sensor_profile import SensorProfile, load_sensor_profile
from .core.errors import InputError, ProfileInvalid, SvcctlError
from .core.robot.profile import RobotProfile, load_robot_profile

__version__ = "0.1.0"

if TYPE_CHECKING:
    from .core.api import (
        CompareReport,
        RunReport,
        compare,
        replay,
        simulate,
        verify_limits,
    )

#: Loaded on first use: the run API pulls in the whole pipeline (perception, scipy, numba),
#: which ``import svcctl`` (and the console script, before its Ctrl-C handler) should not pay.
_LAZY = ("CompareReport", "RunReport", "compare", "replay", "simulate", "verify_limits")


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from .core import api

        return getattr(api, name)
    raise AttributeError(f"module 'svcctl' has no attribute {name!r}")


__all__ = [
    "CompareReport",
    "InputError",
    "ProfileInvalid",
    "RobotProfile",
    "RunReport",
    "SensorProfile",
    "SvcctlError",
    "__version__",
    "available_stop_time",
    "braking_rollout",
    "braking_velocity_limits",
    "compare",
    "load_robot_profile",
    "load_sensor_profile",
    "replay",
    "simulate",
    "stopping_time",
    "verify_limits",
]
