"""The one status rule of every closed loop (the compiled acrobot loops, the Python loop and the
3D Atlas loop), with per-plant parameters in the options vector ``so``.

At each control tick, on the *true* state (q1, q2, q1_dot, q2_dot):

1. ``diverged`` if any entry is non-finite;
2. ``fell`` if |q1| >= fall bound;
3. ``joint_limit`` if q2 leaves [q2_lo, q2_hi] or |q2_dot| > q2d_limit;
4. otherwise a plant-specific fault the caller observed (3D Atlas: ``foot_tipped`` when the
   stance foot rolls onto its edge; ``fell`` when the pelvis drops or the lifted foot touches
   the ground), or none.

The first of these ends the run. At the end of a run that none ended: ``balanced`` when the
state stayed inside the settle band (|q1| <= q1 tol, |q2| <= q2 tol, both rates <= rate tol)
for the last ``settle_hold`` seconds (and the run lasted that long), else ``unsettled``.

So a status answers two questions, reported separately by :func:`upright` and
:func:`settled`: did the robot stay upright within its limits for the whole run (``balanced``
or ``unsettled``), and did it come to rest upright (``balanced``)?

Options vector ``so`` (float64[N_SO]), by index constant:
    SO_CONTROL_DT [s], SO_PHYSICS_DT [s], SO_N_SUB (physics steps per control period),
    SO_FALL_BOUND [rad] on |q1|, SO_Q2_LO, SO_Q2_HI [rad] waist range, SO_Q2D_LIMIT [rad/s],
    SO_SETTLE_Q1_TOL, SO_SETTLE_Q2_TOL [rad], SO_SETTLE_RATE_TOL [rad/s], SO_SETTLE_HOLD [s],
    SO_REACH_FRACTION (sliding phase reached when |sigma| <= fraction |sigma(0)|).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

STATUS_UNSETTLED = 0
STATUS_BALANCED = 1
STATUS_FELL = 2
STATUS_JOINT_LIMIT = 3
STATUS_DIVERGED = 4
STATUS_FOOT_TIPPED = 5
STATUS_NAMES = ("unsettled", "balanced", "fell", "joint_limit", "diverged", "foot_tipped")
UPRIGHT_STATUSES = ("balanced", "unsettled")
NO_FAULT = -1

MESSAGES = {
    "balanced": "upright and at rest within the settle band",
    "fell": "|q1| reached the fall bound",
    "joint_limit": "the waist reached its position or velocity limit",
    "diverged": "the state became non-finite",
    "unsettled": "did not settle upright within the duration",
    "foot_tipped": "the stance foot rolled onto its edge",
}

# options vector layout
(SO_CONTROL_DT, SO_PHYSICS_DT, SO_N_SUB, SO_FALL_BOUND, SO_Q2_LO, SO_Q2_HI, SO_Q2D_LIMIT, SO_SETTLE_Q1_TOL,
 SO_SETTLE_Q2_TOL, SO_SETTLE_RATE_TOL, SO_SETTLE_HOLD, SO_REACH_FRACTION) = range(12)
N_SO = 12

# accumulators of a run in progress (a row of acc per run)
A_STATUS, A_LAST_OUT, A_MAX_Q2, A_MAX_TAU, A_SIGMA0, A_REACH, A_T, A_K = range(8)
N_ACC = 8

# result row of a finished run (R_HELD: commands the guard rejected as non-finite and held)
R_STATUS, R_STEPS, R_SETTLE, R_MAX_Q2, R_MAX_TAU, R_REACH, R_T_END, R_HELD = range(8)
N_RES = 8


def option_vector(control_dt, physics_dt, n_sub, fall_bound, q2_lo, q2_hi, q2d_limit, settle_q1_tol,
                  settle_q2_tol, settle_rate_tol, settle_hold, reach_fraction) -> np.ndarray:
    so = np.zeros(N_SO)
    so[SO_CONTROL_DT], so[SO_PHYSICS_DT], so[SO_N_SUB] = control_dt, physics_dt, n_sub
    so[SO_FALL_BOUND], so[SO_Q2_LO], so[SO_Q2_HI], so[SO_Q2D_LIMIT] = fall_bound, q2_lo, q2_hi, q2d_limit
    so[SO_SETTLE_Q1_TOL], so[SO_SETTLE_Q2_TOL], so[SO_SETTLE_RATE_TOL] = settle_q1_tol, settle_q2_tol, settle_rate_tol
    so[SO_SETTLE_HOLD], so[SO_REACH_FRACTION] = settle_hold, reach_fraction
    return so


def upright(status) -> np.ndarray | bool:
    """Whether a run stayed upright within its limits throughout (status balanced or unsettled)."""
    return np.isin(np.asarray(status).astype(str), UPRIGHT_STATUSES) if np.ndim(status) else str(status) in UPRIGHT_STATUSES


def settled(status) -> np.ndarray | bool:
    """Whether a run came to rest upright (status balanced)."""
    return np.asarray(status).astype(str) == "balanced" if np.ndim(status) else str(status) == "balanced"


class StatusFlags:
    """``upright`` and ``settled`` of a result that has a ``status`` (the two questions above)."""

    @property
    def upright(self) -> bool:
        return upright(self.status)

    @property
    def settled(self) -> bool:
        return settled(self.status)


@njit(cache=True, error_model="numpy", inline="always")
def start(acc, i, t0, q2):
    """Reset the accumulators acc[i] (float64[:, N_ACC], a row per run in progress). (Rows of one
    2-D array rather than row views: a view costs reference-count updates per use; indexing rows
    made a lane's tick about a third cheaper.)"""
    acc[i, A_STATUS] = -1.0
    acc[i, A_LAST_OUT] = t0
    acc[i, A_MAX_Q2] = abs(q2)
    acc[i, A_MAX_TAU] = 0.0
    acc[i, A_SIGMA0] = math.nan
    acc[i, A_REACH] = math.nan
    acc[i, A_T] = t0
    acc[i, A_K] = 0.0


@njit(cache=True, error_model="numpy", inline="always")
def observe(acc, i, so, t, q1, q2, w1, w2, fault):
    """The checks on the true state at the control tick at time t (``fault``: a status code the
    plant observed, or NO_FAULT); returns the status (-1: running)."""
    status = -1
    if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(w1) and math.isfinite(w2)):
        status = STATUS_DIVERGED
    elif abs(q1) >= so[SO_FALL_BOUND]:
        status = STATUS_FELL
    elif q2 > so[SO_Q2_HI] or q2 < so[SO_Q2_LO] or abs(w2) > so[SO_Q2D_LIMIT]:
        status = STATUS_JOINT_LIMIT
    elif fault >= 0:
        status = fault
    if abs(q2) > acc[i, A_MAX_Q2] and math.isfinite(q2):
        acc[i, A_MAX_Q2] = abs(q2)
    tol_w = so[SO_SETTLE_RATE_TOL]
    if not (abs(q1) <= so[SO_SETTLE_Q1_TOL] and abs(q2) <= so[SO_SETTLE_Q2_TOL] and abs(w1) <= tol_w
            and abs(w2) <= tol_w):
        acc[i, A_LAST_OUT] = t
    acc[i, A_STATUS] = status
    acc[i, A_T] = t
    return status


