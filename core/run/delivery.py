"""Measurements in flight: the one delivery queue of the run engine.

A capture is used once it is delivered, ``t_acq`` (or a fault's latency) after it was taken
(DESIGN.md: Eq. 4's ``t_acq``). :func:`svcctl.core.run.simulation.simulate`'s loop and
``audit`` (:mod:`svcctl.core.commands.audit`, a real robot's joint states against its
recorded clouds) hold their captures here and take them in order of delivery; neither keeps a
queue of its own.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable

from .observers import Measurement


class DeliveryQueue:
    """Captures taken but not yet delivered, in order of delivery (:class:`Measurement`)."""

    def __init__(self) -> None:
        self._waiting: deque[Measurement] = deque()

    def __len__(self) -> int:
        return len(self._waiting)

    def add(self, captures: Iterable[Measurement]) -> None:
        """Append new captures. One delivered before the capture ahead of it (a latency that
        shrank: the fault scripts' latency steps) puts the queue in delivery order again
        (stable: captures delivered together keep their capture order)."""
        self._waiting.extend(captures)
        w = self._waiting
        if len(w) > 1 and w[-1].delivered_s < w[-2].delivered_s:
            self._waiting = deque(sorted(w, key=lambda m: m.delivered_s))

    def next_delivery_s(self) -> float:
        """When the next capture is delivered [s] (inf: none waiting)."""
        return self._waiting[0].delivered_s if self._waiting else math.inf

    def take(self, t_s: float) -> Measurement | None:
        """The next capture delivered by ``t_s`` [s] (within 1e-12 s of stamp round-off), or
        None when the next one is still in flight."""
        w = self._waiting
        if w and w[0].delivered_s <= t_s + 1e-12:
            return w.popleft()
        return None
