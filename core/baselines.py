"""Baseline controller modes (issue #8): industrial safety zones and ISO/TS 15066 SSM.

Both act as a speed override ``s`` on the trajectory clock (the same time scaling the adaptive
mode uses), without the adaptive velocity bounds. They are judged by the same independent
monitor as the adaptive controller.
"""

from __future__ import annotations

from svcctl.core.controller import SpeedOverride
from svcctl.core.perception.workspace import Circle
from svcctl.core.pipeline import ResolvedPipeline


def speed_override_for(resolved: ResolvedPipeline, circle: Circle) -> SpeedOverride | None:
    """The speed override of the pipeline's controller mode (None for ``adaptive``)."""
    mode = resolved.config.controller.mode
    if mode == "adaptive":
        return None
    raise NotImplementedError(f"controller mode {mode!r} is not implemented yet")
