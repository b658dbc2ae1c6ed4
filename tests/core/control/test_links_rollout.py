"""adaptive-links checked by an independent roll-out (issue 18's acceptance): the same person,
none of the controller's or the monitor's code.

For a run of ``links-far-end`` (ideal sensor, the arm works toward a person standing beyond
the task's far end), every period is first screened cheaply: the posed capsules' distance to
the person's body (coal) less ``v_h`` times the joint stops' duration (Ruckig). The periods
where that static margin is smallest, and every period the monitor flagged, are then rolled
out: every joint's time-optimal stop from the recorded velocity and acceleration by Ruckig
(velocity interface), the joints sampled along those trajectories every period, the capsules
posed by pinocchio (:class:`RobotBody`), and their distance to the person's body computed by
coal. The person is the column over their footprint (the paper's floor projection): a coal
capsule of the body's radius, vertical and 20 m tall, whose distance to a link is the floor
distance. Period k is a violation when a link that still moves at sample time tau is closer
than the person walks by then, less the link's motion until the next sample (the monitor's
criterion, :mod:`svcctl.core.run.links_monitor`, restated). The two stops differ by design: the
monitor rolls out the discrete robot (the rate limiter's periods, which can end up to a period
sooner than Ruckig's continuous stop; the motion within a period bounded by its end speeds),
this test the continuous one. So the verdicts must agree wherever the independent margin is
farther than ``BAND_M`` (1.5 periods of walking at v_h) from the criterion: a period the
independent roll-out finds violated by more is flagged by the monitor, and a period the monitor
flags is not clear by more here. The honest controller has no violation, the one that ignores
its links' braking travel has some, beyond the band.
"""

from __future__ import annotations

import math
from pathlib import Path

import coal
import numpy as np
import pytest
from mutants import MUTANTS
from ruckig import Trajectory
from support import capsule_end_speeds, ruckig_stop_trajectory

from svcctl.core.config.pipeline import ResolvedPipeline, resolve_pipeline
from svcctl.core.robot.body import RobotBody
from svcctl.core.run.monitor import TIME_TOLERANCE_S
from svcctl.core.run.parts import SHIPPED
from svcctl.core.run.simulation import RunResult, simulate
from svcctl.core.sensing.synthetic import make_human

SCENARIO = Path(__file__).resolve().parents[3] / "recordings" / "links-far-end.toml"
#: The run: the person arrives at 3 s; the arm reaches the task's far end beside them at 5 s.
DURATION_S = 6.0
#: Periods rolled out: about N_FLAGGED of the monitor's flagged ones (evenly spread) and the
#: N_CLOSEST with the smallest static margin among every SCREEN_STRIDE-th period.
N_FLAGGED = 20
N_CLOSEST = 40
SCREEN_STRIDE = 3
#: Where the continuous and the discrete stop may judge differently [m] (module doc).
BAND_M = 1.5 * 1.6 * 1e-3


def _capsule_pose(a: np.ndarray, b: np.ndarray) -> coal.Transform3s:
    """The coal frame of a capsule from a to b (its axis is the frame's z)."""
    z = b - a
    length = float(np.linalg.norm(z))
    z = z / length if length > 0 else np.array([0.0, 0.0, 1.0])
    x = np.cross(z, [1.0, 0.0, 0.0])
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    T = coal.Transform3s()
    T.setRotation(np.column_stack([x, np.cross(z, x), z]))
    T.setTranslation(0.5 * (a + b))
    return T


