"""Write the excerpts in ``tests/data/realpeople-derived/`` from ``tests/data/realpeople/``.

Run from the repository root: ``python tests/make_realpeople_derived.py`` (then update that
folder's SHA256SUMS). Every bag is written with svcctl's own bag writer (ROS 1), from the first
100 scans (10 s) of ``demo_stationary_simple_environment.bag``, stamps and bag times kept:

- ``demo_10s.bag``: the 100 scans unchanged;
- ``demo_turned_at_5s.bag``: scans 50-99 with the scanner turned by 30 beams (10.5 deg): each
  range moves 30 beams up, the first 30 beams have no return;
- ``demo_covered_at_5s.bag``: scans 50-99 with the left half of the field (beams 256-511,
  0 to +90 deg, where the room's walls are) covered: no return (range 0, below range_min).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from svcctl.core.bags.messages import LASERSCAN
from svcctl.core.bags.reader import open_bags
from svcctl.core.bags.writer import BagItem, laserscan_message, write_bag

ROOT = Path(__file__).resolve().parent
SOURCE = ROOT / "data" / "realpeople" / "demo_stationary_simple_environment.bag"
OUT = ROOT / "data" / "realpeople-derived"
SCANS = 100
CHANGE_AT = 50
TURN_BEAMS = 30

Edit = Callable[[np.ndarray], np.ndarray]


def _turned(r: np.ndarray) -> np.ndarray:
    out = np.full_like(r, np.inf)
    out[TURN_BEAMS:] = r[:-TURN_BEAMS]
    return out


def _covered(r: np.ndarray) -> np.ndarray:
    out = r.copy()
    out[r.size // 2 :] = 0.0
    return out


def _items(edit: Edit | None) -> Iterator[BagItem]:
    with open_bags([SOURCE]) as bags:
        for i, m in enumerate(bags.messages(["/scan"])):
            if i >= SCANS:
                return
            msg = m.msg
            r = np.asarray(msg.ranges, dtype=np.float32)
            if edit is not None and i >= CHANGE_AT:
                r = edit(r)
            stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            yield (
                "/scan",
                LASERSCAN,
                m.t_ns,
                laserscan_message(
                    "ros1", r, stamp_ns=stamp_ns, frame_id=str(msg.header.frame_id),
                    angle_min=float(msg.angle_min), angle_increment=float(msg.angle_increment),
                    range_min=float(msg.range_min), range_max=float(msg.range_max),
                    scan_time=float(msg.scan_time), time_increment=float(msg.time_increment),
                ),
            )  # fmt: skip


def main() -> int:
    OUT.mkdir(exist_ok=True)
    for name, edit in (
        ("demo_10s.bag", None),
        ("demo_turned_at_5s.bag", _turned),
        ("demo_covered_at_5s.bag", _covered),
    ):
        written = write_bag(OUT / name, "ros1", _items(edit), force=True)
        print(f"{written.path}: {written.message_count} messages")
    return 0


if __name__ == "__main__":
    sys.exit(main())
