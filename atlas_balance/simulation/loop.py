"""The Python loop: any object with the controller interface (``reset``, ``__call__``), run with
exactly the tick of the compiled :func:`~.kernels.run_one` — the same status rule, measurement
delay and noise (from the same random stream), zero-order hold, servo, limits and physics
(the compiled RK4, or scipy's adaptive DOP853 as an accuracy reference). A compiled controller
run here gives run_one's trajectory (tests/test_python_loop.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..controllers.base import Command
from ..controllers.kernels import CM_A, CM_B, CM_C, CM_P_HH, CM_P_QH, CM_P_QQ, INTERNAL_NAMES, N_OUT, OUT_SIGMA
from ..estimation.kalman import N_ES
from ..errors import InputError
from ..model.kernels import N_CMD, accel, advance, guard_command, servo_torque
from . import kernels as SK
from .status import R_HELD, SO_CONTROL_DT, SO_N_SUB, SO_PHYSICS_DT, StatusTracker


class ControllerCallError(InputError):
    """A controller object that returned something other than a command."""


@njit(cache=True)
def seed_noise(seed):
    """Seed the compiled random stream that measurement noise draws from (as run_one does)."""
    np.random.seed(seed)


@njit(cache=True, error_model="numpy")
def _measure(buf, k, delay, noisy, sensor, q1, q2, w1, w2):
    return SK.measure(buf, 0, k, delay, noisy, sensor, q1, q2, w1, w2)


@njit(cache=True, error_model="numpy")
def _estimate(sensor, es, cm, k, dt, m0, m1, m2, m3):
    return SK.estimate(sensor, es, cm, k, dt, m0, m1, m2, m3)


@njit(cache=True, error_model="numpy")
def _record_estimate(sensor, es, cm, out, e0, e1, e2):
    SK.record_estimate(sensor, es, cm, out, e0, e1, e2)


@njit(cache=True, error_model="numpy")
def _record_command(sensor, es, out):
    SK.record_command(sensor, es, out)


def _estimator_model(controller):
    """The model vector the estimator reads and writes its uncertainty into: a compiled
    controller's own (so its law sees the uncertainty, as in run_one), else one built from the
    controller's ``params`` (an object without them cannot run behind the estimator)."""
    from ..controllers.base import controller_model

    mv = getattr(controller, "model_vector", None)
    if isinstance(mv, np.ndarray):
        return mv
    params = getattr(controller, "params", None)
    if params is None:
        raise ControllerCallError(f"controller {getattr(controller, 'name', type(controller).__name__)!r} has no "
                                  "'params' (AcrobotParams): the estimator runs on the controller's model")
    return controller_model(params)[0]


def _command_vector(cmd, out: np.ndarray, who) -> None:
    """Write a controller's return value into the command part of ``out``."""
    if isinstance(cmd, Command):
        cmd.to_vector(out[:N_CMD])
        return
    try:
        Command(*cmd).to_vector(out[:N_CMD])
    except (TypeError, ValueError):
        raise ControllerCallError(
            f"controller {who!r} returned {cmd!r}; it must return a Command(tau_ff, q2_ref, q2d_ref, kp, kv)"
        ) from None


def _internals(controller, out: np.ndarray) -> None:
    vals = getattr(controller, "internals", None)
    if not vals:
        return
    for i, name in enumerate(INTERNAL_NAMES):
        v = vals.get(name) if hasattr(vals, "get") else None
        if v is not None:
            out[OUT_SIGMA + i] = float(v)


def rk4_physics(plant, cmd, s, so) -> float:
    """The compiled RK4 over one control period (what run_one integrates)."""
    return advance(plant, cmd, s, so[SO_PHYSICS_DT], int(so[SO_N_SUB]))


def scipy_physics(plant, cmd, s, so) -> float:
    """scipy's adaptive DOP853 (rtol 1e-10, atol 1e-12) over one control period: an accuracy
    reference for the fixed-step RK4. Returns |tau2| at the period's start."""
    from scipy.integrate import solve_ivp

    def rhs(_t, y):
        tau = servo_torque(plant, cmd, y[1], y[3])
        a1, a2 = accel(plant, y[0], y[1], y[2], y[3], tau)
        return [y[2], y[3], a1, a2]

    sol = solve_ivp(rhs, (0.0, so[SO_CONTROL_DT]), s, method="DOP853", rtol=1e-10, atol=1e-12)
    tau0 = abs(servo_torque(plant, cmd, s[1], s[3]))
    s[:] = sol.y[:, -1]
    return tau0