class _Oracle:
    """The independent criterion for one run: coal distances, Ruckig stops, pinocchio poses."""

    def __init__(self, run: RunResult, r: ResolvedPipeline) -> None:
        self.lim = r.robot.arrays()
        self.body = RobotBody(r.robot)
        self.v_h = r.config.controller.v_h_m_s
        self.h = r.config.controller.dt_s
        assert r.scenario.human is not None
        self.human = make_human(r.scenario.human)
        model, names = self.body.model, self.body.joint_names
        # the joints that move each capsule: pinocchio's supports of its parent joint
        self.supports = [
            [names.index(model.names[s]) for s in model.supports[int(j)] if s > 0]
            for j in self.body._parent  # capsule -> model joint id (RobotBody's capsule table)
        ]
        # a link point moves at most lever [m/rad] per radian of joint i (the chain's reach)
        self.lever = self._levers()
        c, n = run.columns, self.lim.n
        self.t = c["t_s"]
        self.q = np.column_stack([c[f"q_{i + 1}"] for i in range(n)])
        self.qd = np.column_stack([c[f"qd_{i + 1}"] for i in range(n)])
        self.qdd = np.column_stack([c[f"qdd_{i + 1}"] for i in range(n)])
        self.req = coal.DistanceRequest()
        self.res = coal.DistanceResult()

    def _levers(self) -> np.ndarray:
        """lever[c, i]: the largest distance from joint i's axis to capsule c's ends over the
        joint ranges' corners and random configurations (the bound on |de/dq_i|; sampled, not
        proven: it only sizes the motion between two samples)."""
        rng = np.random.default_rng(0)
        lim, body = self.lim, self.body
        lever = np.zeros((len(self.supports), lim.n))
        for _ in range(200):
            q = rng.uniform(lim.q_min, lim.q_max)
            lever = np.maximum(lever, 1.2 * capsule_end_speeds(body, q).T)
        return lever

    def _column(self, t_s: float) -> tuple[coal.Capsule, coal.Transform3s]:
        body = self.human.capsules(max(t_s, 0.0))
        assert len(body.radius) == 1  # the cylinder person
        xy = 0.5 * (body.a[0, :2] + body.b[0, :2])
        geom = coal.Capsule(float(body.radius[0]), 20.0)
        return geom, _capsule_pose(np.array([*xy, -10.0]), np.array([*xy, 10.0]))

    def _distances(
        self, q: np.ndarray, person: tuple[coal.Capsule, coal.Transform3s]
    ) -> np.ndarray:
        caps = self.body.capsules(q)
        out = np.empty(len(caps.radius))
        for c in range(len(out)):
            geom = coal.Capsule(float(caps.radius[c]), float(np.linalg.norm(caps.b[c] - caps.a[c])))
            self.res.clear()
            out[c] = coal.distance(
                geom, _capsule_pose(caps.a[c], caps.b[c]), *person, self.req, self.res
            )
        return out

    def _stops(self, k: int) -> tuple[list[Trajectory | None], np.ndarray]:
        lim = self.lim
        A = lim.qdd_max
        trajs = [
            ruckig_stop_trajectory(float(self.qd[k, i]), float(np.clip(self.qdd[k, i], -A[i], A[i])),
                                   float(A[i]), float(lim.qddd_max[i]))
            for i in range(lim.n)
        ]  # fmt: skip
        dur = np.array([0.0 if tr is None else tr.duration for tr in trajs])
        rest = np.array([max((dur[i] for i in ch), default=0.0) for ch in self.supports])
        return trajs, rest

    def static_margin(self, k: int) -> float:
        """min over moving links of d_c(0) - v_h D_c [m]: a cheap screen (inf at rest)."""
        _, rest = self._stops(k)
        if not np.any(rest > 0.0):
            return math.inf
        d = self._distances(self.q[k], self._column(float(self.t[k])))
        return float(np.min(np.where(rest > 0.0, d - self.v_h * rest, np.inf)))

    def margin(self, k: int) -> float:
        """The smallest margin of period k's roll-out [m]: d_c(tau) - mu - v_h min(tau + h, D_c)
        over the samples tau < D_c of every link c still moving (inf: nothing moves)."""
        trajs, rest = self._stops(k)
        person = self._column(float(self.t[k]))
        worst, h, tau = math.inf, self.h, 0.0
        while tau < rest.max():
            qs, vs = self.q[k].copy(), np.zeros(self.lim.n)
            for i, tr in enumerate(trajs):
                if tr is not None:
                    p, v, _ = tr.at_time(min(tau, tr.duration))
                    qs[i] += p[0]
                    vs[i] = v[0]
            d = self._distances(qs, person)
            for c, chain in enumerate(self.supports):
                if tau >= rest[c]:
                    continue
                mu = h * sum(
                    (abs(vs[i]) + self.lim.qdd_max[i] * h) * self.lever[c, i] for i in chain
                )
                worst = min(worst, d[c] - mu - self.v_h * min(tau + h, rest[c]))
            tau += h
        return worst


def _run(mutant: str) -> tuple[RunResult, ResolvedPipeline]:
    resolved = resolve_pipeline(
        None,
        {
            "sensor": "ideal",
            "scenario": str(SCENARIO),
            "controller": {"mode": "adaptive-links"},
            "report": {"plots": False, "timeseries": False},
        },
    )
    return simulate(resolved, duration_s=DURATION_S, parts=MUTANTS.get(mutant, SHIPPED)), resolved


@pytest.mark.parametrize(("mutant", "caught"), [("none", False), ("ignore-link-travel", True)])
def test_independent_rollout_agrees_with_the_monitor(mutant: str, caught: bool) -> None:
    run, resolved = _run(mutant)
    assert run.monitor_criterion == "links-swept-volume"
    oracle = _Oracle(run, resolved)
    screened = np.arange(0, len(oracle.t), SCREEN_STRIDE)
    screen = np.array([oracle.static_margin(int(k)) for k in screened])
    assert np.isfinite(screen).sum() > 1000 / SCREEN_STRIDE  # the arm moves most of the run
    flagged = np.flatnonzero(run.monitor.violation)
    closest = screened[np.argsort(screen, kind="stable")[:N_CLOSEST]]
    periods = np.union1d(closest, flagged[:: max(1, len(flagged) // N_FLAGGED)])
    tol = oracle.v_h * TIME_TOLERANCE_S
    margin = {int(k): oracle.margin(int(k)) for k in periods}
    flagged_set = {int(k) for k in flagged}
    for k, m in margin.items():
        if m < -BAND_M:  # violated beyond the band: the monitor flags it
            assert k in flagged_set, (k, m)
        if k in flagged_set:  # flagged: not clear beyond the band
            assert m < BAND_M, (k, m)
    assert any(m < -BAND_M for m in margin.values()) is caught
    assert any(m < -tol for m in margin.values()) is caught
    assert (run.monitor.violations > 0) is caught
    # the periods rolled out are the close ones: within a few centimetres of the criterion
    assert float(np.min(screen)) < 0.1