@njit(cache=True, error_model="numpy", inline="always")
def after_control(acc, i, k, t, sigma, reach_frac):
    """Reaching time: the first tick with |sigma| <= reach_frac |sigma(0)|."""
    if k == 0:
        acc[i, A_SIGMA0] = abs(sigma)
    if math.isnan(acc[i, A_REACH]) and math.isfinite(sigma) and abs(sigma) <= reach_frac * acc[i, A_SIGMA0]:
        acc[i, A_REACH] = t
    acc[i, A_K] = k


@njit(cache=True, error_model="numpy", inline="always")
def note_torque(acc, i, tau_abs):
    """Track the largest |tau2| (NaN counts: it is reported, never hidden)."""
    if tau_abs > acc[i, A_MAX_TAU] or (math.isnan(tau_abs) and not math.isnan(acc[i, A_MAX_TAU])):
        acc[i, A_MAX_TAU] = tau_abs


@njit(cache=True, error_model="numpy", inline="always")
def finish(acc, i, t0, hold):
    """(status, control steps done, settle_time, max|q2|, max|tau2|, reach_time, t_end) of run i."""
    status = int(acc[i, A_STATUS])
    t = acc[i, A_T]
    if status < 0:
        if t - acc[i, A_LAST_OUT] >= hold and (t - t0) >= hold:
            status = STATUS_BALANCED
        else:
            status = STATUS_UNSETTLED
    settle = (acc[i, A_LAST_OUT] - t0) if status == STATUS_BALANCED else math.nan
    reach = (acc[i, A_REACH] - t0) if math.isfinite(acc[i, A_REACH]) else math.nan
    return float(status), acc[i, A_K], settle, acc[i, A_MAX_Q2], acc[i, A_MAX_TAU], reach, t - t0


class StatusTracker:
    """The rule above for loops written in Python (the Python loop, the 3D Atlas loop): the same
    compiled functions on a one-row accumulator."""

    def __init__(self, so: np.ndarray, t0: float, q2: float):
        self.so = so
        self.t0 = float(t0)
        self.acc = np.zeros((1, N_ACC))
        start(self.acc, 0, self.t0, float(q2))

    def observe(self, t, q1, q2, w1, w2, fault: int = NO_FAULT) -> int:
        return observe(self.acc, 0, self.so, float(t), float(q1), float(q2), float(w1), float(w2), int(fault))

    def after_control(self, k, t, sigma) -> None:
        after_control(self.acc, 0, int(k), float(t), float(sigma), self.so[SO_REACH_FRACTION])

    def note_torque(self, tau_abs: float) -> None:
        note_torque(self.acc, 0, float(tau_abs))

    def finish(self) -> np.ndarray:
        res = np.zeros(N_RES)
        res[:7] = finish(self.acc, 0, self.t0, self.so[SO_SETTLE_HOLD])
        return res
