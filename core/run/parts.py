"""The parts a run is built from, each a constructor: the shipped ones by default.

:func:`svcctl.core.run.simulation.simulate` builds its controller, the links' bounds, the
separation estimate and the rendering sensor (camera or scanner plus perception) through a
:class:`RunParts`. Nothing in a pipeline file reaches it: a user cannot switch a safety rule
off. The mutation tests (``tests/mutants.py``) pass broken parts instead, one rule broken each,
and show that the independent monitor catches them.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, fields

from ..control.controller import Controller
from ..control.links import LinkBounds
from ..sensing.synthetic import RenderedSource
from .separation import SeparationEstimate


@dataclass(frozen=True)
class RunParts:
    """Constructors with the shipped classes' signatures (each may be such a class)."""

    #: ``(profile, kinematics, trajectory, config, *, speed_override, links)`` -> Controller
    controller: Callable[..., Controller] = Controller
    #: ``(body, limits, v_h_m_s, dt_s, ...)`` -> LinkBounds (``adaptive-links`` only)
    link_bounds: Callable[..., LinkBounds] = LinkBounds
    #: ``(v_h_m_s, clear_distance_m, *, z_d_m)`` -> SeparationEstimate
    separation: Callable[..., SeparationEstimate] = SeparationEstimate
    #: ``(resolved, people, circle, seed)`` -> a rendering sensor with perception
    rendered_source: Callable[..., RenderedSource] = RenderedSource


#: The shipped parts.
SHIPPED = RunParts()


def non_shipped(parts: RunParts) -> dict[str, str]:
    """The parts of ``parts`` that are not the shipped ones, by role: the qualified name of
    each constructor (empty: everything shipped). A report names them, so that a verdict on a
    run built from other parts never reads as svcctl's own."""
    out = {}
    for f in fields(RunParts):
        part, shipped = getattr(parts, f.name), getattr(SHIPPED, f.name)
        if part is not shipped:
            out[f.name] = _qualified(part)
    return out


def _qualified(part: object) -> str:
    """``module.QualName`` of a constructor; a ``functools.partial`` names what it wraps."""
    if isinstance(part, functools.partial):
        return f"{_qualified(part.func)}(partial)"
    obj = part if hasattr(part, "__qualname__") else type(part)
    return f"{obj.__module__}.{obj.__qualname__}"
