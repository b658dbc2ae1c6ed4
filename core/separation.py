r"""The separation the controller assumes between two measurements.

A measurement of separation :math:`d_m` [m] taken (captured) at :math:`t_m` is used at time
:math:`t` as

.. math:: d_s(t) = \max(0, d_m - v_h (t - t_m)),

the worst case of a person walking straight at the workspace at :math:`v_h` since the moment
the data was taken. At the moment it arrives (:math:`t = t_m + t_{acq}`) this is exactly Eq. 4's
:math:`- t_{acq}` (times :math:`v_h`); between arrivals the bounds then tighten continuously at
the rate a robot can follow, instead of stepping down at each 30 Hz frame. This is the one place
where the implementation goes beyond the paper's text.

The same rule makes a silent sensor safe: with no new data :math:`d_s` reaches 0 and the robot
brakes to rest. Before any measurement :math:`d_s = 0`. A fresh measurement that says nobody is
there (an empty, valid cloud) gives :math:`d_m` = the clear distance, the farthest a person could
be and still go unseen (the sensor's reach); it ages like any other, so "nobody" is never
believed for longer than a person would need to walk in from beyond the sensor's reach.
"""

from __future__ import annotations

import math


class SeparationEstimate:
    """Last measurement (value [m], capture time [s]), aged at v_h [m/s]."""

    def __init__(
        self, v_h_m_s: float, clear_distance_m: float, age_measurements: bool = True
    ) -> None:
        self.v_h = v_h_m_s
        self.clear_distance_m = clear_distance_m
        self.age_measurements = age_measurements  # False only for a sabotaged controller
        self.value_m = 0.0
        self.captured_s = -math.inf
        self.has_data = False

    def update(self, separation_m: float, captured_s: float) -> None:
        """A new measurement; older captures than the current one are ignored."""
        if captured_s < self.captured_s:
            return
        if math.isnan(separation_m):
            separation_m = 0.0  # nonsensical data: fail closed
        self.value_m = max(0.0, min(separation_m, self.clear_distance_m))
        self.captured_s = captured_s
        self.has_data = True

    def at(self, t_s: float) -> float:
        """The assumed separation d_s(t) [m]."""
        if not self.has_data:
            return 0.0
        if not self.age_measurements:
            return self.value_m
        return max(0.0, self.value_m - self.v_h * (t_s - self.captured_s))

    def age_s(self, t_s: float) -> float:
        return t_s - self.captured_s
