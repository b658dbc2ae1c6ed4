"""The parts a run is built from, each a constructor: the shipped ones by default.

:func:`svcctl.core.run.simulation.simulate` builds its controller, the links' bounds, the
separation estimate and the rendering sensor (camera or scanner plus perception) through a
:class:`RunParts`. Nothing in a pipeline file reaches it: a user cannot switch a safety rule
off. The mutation tests (``tests/mutants.py``) pass broken parts instead, one rule broken each,
and show that the independent monitor catches them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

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
