"""Property campaign for the braking bounds (issue 14): random limit sheets, random approaches.

Each case draws a 7-joint limit sheet (acceleration 1-30 rad/s^2, jerk 100-20,000 rad/s^3,
velocity 0.5-3 rad/s per joint; sheets verify-limits refuses at 1 kHz, because Eq. 3
understates their discrete stop, are run too and counted apart),
joints that want to move at random speeds up to their limit, and a person reaching the
workspace circle at up to v_h: straight in from afar, or standing still and then sprinting at
v_h. The sensor is ideal (exact separation every period, t_acq = 0). Every period the
controller's executable box (svcctl.core.braking.safe_bounds.bounds_kernel, what the QP is constrained to) is
applied to the wanted speeds, pinned joints brake, and the rate limiter integrates. Afterwards:

- the monitor's verdict (svcctl.core.run.monitor.check_run, the discrete roll-out): 0 violations;
- the actual speed never leaves Eq. 5's band (no undershoot through zero once it is 0);
- the rate limiter never clipped a command, and no joint was pinned.

``python tests/braking_campaign.py 10000`` runs the large version outside CI.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import numba
import numpy as np

from svcctl.core.braking.discrete import discrete_worst_stop_s
from svcctl.core.braking.safe_bounds import bounds_kernel, braking_command_kernel
from svcctl.core.commands.verify_limits import DISCRETE_STOP_TOLERANCE_S
from svcctl.core.robot.kinematic import rate_limit_kernel
from svcctl.core.robot.profile import JointArrays
from svcctl.core.run.monitor import check_run

DT = 1e-3
V_H = 1.6
N = 7


@dataclass(frozen=True)
class CaseResult:
    seed: int
    refused: bool  # the sheet is one verify-limits refuses
    kind: str
    periods: int = 0
    violations: int = 0
    band_excess: float = -math.inf  # max(|qd| - Eq. 5 band) [rad/s]
    clipped: int = 0
    pinned: int = 0
    #: max |qd| [rad/s] where Eq. 5's band is 0 (the joint must be at rest): an undershoot
    #: through zero shows here (0 when the joint rests, or when the band never reached 0)
    undershoot: float = 0.0


def random_sheet(rng: np.random.Generator) -> JointArrays:
    A = rng.uniform(1.0, 30.0, N)
    J = rng.uniform(100.0, 20000.0, N)
    v = rng.uniform(0.5, 3.0, N)
    names = tuple(f"j{i}" for i in range(N))
    return JointArrays(names, np.full(N, -1e3), np.full(N, 1e3), v, A, J)


def refused(lim: JointArrays) -> bool:
    return any(
        discrete_worst_stop_s(lim.qd_max[i], lim.qdd_max[i], lim.qddd_max[i], DT)[0]
        > DISCRETE_STOP_TOLERANCE_S
        for i in range(N)
    )


def approach(rng: np.random.Generator, periods: int) -> tuple[str, np.ndarray]:
    """True separation [m] per period: the person reaches the circle (0) and stays."""
    t = np.arange(periods) * DT  # long enough for the slowest approach (3 m at 0.48 m/s)
    if rng.random() < 0.5:
        kind = "straight-in"
        speed = rng.uniform(0.3, 1.0) * V_H
        d0 = rng.uniform(0.3, 3.0)
        t0 = rng.uniform(0.0, 0.5)
        d = np.clip(d0 - speed * (t - t0).clip(min=0.0), 0.0, None)
    else:
        kind = "sprint"
        d0 = rng.uniform(0.2, 1.5)
        t0 = rng.uniform(0.2, 1.5)
        d = np.clip(d0 - V_H * (t - t0).clip(min=0.0), 0.0, None)
    return kind, d


def run_case(seed: int, refused_too: bool = False) -> CaseResult:
    rng = np.random.default_rng(seed)
    lim = random_sheet(rng)
    is_refused = refused(lim)
    if is_refused and not refused_too:
        return CaseResult(seed, True, "")
    kind, d_true = approach(rng, 8000)
    periods = int(np.argmax(d_true <= 0.0)) + 300  # until 0.3 s after the person arrived
    d_true = d_true[:periods]
    # The speeds the task wants: new random targets every 0.05-0.5 s, up to the limit.
    wanted = np.zeros((periods, N))
    for i in range(N):
        k = 0
        while k < periods:
            span = int(rng.uniform(50, 500))
            wanted[k : k + span, i] = rng.uniform(-1.0, 1.0) * lim.qd_max[i]
            k += span
    qd_log, qdd_log, band_log = (np.zeros((periods, N)) for _ in range(3))
    clipped, n_pinned = _drive(
        wanted, d_true, lim.qd_max, lim.qdd_max, lim.qddd_max, qd_log, qdd_log, band_log
    )
    mon = check_run(np.arange(periods) * DT, qd_log, qdd_log, d_true, lim, V_H, DT)
    excess = float((np.abs(qd_log) - band_log).max())
    at_zero = band_log <= 0.0
    undershoot = float(np.abs(qd_log)[at_zero].max()) if at_zero.any() else 0.0
    return CaseResult(
        seed, is_refused, kind, periods, mon.violations, excess, clipped, n_pinned, undershoot
    )


@numba.njit(cache=True)
def _drive(
    wanted: np.ndarray,
    d_true: np.ndarray,
    qd_max: np.ndarray,
    A: np.ndarray,
    J: np.ndarray,
    qd_log: np.ndarray,
    qdd_log: np.ndarray,
    band_log: np.ndarray,
) -> tuple[int, int]:
    """The case's periods (compiled): the controller's box, pinned joints braking, the limiter."""
    periods, n = wanted.shape
    q, qd, qdd = np.zeros(n), np.zeros(n), np.zeros(n)
    lo, hi, slo, shi = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    pinned = np.zeros(n, dtype=np.bool_)
    brake, command, z = np.zeros(n), np.zeros(n), np.zeros(n)
    clipped = n_pinned = 0
    for k in range(periods):
        qd_log[k] = qd
        qdd_log[k] = qdd
        t_avail = max(0.0, d_true[k] / V_H - DT)
        for i in range(n):  # Eq. 5
            band_log[k, i] = min(max((t_avail - 2.5 * A[i] / J[i]) * A[i], 0.0), qd_max[i])
        bounds_kernel(
            qd, qdd, t_avail, A, J, qd_max, DT, z, z, z, 0.0, True, False,
            lo, hi, slo, shi, pinned,
        )  # fmt: skip
        for i in range(n):
            command[i] = min(max(wanted[k, i], lo[i]), hi[i])
        if pinned.any():
            n_pinned += 1
            braking_command_kernel(qd, qdd, A, J, DT, brake)
            for i in range(n):
                if pinned[i]:
                    command[i] = brake[i]
        if rate_limit_kernel(command, q, qd, qdd, qd_max, A, J, DT, 1e-9):
            clipped += 1
    return clipped, n_pinned


def campaign(cases: int, first_seed: int = 0) -> list[CaseResult]:
    return [run_case(first_seed + s, refused_too=True) for s in range(cases)]


def main(argv: list[str]) -> int:
    cases = int(argv[1]) if len(argv) > 1 else 1000
    t0 = time.time()
    res = campaign(cases)
    ran = res
    print(
        f"cases {cases}: sheets verify-limits refuses {sum(r.refused for r in res)}, "
        f"({sum(r.kind == 'straight-in' for r in ran)} straight-in, "
        f"{sum(r.kind == 'sprint' for r in ran)} sprint), "
        f"{sum(r.periods for r in ran)} periods in {time.time() - t0:.0f} s"
    )
    print(
        f"violations {sum(r.violations for r in ran)}, "
        f"max band excess {max(r.band_excess for r in ran):.3g} rad/s, "
        f"worst undershoot {max(r.undershoot for r in ran):.3g} rad/s, "
        f"clipped {sum(r.clipped for r in ran)}, pinned periods {sum(r.pinned for r in ran)}"
    )
    bad = [
        r
        for r in ran
        if r.violations or r.band_excess > 1e-9 or r.undershoot > 1e-9 or r.clipped or r.pinned
    ]
    for label, part in (
        ("accepted", [r for r in ran if not r.refused]),
        ("refused", [r for r in ran if r.refused]),
    ):
        if part:
            print(
                f"  {label} sheets {len(part)}: violations {sum(r.violations for r in part)}, "
                f"max band excess {max(r.band_excess for r in part):.3g} rad/s, worst undershoot "
                f"{max(r.undershoot for r in part):.3g} rad/s, clipped "
                f"{sum(r.clipped for r in part)}, pinned periods {sum(r.pinned for r in part)}"
            )
    for r in bad[:20]:
        print("  ", r)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
