"""One simulation entry point, :func:`simulate`, returning a :class:`SimulationResult` with a
status and the recorded signals. Conventions: docs/conventions.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..controllers.base import Controller
from ..errors import InputError
from ..controllers.kernels import INTERNAL_NAMES, N_OUT, control_reset, control_step
from ..model.kernels import accel, plant_vector, servo_torque
from ..model.params import AcrobotParams
from . import kernels as SK
from .kernels import STATUS_NAMES


class SimulationError(InputError):
    """An option or initial state that cannot be simulated."""


@dataclass(frozen=True)
class SimulationOptions:
    """Settings of a run (all SI).

    control_rate: Hz, controller rate (zero-order hold between calls).
    physics_dt:   s, integrator step; must divide the control period (default period/4).
    integrator:   "rk4" (fixed step) or "scipy" (adaptive DOP853 reference, rtol 1e-10).
    tau_max:      N m, waist torque limit (inf: none).
    q2_limit:     rad, waist joint limit; reaching it ends the run as ``joint_limit``.
    q2d_limit:    rad/s, waist velocity limit, likewise.
    fall_bound:   rad, |q1| at which the robot has fallen (default pi/2).
    settle_angle_tol, settle_rate_tol: rad, rad/s; the upright band for "balanced".
    settle_hold:  s, time the state must stay in the band at the end to count as balanced.
    reach_fraction: sliding phase reached when |sigma| <= fraction |sigma(0)|.
    viscous, coulomb: waist friction (N m s/rad, N m); coriolis: include Coriolis terms.
    angle_noise, rate_noise: rad, rad/s std of measurement noise; delay: s of measurement delay.
    seed: noise seed.
    """

    control_rate: float = 1000.0
    physics_dt: float | None = None
    integrator: str = "rk4"
    tau_max: float = math.inf
    q2_limit: float = math.inf
    q2d_limit: float = math.inf
    fall_bound: float = math.pi / 2
    settle_angle_tol: float = 0.01
    settle_rate_tol: float = 0.05
    settle_hold: float = 0.5
    reach_fraction: float = 0.05
    viscous: float = 0.0
    coulomb: float = 0.0
    coriolis: bool = True
    angle_noise: float = 0.0
    rate_noise: float = 0.0
    delay: float = 0.0
    seed: int = 0

    def __post_init__(self):
        def bad(name, why):
            raise SimulationError(f"{name}={getattr(self, name)!r} {why}")

        for name in ("control_rate",):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                bad(name, "must be a finite number > 0")
        if self.physics_dt is not None:
            v = self.physics_dt
            if not (math.isfinite(v) and v > 0):
                bad("physics_dt", "must be a finite number > 0")
            ratio = (1.0 / self.control_rate) / v
            if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
                bad("physics_dt", f"must divide the control period {1.0 / self.control_rate!r} s")
        if self.integrator not in ("rk4", "scipy"):
            bad("integrator", "must be 'rk4' or 'scipy'")
        for name in ("tau_max", "q2_limit", "q2d_limit"):
            v = getattr(self, name)
            if math.isnan(v) or v < 0:
                bad(name, "must be >= 0")
        if not (0 < self.fall_bound <= math.pi / 2):
            bad("fall_bound", "must be in (0, pi/2]")
        for name in ("settle_angle_tol", "settle_rate_tol", "reach_fraction"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                bad(name, "must be a finite number > 0")
        for name in ("settle_hold", "viscous", "coulomb", "angle_noise", "rate_noise", "delay"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                bad(name, "must be a finite number >= 0")
        if round(self.delay * self.control_rate) > SK.MAX_DELAY:
            bad("delay", f"exceeds {SK.MAX_DELAY} control periods")

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_rate

    @property
    def n_sub(self) -> int:
        if self.physics_dt is None:
            return 4
        return int(round(self.control_dt / self.physics_dt))

    @property
    def step(self) -> float:
        return self.control_dt / self.n_sub

    def option_vector(self) -> np.ndarray:
        return np.array(
            [
                self.control_dt, self.step, self.n_sub, self.fall_bound, self.q2_limit,
                self.q2d_limit, self.settle_angle_tol, self.settle_rate_tol, self.settle_hold,
                self.reach_fraction,
            ],
            dtype=np.float64,
        )

    def sensor_vector(self) -> np.ndarray:
        return np.array(
            [self.angle_noise, self.rate_noise, float(round(self.delay * self.control_rate))],
            dtype=np.float64,
        )

    def plant(self, params: AcrobotParams) -> np.ndarray:
        return plant_vector(
            params, tau_max=self.tau_max, viscous=self.viscous, coulomb=self.coulomb,
            coriolis=self.coriolis,
        )

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["physics_dt"] = self.step
        return d


@dataclass
class SimulationResult:
    """Recorded run: signals at the control instants and a status.

    t (n,), q (n, 2), qd (n, 2), tau2 (n,) [N m, the servo torque at each control instant],
    internals: sigma, D, h, g, g_dot, u, phase, b4 (each (n,)), setpoints: tau_ff, q2_ref,
    q2d_ref, kp, kv (each (n,)). status in STATUS_NAMES; times in s (NaN where undefined).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau2: np.ndarray
    internals: dict
    setpoints: dict
    status: str
    settle_time: float
    reach_time: float
    max_abs_q2: float
    max_abs_tau2: float
    params: AcrobotParams
    controller: dict
    options: dict
    plant_params: AcrobotParams | None = None
    message: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def final_state(self) -> np.ndarray:
        return np.concatenate([self.q[-1], self.qd[-1]])

    def summary(self) -> dict:
        def num(v):
            v = float(v)
            return None if not math.isfinite(v) else v

        ctrl = self.controller
        return {
            "status": self.status,
            "message": self.message,
            "settle_time": num(self.settle_time),
            "reach_time": num(self.reach_time) if ctrl.get("controller", "").startswith("sliding") else None,
            "max_abs_q2": num(self.max_abs_q2),
            "max_abs_tau2": num(self.max_abs_tau2),
            "final_state": [num(v) for v in self.final_state],
            "duration": num(self.t[-1] - self.t[0]),
            "params": self.params.to_dict(),
            "controller": ctrl.get("controller"),
            "gains": ctrl.get("gains", {}),
            "gravity_model": ctrl.get("gravity_model"),
            "options": {k: (num(v) if isinstance(v, float) else v) for k, v in self.options.items()},
        }


