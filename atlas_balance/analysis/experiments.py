"""The note's simulation experiments as pure functions (Figs 6-16); plotting is in
:mod:`atlas_balance.plotting.figures`.

For another robot than the note's example (``figures --params``) the runs are scaled to it, so
that an identified Atlas shows the same experiment: the registry's default gains for its kind
(docs/gains.md), the start :func:`figure_start` and the square wave :func:`oscillation_gains`
scaled by the waist inertia felt with the ankle free, b_eff = det M(0) / M11(0) (the waist
swings through the same angles)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..controllers import (
    Oscillation, OscillationGains, SlidingModeGains, SlidingModePD, SlidingModeTorque, Switching,
    SwitchingGains, make_controller,
)
from ..controllers.sliding_mode import effective_waist_inertia
from ..model.dynamics import angular_momentum, displacement, gravity_load, inertia_ratio
from ..model.params import AcrobotParams
from ..simulation import SimulationOptions, SimulationResult, simulate

#: the note's initial condition for Figs 8-16: leaning 0.05 rad left, at rest
NOTE_X0 = (0.05, 0.0, 0.0, 0.0)
#: the note's "about +/- 0.6 rad" waist range: the q2_max of the start lean of other models
NOTE_WAIST_RANGE = 0.6  # rad
#: start lean of a model other than the note's example, as a fraction of its capture bound
START_CAPTURE_FRACTION = 0.5
#: oscillation experiment (Figs 6, 7): torque limit and the drifting start (q1_dot != 0)
OSCILLATION_TAU_MAX = 10.0  # N m; the square wave runs at 9 N m, "near saturation"
OSCILLATION_X0 = (0.0, 0.0, 0.05, 0.0)
OSCILLATION_DURATION = 1.25  # s: 12 velocity reversals at 100 ms
#: the note's "upright" of Figs 9-16 (its convergence claim, ``upright_1mrad_time``): within
#: 1 mrad (2 % of the 0.05 rad start) and 5 mrad/s, a tighter band than the package's settle
#: band (SimulationOptions' settle_angle_tol, settle_rate_tol: 10 mrad, 50 mrad/s)
UPRIGHT_ANGLE_TOL = 1e-3  # rad
UPRIGHT_RATE_TOL = 5e-3  # rad/s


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


def is_note_example(params: AcrobotParams) -> bool:
    """Whether ``params`` is the note's example acrobot (the same constants)."""
    return params.to_dict() == AcrobotParams.seed_example().to_dict()


def figure_start(params: AcrobotParams) -> tuple[float, float, float, float]:
    """The start (q1, q2, q1_dot, q2_dot) of Figs 8-16 for ``params``: the note's NOTE_X0 for the
    note's example, else at rest leaning START_CAPTURE_FRACTION of the linear capture bound
    |b4| q2_max / Kg1 with q2_max = NOTE_WAIST_RANGE, a lean its controllers can be expected to
    recover (Atlas v5 arms-down: 0.015 rad)."""
    if is_note_example(params):
        return NOTE_X0
    from .capture import capture_lean_bound

    return (START_CAPTURE_FRACTION * capture_lean_bound(params, NOTE_WAIST_RANGE), 0.0, 0.0, 0.0)


def oscillation_scale(params: AcrobotParams) -> float:
    """b_eff(params) / b_eff(note's example): the factor on the square wave's torques (1 for
    the example)."""
    return effective_waist_inertia(params) / effective_waist_inertia(AcrobotParams.seed_example())


def oscillation_gains(params: AcrobotParams) -> OscillationGains:
    """The note's square wave (9 N m, 100 ms, hold 10 N m/rad) scaled by :func:`oscillation_scale`."""
    k = oscillation_scale(params)
    g = OscillationGains()
    return OscillationGains(amplitude=g.amplitude * k, half_period=g.half_period, kp_hold=g.kp_hold * k,
                            kd_hold=g.kd_hold * k)


