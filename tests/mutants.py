"""Broken parts for the mutation tests: each breaks one safety rule on purpose.

A run is built from :class:`svcctl.core.run.parts.RunParts`; :data:`MUTANTS` maps each
mutant's name to the parts with one of them broken. No pipeline file can ask for these (there
is no ``sabotage`` setting since issue 17). The names are the ones the shipped recordings'
``expect`` texts use ("sabotage NAME"; tests/core/run/test_mutations.py checks that each named
one exists and each one is caught somewhere).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from svcctl.core.braking.safe_bounds import command_bounds
from svcctl.core.config.pipeline import ControllerConfig
from svcctl.core.control.controller import Controller
from svcctl.core.control.links import LinkBounds
from svcctl.core.perception.pipeline import Perception, PerceptionConfig
from svcctl.core.run.parts import RunParts
from svcctl.core.run.separation import SeparationEstimate
from svcctl.core.sensing.synthetic import RenderedSource


class IgnoreBounds(Controller):
    """The QP box without Eq. 5-6 (the time scaling still slows the task by Eq. 5's band)."""

    def __init__(self, profile: Any, kinematics: Any, trajectory: Any, config: ControllerConfig,
                 **kw: Any) -> None:  # fmt: skip
        off = config.model_copy(update={"safe_bounds": False})
        super().__init__(profile, kinematics, trajectory, off, **kw)


class MisprintedEq5(Controller):
    """The seed's Eq. 5 (``2.5 / j`` for ``2.5 a / j``), clipped naively into the box."""

    box_from_kernel = False

    def fill_box(self, qd: np.ndarray, qdd: np.ndarray, t_avail: float) -> None:
        lim = self.lim
        band = np.clip((t_avail - 2.5 / lim.qddd_max) * lim.qdd_max, 0.0, lim.qd_max)
        b = command_bounds(
            qd, qdd, np.inf, lim.qdd_max, lim.qddd_max, lim.qd_max, self.dt, safe=False
        )
        self._lo[:] = np.maximum(b.lower, -band)
        self._hi[:] = np.minimum(b.upper, band)
        self._safe_lo[:] = -band
        self._safe_hi[:] = band
        self._pinned[:] = False


def _half_v_h(config: ControllerConfig) -> ControllerConfig:
    return config.model_copy(update={"v_h_m_s": 0.5 * config.v_h_m_s})


def half_v_h_controller(profile: Any, kinematics: Any, trajectory: Any,
                        config: ControllerConfig, **kw: Any) -> Controller:  # fmt: skip
    """A controller that assumes people walk at half v_h (the monitor keeps v_h)."""
    return Controller(profile, kinematics, trajectory, _half_v_h(config), **kw)


def half_v_h_separation(v_h_m_s: float, *args: Any, **kw: Any) -> SeparationEstimate:
    """The separation aged at half v_h, as that controller believes."""
    return SeparationEstimate(0.5 * v_h_m_s, *args, **kw)


class UnagedSeparation(SeparationEstimate):
    """The last measurement as it came: not aged by t_acq nor between frames."""

    def at(self, t_s: float) -> float:
        return self.latest_m if self.has_data else 0.0


class _BrokenPerception(RenderedSource):
    """The rendering sensor with its perception rebuilt from :meth:`broken`'s settings."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        p = self.perception
        self.perception = Perception(
            self.broken(p.config), p.base_T_sensor, p.workspace, p.position_uncertainty_m
        )

    def broken(self, config: PerceptionConfig) -> PerceptionConfig:
        raise NotImplementedError


class IgnoreUnobserved(_BrokenPerception):
    """Whatever the sensor did not observe counts as free."""

    def broken(self, config: PerceptionConfig) -> PerceptionConfig:
        return config.model_copy(update={"visibility": None})


class NoBodyDepth(_BrokenPerception):
    """A naive pipeline: a person's visible side is all of them (no body depth, the floor
    behind a detected person counted seen)."""

    def broken(self, config: PerceptionConfig) -> PerceptionConfig:
        return config.model_copy(update={"extend_footprints": False})


class ForgetInside(_BrokenPerception):
    """The unobserved floor inside the workspace circle forgotten (issue 13's memory off)."""

    def broken(self, config: PerceptionConfig) -> PerceptionConfig:
        vis = config.visibility
        assert vis is not None, "forget-inside needs the unobserved-region rule"
        return config.model_copy(
            update={"visibility": vis.model_copy(update={"inside_memory": False})}
        )


#: Every mutant, by the name the recordings' ``expect`` texts use.
MUTANTS: dict[str, RunParts] = {
    "ignore-bounds": RunParts(controller=IgnoreBounds),
    "misprinted-eq5": RunParts(controller=MisprintedEq5),
    "no-t-acq": RunParts(separation=UnagedSeparation),
    "half-v-h": RunParts(controller=half_v_h_controller, separation=half_v_h_separation),
    "ignore-unobserved": RunParts(rendered_source=IgnoreUnobserved),
    "no-body-depth": RunParts(rendered_source=NoBodyDepth),
    "forget-inside": RunParts(rendered_source=ForgetInside),
    "ignore-link-travel": RunParts(link_bounds=functools.partial(LinkBounds, ignore_travel=True)),
}
