"""What watches a run while the loop makes it: the observer interface of the run engine.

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
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class Capture(Protocol):
    """What an observer reads of a capture (a :class:`~svcctl.core.run.simulation.Measurement`)."""

    @property
    def separation_m(self) -> float: ...
    @property
    def captured_s(self) -> float: ...
    @property
    def delivered_s(self) -> float: ...
    @property
    def cloud(self) -> NDArray[np.floating] | None: ...


class RunObserver(Protocol):
    """Sees every period of a run, in order, as the loop makes it."""

    def on_period(
        self, k: int, t_s: float, q: FloatArray, qd: FloatArray, captured: Sequence[Capture]
    ) -> None:
        """Period ``k`` at ``t_s`` [s]: the robot's q [rad] and qd [rad/s] (the row's), and the
        captures the sensor took in it (with their rendered clouds), in capture order. The
        arrays are the loop's: copy what is kept."""
        ...