def oscillation_experiment(params: AcrobotParams, coriolis: bool = True,
                           gains: OscillationGains | None = None) -> OscillationExperiment:
    """Figs 6 (coriolis=False) and 7 (coriolis=True): square-wave waist torque, q1 vs q2. Without
    ``gains``, the note's square wave scaled to the model (:func:`oscillation_gains`), with the
    torque limit OSCILLATION_TAU_MAX scaled alike."""
    k = oscillation_scale(params)
    controller = Oscillation(params, gains or oscillation_gains(params))
    res = simulate(params, controller, OSCILLATION_X0, OSCILLATION_DURATION,
                   SimulationOptions(tau_max=OSCILLATION_TAU_MAX * k, coriolis=coriolis))
    q1, q2 = res.q[:, 0], res.q[:, 1]
    slope = fit_fast_move_slope(res.t, q1, q2)
    ratios = -inertia_ratio(params, q2)
    reversals = int(np.sum(np.diff(np.sign(res.qd[:, 1])) != 0))
    return OscillationExperiment(
        result=res, slope=slope,
        ratio_at_mean_q2=float(-inertia_ratio(params, np.mean(np.abs(q2)))),
        ratio_range=(float(ratios.min()), float(ratios.max())), reversals=reversals,
    )


def time_into_band(result: SimulationResult, angle_tol: float, rate_tol: float) -> float:
    """The settle time [s] of ``result`` for another band: the status rule's (simulation.status:
    the last control tick outside |q1|, |q2| <= angle_tol, |q1_dot|, |q2_dot| <= rate_tol, the
    run then inside for its settle_hold to the end), read from the recorded true state, which
    must hold every control tick (record_every=1). NaN when the run does not end inside the
    band for settle_hold, or did not stay upright."""
    t = result.t
    period = 1.0 / result.options["control_rate"]
    if t.size > 1 and not np.allclose(np.diff(t), period, rtol=1e-6, atol=0.0):
        raise ValueError("time_into_band needs every control tick recorded (simulate with record_every=1)")
    if not result.upright:
        return float("nan")
    inside = np.all(np.abs(result.q) <= angle_tol, axis=1) & np.all(np.abs(result.qd) <= rate_tol, axis=1)
    outside = np.flatnonzero(~inside)
    last_out = t[outside[-1]] if outside.size else t[0]
    hold = result.options["settle_hold"]
    if t[-1] - last_out >= hold and t[-1] - t[0] >= hold:
        return float(last_out - t[0])
    return float("nan")


def upright_1mrad_time(result: SimulationResult) -> float:
    """:func:`time_into_band` for the note's upright band (UPRIGHT_ANGLE_TOL, UPRIGHT_RATE_TOL)."""
    return time_into_band(result, UPRIGHT_ANGLE_TOL, UPRIGHT_RATE_TOL)


def sliding_mode_runs(params: AcrobotParams, gains: SlidingModeGains | None = None,
                      x0=None, duration: float = 6.0, options: SimulationOptions | None = None):
    """Figs 9-13 (torque) and 14-16 (PD interface) from the same start (default
    :func:`figure_start`): (torque, pd) results, settled (default ``options``) in the note's
    upright band. Without ``gains``, each controller has the registry's default gains for the
    robot (``make_controller``)."""
    options = options or SimulationOptions(settle_angle_tol=UPRIGHT_ANGLE_TOL, settle_rate_tol=UPRIGHT_RATE_TOL)
    x0 = figure_start(params) if x0 is None else x0
    if gains is None:
        ctrl_t, ctrl_p = make_controller("sliding-torque", params), make_controller("sliding-pd", params)
    else:
        ctrl_t, ctrl_p = SlidingModeTorque(params, gains), SlidingModePD(params, gains)
    torque = simulate(params, ctrl_t, x0, duration, options)
    pd = simulate(params, ctrl_p, x0, duration, options)
    return torque, pd


def switching_run(params: AcrobotParams, gains: SwitchingGains | None = None, x0=None,
                  duration: float = 6.0) -> SimulationResult:
    """Fig 8: the switching strategy from :func:`figure_start` (default), with the registry's
    default gains for the robot unless ``gains`` are given."""
    x0 = figure_start(params) if x0 is None else x0
    ctrl = make_controller("switching", params) if gains is None else Switching(params, gains)
    return simulate(params, ctrl, x0, duration)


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
