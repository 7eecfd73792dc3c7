"""Replay of an optimised torque history with the package's compiled plant kernels
(docs/physical-limit.md, "Verification by replay")."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...model.params import AcrobotParams
from .problem import Limits, LimitSolution


@dataclass(frozen=True, eq=False)
class ReplayResult:
    """The held torques integrated by the package's plant kernels at the replay rate.

    t (m,), x (m, 4): states at the replay control instants; final_state; max_abs_q1/q2/q2d and
    max_abs_tau2 along the run; ok: ends within ``tol`` of upright (max-norm) with the limits
    respected to within ``limit_tol`` (relative). :meth:`to_json` is the ``replay`` entry of the
    JSON reports (no trajectories)."""

    t: np.ndarray
    x: np.ndarray
    final_state: np.ndarray
    final_error: float
    max_abs_q1: float
    max_abs_q2: float
    max_abs_q2d: float
    max_abs_tau2: float
    within_limits: bool
    ok: bool

    def to_json(self) -> dict:
        return {
            "final_state": self.final_state.tolist(), "final_error": self.final_error,
            "max_abs_q1": self.max_abs_q1, "max_abs_q2": self.max_abs_q2,
            "max_abs_q2d": self.max_abs_q2d, "max_abs_tau2": self.max_abs_tau2,
            "within_limits": self.within_limits, "ok": self.ok,
        }


def replay(
    params: AcrobotParams,
    solution: LimitSolution,
    limits: Limits | None = None,
    tol: float = 1e-2,
    limit_tol: float = 1e-3,
    plant_params: AcrobotParams | None = None,
) -> ReplayResult:
    """Replay ``solution.tau`` (zero-order hold on its intervals) from ``solution.x0`` with the
    simulator's compiled RK4 (:func:`atlas_balance.model.kernels.advance`) at the simulator's
    control rate and physics step, using the plant vector of :class:`SimulationOptions`.

    Upright is unstable, so an open-loop replay drifts from the NLP's nodes as exp(omega t)
    times the integration mismatch; over the default 3 s horizon that stays far below ``tol``.
    """
    from ...model.kernels import CMD_WAIST, S_TAU_FF, advance, command_vector
    from ...simulation import SimulationOptions

    limits = limits or Limits()
    st = solution.settings
    rate = float(st.get("replay_rate", 1000.0))
    step = float(st.get("step", 1e-3))
    nsub = int(round(1.0 / rate / step))
    opts = SimulationOptions(control_rate=rate, physics_dt=step,
                             tau_max=min(limits.tau_max, float(np.max(np.abs(solution.tau))) * 1.01 + 1e-9))
    plant = opts.plant(plant_params or params)
    per = int(round(float(st["interval"]) * rate))
    n = solution.tau.size
    m = n * per
    xs = np.zeros((m + 1, 4))
    s = np.array(solution.x0, dtype=float)
    xs[0] = s
    cmd = command_vector()
    max_tau = 0.0
    k = 0
    for i in range(n):
        cmd[CMD_WAIST + S_TAU_FF] = solution.tau[i]
        for _ in range(per):
            max_tau = max(max_tau, advance(plant, cmd, s, opts.step, nsub))
            k += 1
            xs[k] = s
    fin = xs[-1].copy()
    mq1, mq2, mq2d = (float(np.max(np.abs(xs[:, i]))) for i in (0, 1, 3))

    def within(v, lim):
        return (not math.isfinite(lim)) or v <= lim * (1 + limit_tol) + 1e-12

    wl = (within(mq2, limits.q2_max) and within(mq2d, limits.q2d_max) and within(max_tau, limits.tau_max)
          and mq1 < limits.q1_max)
    err = float(np.max(np.abs(fin))) if np.all(np.isfinite(fin)) else math.inf
    return ReplayResult(
        t=np.arange(m + 1) / rate, x=xs, final_state=fin, final_error=err, max_abs_q1=mq1,
        max_abs_q2=mq2, max_abs_q2d=mq2d, max_abs_tau2=max_tau, within_limits=bool(wl),
        ok=bool(wl and err <= tol),
    )
