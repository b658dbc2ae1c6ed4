"""The one delivery queue (core/run/delivery.py): captures taken in order of delivery."""

from __future__ import annotations

import math

from svcctl.core.run.delivery import DeliveryQueue
from svcctl.core.run.observers import Measurement


def _m(captured_s: float, delivered_s: float) -> Measurement:
    return Measurement(1.0, captured_s, delivered_s)


def test_captures_are_taken_once_delivered_in_order_of_delivery() -> None:
    q = DeliveryQueue()
    assert q.next_delivery_s() == math.inf
    assert q.take(10.0) is None
    q.add([_m(0.0, 0.03), _m(0.01, 0.04)])
    assert len(q) == 2
    assert q.take(0.029) is None  # still in flight
    assert q.next_delivery_s() == 0.03
    # stamp round-off: delivered within 1e-12 s of now counts as delivered
    first = q.take(0.03 - 1e-13)
    assert first is not None
    assert first.captured_s == 0.0
    # a latency that shrank: the later capture arrives first, and the queue says so
    q.add([_m(0.02, 0.035)])
    assert q.next_delivery_s() == 0.035
    taken = []
    while (m := q.take(1.0)) is not None:
        taken.append(m.captured_s)
    assert taken == [0.02, 0.01]
    assert len(q) == 0


def test_captures_delivered_together_keep_their_capture_order() -> None:
    q = DeliveryQueue()
    q.add([_m(0.0, 0.05), _m(0.01, 0.05), _m(0.02, 0.04)])
    order = []
    while (m := q.take(0.05)) is not None:
        order.append(m.captured_s)
    assert order == [0.02, 0.0, 0.01]
