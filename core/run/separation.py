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

Several measurements (issue 14). Every measurement, already reduced by the sensor's error bound
:math:`Z_d`, is a lower bound on the true separation that ages at v_h; the tightest bound
consistent with all of them is the largest,

.. math:: d_s(t) = \max_m \big(d_m - v_h (t - t_m)\big),

so a noisy frame that reads closer than the aged bound (steps of a few cm with a real camera)
no longer makes d_s drop faster than the person can walk, and the bounds stay ones the robot
can follow. The largest bound is kept as one anchor, the measurement with the largest
:math:`d_m + v_h t_m`. A new frame that contradicts it beyond what the error bound allows (its
upper bound :math:`d_m + 2 Z_d` below the anchor's aged bound: the person moved faster than v_h,
or the error exceeds Z_d) fails closed: it replaces the anchor, and it is counted in
:attr:`SeparationEstimate.contradictions`. Only a detected person's distance has that upper
bound: a separation to the unobserved floor (a person's shadow that suddenly covers the floor
up to the circle, when they pass in front of a laser scanner) bounds the truth below only, so
it never contradicts the anchor, and the bounds keep shrinking at v_h instead of dropping to 0
(measured: a walk-in at v_h past the scanner, 61 violation periods in the replay against the
measured separation before, none after).
"""

from __future__ import annotations

import math


class SeparationEstimate:
    """The tightest aged bound over the measurements (value [m], capture time [s]), at v_h [m/s].

    ``z_d_m`` is the sensor's error bound Z_d [m] the measurements were already reduced by.
    """

    def __init__(
        self,
        v_h_m_s: float,
        clear_distance_m: float,
        z_d_m: float = 0.0,
    ) -> None:
        self.v_h = v_h_m_s
        self.clear_distance_m = clear_distance_m
        self.z_d_m = z_d_m
        self.value_m = 0.0  # the anchor: the measurement giving the largest aged bound
        self.anchor_s = -math.inf
        self.captured_s = -math.inf  # the latest capture (how old the data is)
        self.latest_m = 0.0
        self.has_data = False
        self.contradictions = 0

    def update(self, separation_m: float, captured_s: float, bounded: bool = True) -> None:
        """A new measurement; older captures than the current one are ignored.

        ``bounded``: the value is a detected person's, so their true separation is at most the
        value + 2 Z_d and a value below the anchor's aged bound by more contradicts it. False
        for a separation to the unobserved floor (e.g. a person's shadow grew): it bounds the
        separation below only, and the anchor stays the tighter bound (whoever could be in the
        newly hidden floor was in view, or in the floor hidden then, at the anchor's capture).
        """
        if captured_s < self.captured_s:
            return
        if math.isnan(separation_m):
            separation_m = 0.0  # nonsensical data: fail closed
        value = max(0.0, min(separation_m, self.clear_distance_m))
        self.captured_s = captured_s
        self.latest_m = value
        if not self.has_data:
            self.value_m, self.anchor_s, self.has_data = value, captured_s, True
            return
        aged = self.value_m - self.v_h * (captured_s - self.anchor_s)
        if value >= aged:  # the new bound is the tighter one
            self.value_m, self.anchor_s = value, captured_s
        elif bounded and value + 2.0 * self.z_d_m < aged:  # inconsistent: fail closed
            self.value_m, self.anchor_s = value, captured_s
            self.contradictions += 1

    def at(self, t_s: float) -> float:
        """The assumed separation d_s(t) [m]."""
        if not self.has_data:
            return 0.0
        return max(0.0, self.value_m - self.v_h * (t_s - self.anchor_s))

    def age_s(self, t_s: float) -> float:
        """How old the latest measurement is [s] (staleness)."""
        return t_s - self.captured_s
