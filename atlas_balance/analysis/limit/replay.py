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
    feedback: bool = False
    max_abs_correction: float = 0.0

    def to_json(self) -> dict:
        return {
            "final_state": self.final_state.tolist(), "final_error": self.final_error,
            "max_abs_q1": self.max_abs_q1, "max_abs_q2": self.max_abs_q2,
            "max_abs_q2d": self.max_abs_q2d, "max_abs_tau2": self.max_abs_tau2,
            "within_limits": self.within_limits, "ok": self.ok, "feedback": self.feedback,
            "max_abs_correction": self.max_abs_correction,
        }


def tracking_gain(params: AcrobotParams) -> np.ndarray:
    """K (4,) of the replay's stabiliser: LQR about upright (Q = diag(1, 1, 0.1, 0.1),
    R = 10 / tau_ref^2 with tau_ref = |d| + |e|, the gravity torque scale: gentle, so that the
    500 Hz replay's discrete loop is well damped; ten times stiffer weights on the angles make it
    diverge at the waist bound), acting on the deviation from the NLP's own trajectory."""
    from ...controllers.lqr import linearize_upright, lqr_gain

    a, b, c, d, e = params.constants
    A, B = linearize_upright(params)
    tref = abs(d) + abs(e)
    Kmat, _ = lqr_gain(A, B, np.diag([1.0, 1.0, 0.1, 0.1]), np.array([[10.0 / tref ** 2]]))
    return np.ravel(Kmat)


def _substeps(settings: dict, lengths: np.ndarray) -> np.ndarray:
    """RK4 steps of each interval, from the settings' segments (or its uniform step)."""
    segs = settings.get("segments")
    if segs:
        out = np.concatenate([np.full(int(sg["count"]), int(sg["substeps"])) for sg in segs])
        if out.size == lengths.size:
            return out
    step = float(settings.get("step", 1e-3))
    return np.maximum(np.rint(lengths / step).astype(int), 1)


def replay(
    params: AcrobotParams,
    solution: LimitSolution,
    limits: Limits | None = None,
    tol: float = 1e-2,
    limit_tol: float = 1e-3,
    plant_params: AcrobotParams | None = None,
    feedback: bool = True,
    refine: int = 1,
) -> ReplayResult:
    """Replay ``solution`` in the simulator's kernel (:func:`replay_run`): closed loop round the
    NLP's trajectory (``feedback``, default), and where that run does not certify it, open loop
    as well; the result is the run that certifies (``feedback`` says which), else the closed-loop
    one. Either is an admissible run of the package's simulator from x0 to upright, checked
    against the limits. The stabiliser is linearised at upright, so far from it (the unlimited
    waist swings to |q2| = 3 rad) it can hurt, while a solve converged tightly enough replays
    open loop."""
    first = replay_run(params, solution, limits, tol, limit_tol, plant_params, feedback, refine)
    if first.ok or not feedback:
        return first
    second = replay_run(params, solution, limits, tol, limit_tol, plant_params, False, refine)
    return second if second.ok else first


def replay_run(
    params: AcrobotParams,
    solution: LimitSolution,
    limits: Limits | None = None,
    tol: float = 1e-2,
    limit_tol: float = 1e-3,
    plant_params: AcrobotParams | None = None,
    feedback: bool = True,
    refine: int = 1,
) -> ReplayResult:
    """One replay of ``solution.tau`` (held on its intervals) from ``solution.x0`` with the
    simulator's compiled RK4 (:func:`atlas_balance.model.kernels.advance`) at the NLP's steps and
    :class:`SimulationOptions`' plant vector. Upright is unstable, so an open-loop replay drifts as
    exp(7 t) times the NLP's defects; with ``feedback`` (default) each interval's torque gets a
    stabiliser on the deviation from the NLP's trajectory, tau = tau_k + K (x_ref - x)
    (:func:`tracking_gain`), saturated at the torque bound: the replayed run is then the certified
    torque history (``max_abs_correction``: how far it departs from the NLP's). ``refine`` > 1
    splits every NLP step into that many simulator steps (a check that the limit is physics, not
    the NLP's integrator)."""
    from ...model.kernels import CMD_WAIST, S_TAU_FF, advance, command_vector
    from ...simulation import SimulationOptions

    limits = limits or Limits()
    st = solution.settings
    tau_bound = float(solution.bounds.get("tau_max", limits.tau_max)) if feedback else math.inf
    # the NLP's RK4 steps: per interval its length over its sub-steps (graded grids differ by segment)
    lengths = np.diff(np.asarray(solution.t, dtype=float))
    subs = _substeps(st, lengths)
    opts = SimulationOptions(tau_max=min(limits.tau_max, tau_bound,
                                         float(np.max(np.abs(solution.tau))) * (1.5 if feedback else 1.01) + 1e-9))
    plant = opts.plant(plant_params or params)
    n = solution.tau.size
    refine = int(refine)
    if refine < 1:
        raise ValueError(f"refine={refine!r} must be a whole number >= 1")
    m = int(subs.sum()) * refine
    xs = np.zeros((m + 1, 4))
    ts = np.zeros(m + 1)
    s = np.array(solution.x0, dtype=float)
    xs[0] = s
    cmd = command_vector()
    ref_cmd = command_vector()
    gain_k = tracking_gain(plant_params or params) if feedback else np.zeros(4)
    max_tau = 0.0
    max_corr = 0.0
    k = 0
    nodes = np.asarray(solution.x, dtype=float)
    for i in range(n):
        ref = nodes[i].copy()
        ref_cmd[CMD_WAIST + S_TAU_FF] = solution.tau[i]
        h = lengths[i] / subs[i] / refine
        for _ in range(subs[i] * refine):
            corr = float(gain_k @ (ref - s)) if feedback else 0.0
            if not math.isfinite(corr):
                corr = 0.0
            cmd[CMD_WAIST + S_TAU_FF] = solution.tau[i] + corr
            max_corr = max(max_corr, abs(corr))
            max_tau = max(max_tau, advance(plant, cmd, s, h, 1))
            if feedback:
                advance(plant, ref_cmd, ref, h, 1)
            k += 1
            xs[k] = s
            ts[k] = ts[k - 1] + h
    fin = xs[-1].copy()
    mq1, mq2, mq2d = (float(np.max(np.abs(xs[:, i]))) for i in (0, 1, 3))

    def within(v, lim):
        return (not math.isfinite(lim)) or v <= lim * (1 + limit_tol) + 1e-12

    wl = (within(mq2, limits.q2_max) and within(mq2d, limits.q2d_max) and within(max_tau, limits.tau_max)
          and mq1 < limits.q1_max)
    err = float(np.max(np.abs(fin))) if np.all(np.isfinite(fin)) else math.inf
    return ReplayResult(
        t=ts, x=xs, final_state=fin, final_error=err, max_abs_q1=mq1,
        max_abs_q2=mq2, max_abs_q2d=mq2d, max_abs_tau2=max_tau, within_limits=bool(wl),
        ok=bool(wl and err <= tol), feedback=bool(feedback), max_abs_correction=max_corr,
    )
