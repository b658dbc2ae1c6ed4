"""``svcctl learn-reference``: the background reference of a cell, learned from recordings.

The statistic and the check are :mod:`svcctl.core.perception.background`'s. Organized clouds
are decoded at the stride the replay decodes them (:func:`svcctl.core.commands.replay.decode_stride`),
so the reference's pixels are the replay's. At most
:data:`~svcctl.core.perception.background.MAX_LEARN_FRAMES` frames are used, every k-th one.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from itertools import islice
from pathlib import Path
from typing import Any

from ..bags.reader import CloudFrame, open_bags
from ..config.pipeline import PipelineOverrides, resolve_pipeline
from ..perception.background import (
    MAX_LEARN_FRAMES,
    BackgroundReference,
    CheckSettings,
    Method,
    learn_reference,
)
from .replay import decode_stride, overrides_with_sensor, perception_config


def learn_from_bags(
    paths: Sequence[Path],
    topic: str | None = None,
    pipeline: str | Path | None = None,
    *,
    sensor: str | Path | None = None,
    overrides: dict[str, Any] | PipelineOverrides | None = None,
    method: Method = "percentile",
    percentile: float = 90.0,
    settings: CheckSettings | None = None,
    max_frames: int = MAX_LEARN_FRAMES,
) -> BackgroundReference:
    """Learn the reference of ``topic``'s sensor over the bags (module docstring).

    Raises:
        InputError: bad pipeline or sensor, unreadable bag, no such topic, an unorganized
            cloud topic, or frames of different sensors.
    """
    resolved = resolve_pipeline(pipeline, overrides_with_sensor(overrides, sensor))
    perception_config(resolved)  # an ideal sensor has no beams or pixels
    with open_bags(list(paths)) as bags:
        first = next(bags.iter_clouds(topic), None)
        name = first.topic if first is not None else (topic or "?")
        count = next((t.count for t in bags.topics() if t.name == name), 0)
        every = max(1, math.ceil(count / max(1, max_frames)))
        frames: Iterator[CloudFrame] = islice(
            bags.iter_clouds(name, stride=decode_stride(resolved)), 0, None, every
        )
        return learn_reference(
            frames,
            sensor=resolved.sensor.name,
            method=method,
            percentile=percentile,
            settings=settings,
            learned={
                "bags": [str(p) for p in paths],
                "topic": name,
                "every_kth_frame": every,
                "frames_in_topic": count,
            },
            source=bags.source,
        )
