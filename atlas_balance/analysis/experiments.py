"""The note's simulation experiments as pure functions (Figs 6-16).

Each returns plain results (SimulationResult and numbers); plotting lives in
:mod:`atlas_balance.plotting.figures`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..controllers import (
    Oscillation, OscillationGains, SlidingModeGains, SlidingModePD, SlidingModeTorque, Switching,
    SwitchingGains,
)
from ..model.dynamics import angular_momentum, displacement, gravity_load, inertia_ratio
from ..model.params import AcrobotParams
from ..simulation import SimulationOptions, SimulationResult, simulate

#: the note's initial condition for Figs 8-16: leaning 0.05 rad left, at rest
NOTE_X0 = (0.05, 0.0, 0.0, 0.0)
#: oscillation experiment (Figs 6, 7): torque limit and the drifting start (q1_dot != 0)
OSCILLATION_TAU_MAX = 10.0  # N m; the square wave runs at 9 N m, "near saturation"
OSCILLATION_X0 = (0.0, 0.0, 0.05, 0.0)
OSCILLATION_DURATION = 1.25  # s: 12 velocity reversals at 100 ms


@dataclass
class OscillationExperiment:
    result: SimulationResult
    slope: float  # fitted dq1/dq2
    ratio_at_mean_q2: float  # -M12/M11 at the mean |q2|
    ratio_range: tuple[float, float]  # -M12/M11 over the q2 range visited
    reversals: int


def fit_fast_move_slope(t, q1, q2) -> float:
    """Slope m of q1 = m q2 + (c0 + c1 t + c2 t^2): the quadratic absorbs gravity's slow drift."""
    A = np.column_stack([q2, np.ones_like(t), t, t * t])
    coef, *_ = np.linalg.lstsq(A, q1, rcond=None)
    return float(coef[0])


def oscillation_experiment(params: AcrobotParams, coriolis: bool = True,
                           gains: OscillationGains | None = None) -> OscillationExperiment:
    """Figs 6 (coriolis=False) and 7 (coriolis=True): square-wave waist torque, q1 vs q2."""
    controller = Oscillation(params, gains)
    res = simulate(params, controller, OSCILLATION_X0, OSCILLATION_DURATION,
                   SimulationOptions(tau_max=OSCILLATION_TAU_MAX, coriolis=coriolis))
    q1, q2 = res.q[:, 0], res.q[:, 1]
    slope = fit_fast_move_slope(res.t, q1, q2)
    ratios = -inertia_ratio(params, q2)
    reversals = int(np.sum(np.diff(np.sign(res.qd[:, 1])) != 0))
    return OscillationExperiment(
        result=res, slope=slope,
        ratio_at_mean_q2=float(-inertia_ratio(params, np.mean(np.abs(q2)))),
        ratio_range=(float(ratios.min()), float(ratios.max())), reversals=reversals,
    )


def sliding_mode_runs(params: AcrobotParams, gains: SlidingModeGains | None = None,
                      x0=NOTE_X0, duration: float = 6.0, options: SimulationOptions | None = None):
    """Figs 9-13 (torque) and 14-16 (PD interface) from the same start: (torque, pd) results."""
    options = options or SimulationOptions(settle_angle_tol=1e-3, settle_rate_tol=5e-3)
    torque = simulate(params, SlidingModeTorque(params, gains), x0, duration, options)
    pd = simulate(params, SlidingModePD(params, gains), x0, duration, options)
    return torque, pd


def switching_run(params: AcrobotParams, gains: SwitchingGains | None = None, x0=NOTE_X0,
                  duration: float = 6.0) -> SimulationResult:
    """Fig 8: the switching strategy from the note's start."""
    return simulate(params, Switching(params, gains), x0, duration)


def phase_states(result: SimulationResult) -> list[dict]:
    """State at the entry of each switching phase (the squares of Fig 8)."""
    from ..controllers.switching import PHASE_NAMES

    out = []
    phase = result.internals["phase"]
    for k, name in enumerate(PHASE_NAMES):
        idx = np.flatnonzero(phase == k)
        if idx.size:
            i = int(idx[0])
            out.append({"phase": name, "t": float(result.t[i]), "q1": float(result.q[i, 0]),
                        "q2": float(result.q[i, 1]), "q1_dot": float(result.qd[i, 0]),
                        "q2_dot": float(result.qd[i, 1])})
    return out


def first_waist_motion_sign(result: SimulationResult, threshold: float = 1e-3) -> float:
    """Sign of q2 when the waist first moves more than ``threshold`` rad from its start."""
    dq2 = result.q[:, 1] - result.q[0, 1]
    idx = np.flatnonzero(np.abs(dq2) > threshold)
    return float(np.sign(dq2[idx[0]])) if idx.size else 0.0


def momentum_balance_residual(params: AcrobotParams, result: SimulationResult) -> float:
    """max |dh/dt + g(1)| / max |g(1)| along a run (eq. 6), dh/dt by central differences."""
    h = angular_momentum(params, result.q, result.qd)
    g1 = gravity_load(params, result.q)
    t = result.t
    dh = (h[2:] - h[:-2]) / (t[2:] - t[:-2])
    return float(np.max(np.abs(dh + g1[1:-1])) / max(np.max(np.abs(g1)), 1e-12))


def displacement_rate_residual(params: AcrobotParams, result: SimulationResult) -> float:
    """max |dD/dt - (h + d1)| / max |h + d1| along a run (eq. 11)."""
    from ..model.dynamics import displacement_rate

    D = displacement(params, result.q)
    t = result.t
    dD = (D[2:] - D[:-2]) / (t[2:] - t[:-2])
    rate = displacement_rate(params, result.q, result.qd)[1:-1]
    return float(np.max(np.abs(dD - rate)) / max(np.max(np.abs(rate)), 1e-12))


def max_trajectory_difference(a: SimulationResult, b: SimulationResult) -> dict:
    n = min(len(a.t), len(b.t))
    return {
        "max_abs_dq1": float(np.max(np.abs(a.q[:n, 0] - b.q[:n, 0]))),
        "max_abs_dq2": float(np.max(np.abs(a.q[:n, 1] - b.q[:n, 1]))),
        "max_abs_dtau2": float(np.max(np.abs(a.tau2[:n] - b.tau2[:n]))),
        "max_abs_tau2": float(max(np.max(np.abs(a.tau2[:n])), np.max(np.abs(b.tau2[:n])))),
    }
