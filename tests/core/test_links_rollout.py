"""adaptive-links checked by an independent roll-out (issue 18's acceptance): the same person,
none of the controller's or the monitor's code.

For the run's periods where the robot moves near the person, every joint's stop is computed by
Ruckig (velocity interface, from the recorded velocity and acceleration), the joints are
sampled along those trajectories every 2 ms, the capsules posed by pinocchio
(:class:`RobotBody`) and their distance to the person's true body (a coal capsule) computed
exactly by coal. A link that still moves at sample time tau must be farther than v_h tau from
the body (less the motion between samples). The honest controller passes; with the links'
braking travel ignored it does not."""

from __future__ import annotations

from pathlib import Path

import coal
import numpy as np
import pytest
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

from svcctl.core.pipeline import ResolvedPipeline, resolve_pipeline
from svcctl.core.robot_body import RobotBody
from svcctl.core.simulation import RunResult, simulate
from svcctl.core.synthetic import make_human

SCENARIO = Path(__file__).resolve().parents[2] / "recordings" / "links-far-end.toml"
V_H = 1.6
STEP_S = 0.002


def _stop(qd: float, qdd: float, a_max: float, j_max: float) -> Trajectory | None:
    if qd == 0.0 and qdd == 0.0:
        return None
    otg = Ruckig(1)
    inp = InputParameter(1)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = [0.0]
    inp.current_velocity = [qd]
    inp.current_acceleration = [float(np.clip(qdd, -a_max, a_max))]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [abs(qd) + 10.0]
    inp.max_acceleration = [a_max]
    inp.max_jerk = [j_max]
    traj = Trajectory(1)
    assert otg.calculate(inp, traj) == Result.Working
    return traj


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


def _run(sabotage: str) -> tuple[RunResult, ResolvedPipeline]:
    resolved = resolve_pipeline(
        None,
        {
            "sensor": "ideal",
            "scenario": str(SCENARIO),
            "controller": {"mode": "adaptive-links", "sabotage": sabotage},
            "report": {"plots": False, "timeseries": False},
        },
    )
    return simulate(resolved, duration_s=6.0), resolved


def _independent_violations(run: RunResult, r: ResolvedPipeline) -> int:
    lim = r.robot.arrays()
    body = RobotBody(r.robot)
    assert r.scenario.human is not None
    human = make_human(r.scenario.human)
    model = body.model
    names = body.joint_names
    # joints moving each capsule: pinocchio's supports of its parent joint (profile order)
    supports = []
    for j in body._parent:  # capsule -> model joint id (RobotBody's capsule table)
        chain = [names.index(model.names[s]) for s in model.supports[int(j)] if s > 0]
        supports.append(chain)
    cols = run.columns
    n = lim.n
    q = np.column_stack([cols[f"q_{i + 1}"] for i in range(n)])
    qd = np.column_stack([cols[f"qd_{i + 1}"] for i in range(n)])
    qdd = np.column_stack([cols[f"qdd_{i + 1}"] for i in range(n)])
    t = cols["t_s"]
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    bad = 0
    checked = 0
    for k in range(len(t)):
        if np.abs(qd[k]).max() < 1e-3:
            continue
        person = human.capsules(float(t[k]))
        pa, pb, pr = person.a[0], person.b[0], float(person.radius[0])
        p_geom = coal.Capsule(pr, float(np.linalg.norm(pb - pa)))
        p_pose = _capsule_pose(pa, pb)
        caps0 = body.capsules(q[k])
        near = min(
            np.hypot(*(0.5 * (caps0.a[c] + caps0.b[c])[:2] - pa[:2])) for c in range(len(caps0))
        )
        if near > 0.9:
            continue
        checked += 1
        trajs = [_stop(float(qd[k, i]), float(qdd[k, i]), float(lim.qdd_max[i]),
                       float(lim.qddd_max[i])) for i in range(n)]  # fmt: skip
        dur = np.array([0.0 if tr is None else tr.duration for tr in trajs])
        rest = np.array([max((dur[i] for i in ch), default=0.0) for ch in supports])
        for tau in np.arange(0.0, dur.max(), STEP_S):
            qs = q[k].copy()
            for i, tr in enumerate(trajs):
                if tr is not None:
                    p, _, _ = tr.at_time(min(tau, tr.duration))
                    qs[i] += p[0]
            caps = body.capsules(qs)
            for c in range(len(caps)):
                if tau >= rest[c]:
                    continue
                length = float(np.linalg.norm(caps.b[c] - caps.a[c]))
                geom = coal.Capsule(float(caps.radius[c]), length)
                res.clear()
                pose = _capsule_pose(caps.a[c], caps.b[c])
                d = coal.distance(geom, pose, p_geom, p_pose, req, res)
                # between samples: the person moves v_h STEP_S, the link less than 2 m/s STEP_S
                if d < V_H * tau - (V_H + 2.0) * STEP_S:
                    bad += 1
                    break
            else:
                continue
            break
    assert checked > 100  # the run brought the arm near the person
    return bad


@pytest.mark.parametrize(("sabotage", "caught"), [("none", False), ("ignore-link-travel", True)])
def test_independent_rollout_agrees_with_the_monitor(sabotage: str, caught: bool) -> None:
    run, resolved = _run(sabotage)
    bad = _independent_violations(run, resolved)
    assert (bad > 0) is caught, bad
    assert (run.monitor.violations > 0) is caught
    assert run.monitor_criterion == "links-swept-volume"