def run_python(controller, plant, so, sensor, s, t0, n_steps, record, rec_t, rec_x, rec_tau, rec_out, seed, res,
               physics=rk4_physics) -> None:
    """:func:`~.kernels.run_one` for a controller object: same arguments (the controller in place
    of the compiled law), same semantics."""
    dt = so[SO_CONTROL_DT]
    noisy = sensor[SK.SE_ANGLE_NOISE] > 0.0 or sensor[SK.SE_RATE_NOISE] > 0.0
    delay = int(sensor[SK.SE_DELAY])
    if noisy:
        seed_noise(int(seed))
    buf = np.zeros((1, SK.MAX_DELAY + 1, 4))
    for j in range(SK.MAX_DELAY + 1):
        buf[0, j] = s
    out = np.zeros(N_OUT)
    cmd = np.zeros(N_CMD)
    last = np.zeros(N_CMD)
    held = 0
    filtered = sensor[SK.SE_KF + SK.KF_ON] != 0.0
    es = np.zeros(N_ES)
    cm = _estimator_model(controller) if filtered else np.zeros(1)
    cm_before = cm[[CM_P_QQ, CM_P_QH, CM_P_HH]].copy() if filtered else None
    rule = StatusTracker(so, t0, s[1])
    who = getattr(controller, "name", type(controller).__name__)
    for k in range(n_steps + 1):
        t = t0 + k * dt
        status = rule.observe(t, s[0], s[1], s[2], s[3])
        m = _measure(buf, k, delay, noisy, sensor, s[0], s[1], s[2], s[3])
        if filtered:
            m = _estimate(sensor, es, cm, k, dt, *m)
            observe = getattr(controller, "observe_estimate", None)
            if observe is not None:
                observe(_estimate_of(sensor[SK.SE_KF:SK.SE_KF + SK.N_KF], es, cm, m))
        if k == 0:
            controller.reset(t0, (m[0], m[1]), (m[2], m[3]), dt)
        last_tick = status >= 0 or k == n_steps
        keep = record > 0 and (k % record == 0 or last_tick)
        if status < 0 or keep:
            out[:N_CMD] = 0.0
            out[N_CMD:] = math.nan
            _command_vector(controller(t, (m[0], m[1]), (m[2], m[3])), out, who)
            _internals(controller, out)
            if filtered:
                _record_estimate(sensor, es, cm, out, m[0], m[1], m[2])
            held += guard_command(plant, out, last)
            if filtered:
                _record_command(sensor, es, out)
        cmd[:] = out[:N_CMD]
        rule.after_control(k, t, out[OUT_SIGMA])
        if keep:
            row = (k + record - 1) // record  # as run_one: every record-th tick and the last
            rec_t[row] = t
            rec_x[row] = s
            rec_tau[row] = servo_torque(plant, cmd, s[1], s[3])
            rec_out[row] = out
        if last_tick:
            break
        rule.note_torque(physics(plant, cmd, s, so))
    res[:] = rule.finish()
    res[R_HELD] = held
    if filtered:  # the controller's own model vector is left as it was
        cm[[CM_P_QQ, CM_P_QH, CM_P_HH]] = cm_before


def _estimate_of(kf, es, cm, m):
    """The Estimate of this tick for a controller's ``observe_estimate`` (the same numbers the run
    records)."""
    from ..estimation.estimator import Estimate
    from ..estimation.kalman import ES_HELD, N_ESTIMATE, kf_outputs

    o = np.zeros(N_ESTIMATE)
    kf_outputs(kf, es, cm[CM_A], cm[CM_B], cm[CM_C], m[0], m[1], m[2], o, 0)
    return Estimate((m[0], m[1]), (m[2], m[3]), float(o[2]), (float(o[3]), float(o[4]), float(o[5])),
                    int(es[ES_HELD]))