_MESSAGES = {
    "balanced": "upright and at rest within the settle band",
    "fell": "|q1| reached the fall bound",
    "joint_limit": "the waist reached its position or velocity limit",
    "diverged": "the state became non-finite",
    "unsettled": "did not settle upright within the duration",
}


def _check_state(x0) -> np.ndarray:
    x = np.asarray(x0, dtype=float).reshape(-1)
    if x.shape != (4,):
        raise SimulationError(f"initial state {x0!r} must have 4 entries (q1, q2, q1_dot, q2_dot)")
    names = ("q1", "q2", "q1_dot", "q2_dot")
    for n, v in zip(names, x):
        if not math.isfinite(v):
            raise SimulationError(f"initial {n}={v!r} is not finite")
    if abs(x[0]) >= math.pi / 2:
        raise SimulationError(f"initial q1={x[0]!r} must satisfy |q1| < pi/2 (the robot would be lying down)")
    return x


def _check_duration(duration) -> float:
    try:
        d = float(duration)
    except (TypeError, ValueError):
        raise SimulationError(f"duration={duration!r} is not a number") from None
    if not (math.isfinite(d) and d > 0):
        raise SimulationError(f"duration={duration!r} must be a finite number > 0")
    return d


def simulate(
    params: AcrobotParams,
    controller: Controller,
    x0,
    duration: float,
    options: SimulationOptions | None = None,
    plant_params: AcrobotParams | None = None,
    **option_overrides,
) -> SimulationResult:
    """Simulate the acrobot under ``controller`` from x0 = (q1, q2, q1_dot, q2_dot).

    ``params`` describe the plant; the controller carries its own model (which may differ, e.g.
    in robustness studies; ``plant_params`` overrides the plant if given).  Options are a
    :class:`SimulationOptions` or keyword overrides of its fields.
    """
    if options is None:
        options = SimulationOptions(**option_overrides)
    elif option_overrides:
        options = SimulationOptions(**{**options.__dict__, **option_overrides})
    x = _check_state(x0)
    duration = _check_duration(duration)
    plant_p = plant_params or params
    n_steps = int(round(duration * options.control_rate))
    if n_steps < 1:
        raise SimulationError(f"duration={duration!r} is shorter than one control period")
    n = n_steps + 1
    rec_t = np.zeros(n)
    rec_x = np.zeros((n, 4))
    rec_tau = np.zeros(n)
    rec_out = np.zeros((n, N_OUT))
    res = np.zeros(SK.N_RES)
    s = x.copy()
    if options.integrator == "rk4":
        SK.run_one(
            controller.kind, controller.model_vector, controller.gain_vector, options.plant(plant_p),
            options.option_vector(), options.sensor_vector(), s, 0.0, n_steps, True, rec_t, rec_x,
            rec_tau, rec_out, int(options.seed), res,
        )
    else:
        _run_reference(controller, options, plant_p, s, n_steps, rec_t, rec_x, rec_tau, rec_out, res)
    m = int(res[1]) + 1
    status = STATUS_NAMES[int(res[0])]
    out = rec_out[:m]
    internals = {name: out[:, 5 + i].copy() for i, name in enumerate(INTERNAL_NAMES)}
    setpoints = {k: out[:, i].copy() for i, k in enumerate(("tau_ff", "q2_ref", "q2d_ref", "kp", "kv"))}
    return SimulationResult(
        t=rec_t[:m].copy(), q=rec_x[:m, :2].copy(), qd=rec_x[:m, 2:].copy(), tau2=rec_tau[:m].copy(),
        internals=internals, setpoints=setpoints, status=status, settle_time=float(res[2]),
        reach_time=float(res[5]), max_abs_q2=float(res[3]), max_abs_tau2=float(res[4]),
        params=plant_p, controller=controller.describe(), options=options.to_dict(),
        plant_params=plant_params, message=_MESSAGES[status],
    )


