"""The paper's Fig. 5 / Fig. 6 behaviour, checked on the default run's adaptive timeseries.

- Fig. 5: Eq. 5's band shrinks as the person nears (monotone in t_col) and braking begins where
  the measured time to collision reaches :math:`t_{stop} + \\Delta t + t_{acq}`.
- Fig. 6: the bounds slow the task to a stop and let go after; the tracking error, which grows
  in the paper's figure, stays at the nominal level here (the time scaling follows the box).
"""

from __future__ import annotations

import numpy as np
import pytest

from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.run.simulation import SimulationOutcome

DT, T_ACQ, PERIOD = 0.001, 0.03, 1.0 / 30.0


@pytest.fixture(scope="module")
def outcome(default_run: SimulationOutcome) -> SimulationOutcome:
    resolved = resolve_pipeline(None)  # what the shared default run ran
    assert resolved.config.controller.mode == "adaptive"
    assert (resolved.config.controller.dt_s, resolved.sensor.t_acq_s) == (DT, T_ACQ)
    return default_run


def test_the_default_run_is_compliant(outcome: SimulationOutcome) -> None:
    assert outcome.run.monitor.violations == 0
    assert outcome.run.task_time_s is not None


def test_the_band_shrinks_monotonically_with_t_col(outcome: SimulationOutcome) -> None:
    c = outcome.run.columns
    order = np.argsort(c["t_col_s"], kind="stable")
    for j in range(1, 8):
        band = c[f"qd_brake_{j}"][order]
        assert np.all(np.diff(band) >= -1e-12), f"joint {j}"
        assert band[0] == 0.0  # at the circle: no speed allowed
    # ... and it really closes in: joint 2's band (Eq. 5's limiting joint) spans 0 to its limit.
    assert c["qd_brake_2"].max() == pytest.approx(2.175)


def test_braking_starts_where_t_col_reaches_the_stop_time(outcome: SimulationOutcome) -> None:
    c = outcome.run.columns
    t, s = c["t_s"], c["time_scale"]
    t_col_measured = c["t_col_s"] + c["measurement_age_s"]
    threshold = c["t_stop_s"] + DT + T_ACQ
    onset = int(np.flatnonzero(s < 1.0)[0])
    crossing = int(np.flatnonzero(t_col_measured <= threshold)[0])
    # Never late: by the time the measured t_col reaches t_stop + dt + t_acq, braking has begun.
    assert onset <= crossing
    # Never early by more than the measurement's ageing between frames (up to one sensor
    # period after arrival: the controller's separation shrinks at v_h since capture) plus the
    # few periods the executable bounds anticipate to build up the deceleration.
    age_beyond_arrival = c["measurement_age_s"][onset] - T_ACQ
    assert 0.0 <= age_beyond_arrival <= PERIOD + 1e-9
    assert t_col_measured[onset] <= threshold[onset] + age_beyond_arrival + 0.005
    # In the controller's own (aged) terms the paper's rule holds to within those periods.
    assert c["t_col_s"][onset] <= c["t_stop_s"][onset] + DT + 0.005
    # The robot's stop time then follows the shrinking time to collision down to rest.
    rest = onset + int(np.flatnonzero(c["t_col_s"][onset:] <= 0.0)[0])
    assert c["t_stop_s"][rest] == pytest.approx(2.5 * 7.5 / 3750)  # Eq. 3 at rest
    assert t[rest] > t[onset]


def test_tracking_error_stays_bounded_while_slowed_and_recovers(outcome: SimulationOutcome) -> None:
    """Fig. 6, section 2: the paper's tracking error grows while joint 3's bound is active,
    a side effect the paper blames on a trajectory modulation that ignores what the robot can
    do ("the proposed approach to modulating the trajectory can be improved"; Sec. V: "adapt
    the desired trajectory as a function of the actual robot capabilities"). Here the time
    scaling follows the executable braking box (svcctl.core.control.controller, step 4), so the
    reference slows as the joints must and the error stays at the nominal run's level while
    the task is slowed to a stop. Measured on the default run: 0.066 mm while slowed, nominal
    0.059 mm; with the scaling by Eq. 5's band alone (main before issue 14's box-following
    scaling) 0.24 mm while slowed, which this test rejects."""
    c = outcome.run.columns
    t, s, err = c["t_s"], c["time_scale"], c["tracking_error_m"]
    slowed = s < 1.0
    assert slowed.any()
    assert s.min() == 0.0  # the person brings the task to a stop
    nominal_err = outcome.nominal.columns["tracking_error_m"]
    bound = 1.5 * float(np.nanmax(nominal_err)) + 1e-5
    assert err[slowed].max() <= bound
    # After the person has left (true separation beyond 2 m for good) and the bounds let go,
    # the error is back at the nominal run's level.
    sep = c["separation_true_m"]
    left = t[sep < 2.0].max()
    task_end = outcome.run.task_time_s
    assert task_end is not None
    assert task_end > left + 1.0
    after = (t > left + 1.0) & (t < task_end)
    assert err[after].max() <= bound
