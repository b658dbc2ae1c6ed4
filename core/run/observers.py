"""What the run engine's loop hands out while it runs: measurements, and the observers that
watch it.

A :class:`Measurement` is one sensor reading in flight (a synthetic sensor's capture or a
recorded cloud, :class:`~svcctl.core.run.simulation.MeasurementStream`).
:func:`svcctl.core.run.simulation.simulate` takes ``observers``; after each period's row (the
controller's command for it taken, the robot not yet moved) it calls every observer's
:meth:`RunObserver.on_period` with the period, the robot and what the sensor captured in it.
``record`` writes its bag this way, in the one pass that makes the run
(:mod:`svcctl.core.commands.record`). A run with observers runs every period in the loop (they
see each one); a run without any is as fast as ever (the compiled periods, the ideal sensor's
schedule taken ahead).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Measurement:
    """One sensor reading in flight: separation [m] (inf: nobody), capture and arrival [s]."""

    separation_m: float
    captured_s: float
    delivered_s: float
    extra: dict[str, Any] = field(default_factory=dict)
    #: False: the frame had too few returns to have observed anything (issue 13): no
    #: measurement; the controller keeps ageing the last one and a sensor_invalid event says so.
    valid: bool = True
    #: The rendered cloud the separation was measured in (synthetic sensors; None otherwise).
    cloud: NDArray[np.floating] | None = None


class RunObserver(Protocol):
    """Sees every period of a run, in order, as the loop makes it."""

    def on_period(
        self, k: int, t_s: float, q: FloatArray, qd: FloatArray, captured: Sequence[Measurement]
    ) -> None:
        """Period ``k`` at ``t_s`` [s]: the robot's q [rad] and qd [rad/s] (the row's), and the
        captures the sensor took in it (with their rendered clouds), in capture order. The
        arrays are the loop's: copy what is kept."""
        ...