def _run_reference(controller, options, plant_params, s, n_steps, rec_t, rec_x, rec_tau, rec_out, res):
    """The adaptive reference: the same loop with scipy's DOP853 over each control period.

    No noise or delay (it checks integration accuracy only)."""
    from scipy.integrate import solve_ivp

    if options.angle_noise or options.rate_noise or options.delay:
        raise SimulationError("integrator='scipy' does not model sensor noise or delay")
    plant = options.plant(plant_params)
    dt = options.control_dt
    cm, gv = controller.model_vector, controller.gain_vector
    cs = np.zeros_like(controller.cstate)
    out = np.zeros(N_OUT)
    cmd = np.zeros(5)
    control_reset(controller.kind, cm, gv, cs, 0.0, s[0], s[1], s[2], s[3])
    last_out, max_q2, max_tau, reach, status = 0.0, abs(s[1]), 0.0, math.nan, -1
    tol_q, tol_w = options.settle_angle_tol, options.settle_rate_tol
    sigma0 = math.nan
    t = 0.0
    k = 0
    for k in range(n_steps + 1):
        t = k * dt
        if not np.all(np.isfinite(s)):
            status = 4
        elif abs(s[0]) >= options.fall_bound:
            status = 2
        elif abs(s[1]) > options.q2_limit or abs(s[3]) > options.q2d_limit:
            status = 3
        max_q2 = max(max_q2, abs(s[1]))
        if not (abs(s[0]) <= tol_q and abs(s[1]) <= tol_q and abs(s[2]) <= tol_w and abs(s[3]) <= tol_w):
            last_out = t
        control_step(controller.kind, cm, gv, cs, t, dt, s[0], s[1], s[2], s[3], out)
        cmd[:] = out[:5]
        if k == 0:
            sigma0 = abs(out[5])
        if math.isnan(reach) and math.isfinite(out[5]) and abs(out[5]) <= options.reach_fraction * sigma0:
            reach = t
        rec_t[k], rec_x[k], rec_out[k] = t, s, out
        rec_tau[k] = servo_torque(plant, cmd, s[1], s[3])
        if status >= 0 or k == n_steps:
            break

        def rhs(_t, y):
            tau = servo_torque(plant, cmd, y[1], y[3])
            a1, a2 = accel(plant, y[0], y[1], y[2], y[3], tau)
            return [y[2], y[3], a1, a2]

        sol = solve_ivp(rhs, (t, t + dt), s, method="DOP853", rtol=1e-10, atol=1e-12)
        s[:] = sol.y[:, -1]
        max_tau = max(max_tau, abs(rec_tau[k]))
    if status < 0:
        status = 1 if (t - last_out >= options.settle_hold and t >= options.settle_hold) else 0
    res[:7] = [status, k, last_out if status == 1 else math.nan, max_q2, max_tau,
               reach if math.isfinite(reach) else math.nan, t]
