"""One simulation entry point, :func:`simulate`, returning a :class:`SimulationResult` with a
status and the recorded signals. Conventions: docs/conventions.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .. import rules
from ..controllers.base import check_controller, compiled_kernel, describe_controller
from ..controllers.kernels import INTERNAL_NAMES, N_OUT, OUT_ESTIMATE, OUT_SIGMA
from ..errors import InputError
from ..estimation.estimator import EstimatorError, KalmanSettings, estimator_settings
from ..estimation.kalman import ESTIMATE_NAMES, N_KF
from ..model.kernels import CMD_ANKLE, CMD_WAIST, SERVO_FIELDS, SERVO_SIZE, plant_vector
from ..model.limits import OPTION_NAMES, WaistLimitError, WaistLimits, waist_limit
from ..model.params import AcrobotParams
from ..sizes import BYTES_PER_RECORDED_STEP, MAX_RECORDED_STEPS, MAX_RUN_STEPS, check_size, count
from . import kernels as SK
from . import status as ST
from .loop import rk4_physics, run_python, scipy_physics
from .status import MESSAGES, STATUS_NAMES


class SimulationError(InputError):
    """An option or initial state that cannot be simulated."""


class SimulationLimitError(SimulationError, WaistLimitError):
    """A waist limit option (tau_max, q2_limit, q2d_limit) that breaks the waist limits' rule."""


MAX_SUBSTEPS = 10_000  # integrator steps per control period


def control_steps(duration: float, options, recorded: bool, record_every: int = 1) -> int:
    """Control periods of a run, checked before anything is allocated: a recorded run keeps
    every ``record_every``-th step (atlas_balance.sizes: MAX_RECORDED_STEPS rows, about 400
    bytes each), a batch run none (MAX_RUN_STEPS keeps it a machine integer and finite in time)."""
    steps = duration * options.control_rate
    what = (f"a recorded run of {count(steps / record_every)} control steps (duration {duration:g} s at "
            f"{options.control_rate:g} Hz" + (f", every {record_every}th step kept)" if record_every > 1 else ")"))
    if recorded:
        check_size(steps / record_every, MAX_RECORDED_STEPS, what, BYTES_PER_RECORDED_STEP, SimulationError,
                   "shorten the duration, lower the control rate or record every N-th step (record_every)")
        check_size(steps, MAX_RUN_STEPS, f"a run of {count(steps)} control steps (duration {duration:g} s at "
                   f"{options.control_rate:g} Hz)", 0, SimulationError, "shorten the duration or lower the control rate")
    else:
        check_size(steps, MAX_RUN_STEPS, f"a run of {count(steps)} control steps (duration {duration:g} s at "
                   f"{options.control_rate:g} Hz)", 0, SimulationError,
                   "shorten the duration or lower the control rate")
    n_steps = int(round(steps))
    if n_steps < 1:
        raise SimulationError(f"duration={duration!r} is shorter than one control period")
    return n_steps


@dataclass(frozen=True)
class SimulationOptions:
    """Settings of a run (all SI).

    control_rate: Hz, controller rate (zero-order hold between calls).
    physics_dt:   s, integrator step; must divide the control period (default period/4).
    integrator:   "rk4" (fixed step) or "scipy" (adaptive DOP853 reference, rtol 1e-10).
    tau_max:      N m, waist torque limit (inf: none).
    q2_limit:     rad, waist joint limit; reaching it ends the run as ``joint_limit``.
    q2d_limit:    rad/s, waist velocity limit, likewise. These three are :attr:`limits`
                  (model.limits.WaistLimits' tau_max, q2_max, q2d_max, and its rule: > 0, inf: none).
    fall_bound:   rad, |q1| at which the robot has fallen (default pi/2).
    settle_angle_tol, settle_rate_tol: rad, rad/s; the upright band for "balanced".
    settle_hold:  s, time the state must stay in the band at the end to count as balanced.
    reach_fraction: sliding phase reached when |sigma| <= fraction |sigma(0)|.
    viscous, coulomb: waist friction (N m s/rad, N m); coriolis: include Coriolis terms.
    angle_noise, rate_noise: rad, rad/s std of white measurement noise (angle_noise on both
                  measured angles q1 and q2, rate_noise on both rates); delay: s of measurement
                  delay, rounded to whole control periods, at most simulation.kernels.MAX_DELAY.
    lean_bias:    rad, a sensor bias on the measured lean: measured q1 = true q1 + lean_bias
                  (after the delay, with the noise); |lean_bias| < fall_bound.
    seed: noise seed.
    ankle_tau_max: N m, stance-ankle torque limit; 0 (default): the note's passive ankle, whatever
                  the controller's ankle command.
    estimator:    "none" (the controller reads the measurement), "kf" or a
                  estimation.KalmanSettings (the controller reads the filter's estimate, the filter
                  told the sensor's noise above: docs/estimation.md).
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
    ankle_tau_max: float = 0.0
    lean_bias: float = 0.0
    estimator: object = "none"

    def __post_init__(self):
        def bad(name, why):
            raise SimulationError(f"{name}={getattr(self, name)!r} {why}")

        rules.CONTROL_RATE(self.control_rate, "control_rate", SimulationError)
        if self.physics_dt is not None:
            v = rules.POSITIVE(self.physics_dt, "physics_dt", SimulationError)
            ratio = (1.0 / self.control_rate) / v
            if ratio > MAX_SUBSTEPS + 0.5:
                bad("physics_dt", f"gives {ratio:.3g} integrator steps per control period (at most {MAX_SUBSTEPS})")
            if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
                bad("physics_dt", f"must divide the control period {1.0 / self.control_rate!r} s")
        if self.integrator not in ("rk4", "scipy"):
            bad("integrator", "must be 'rk4' or 'scipy'")
        for name in OPTION_NAMES.values():
            object.__setattr__(self, name, waist_limit(name, getattr(self, name), SimulationLimitError))
        if math.isnan(self.ankle_tau_max) or self.ankle_tau_max < 0:
            bad("ankle_tau_max", "must be >= 0")
        rules.FALL_BOUND(self.fall_bound, "fall_bound", SimulationError)
        for name in ("settle_angle_tol", "settle_rate_tol", "reach_fraction"):
            rules.POSITIVE(getattr(self, name), name, SimulationError)
        for name in ("settle_hold", "viscous", "coulomb", "angle_noise", "rate_noise", "delay"):
            rules.NON_NEGATIVE(getattr(self, name), name, SimulationError)
        rules.SEED(self.seed, "seed", SimulationError)
        rules.delay_within(self.control_rate, SK.MAX_DELAY)(self.delay, "delay", SimulationError)
        rules.lean_bias_within(self.fall_bound)(self.lean_bias, "lean_bias", SimulationError)
        try:
            estimator_settings(self.estimator)
        except EstimatorError as err:
            raise SimulationError(str(err)) from None

    @property
    def limits(self) -> WaistLimits:
        """The waist limits of the run (tau_max, q2_limit, q2d_limit as a WaistLimits)."""
        return WaistLimits.from_options(self)

    def with_limits(self, limits) -> "SimulationOptions":
        """These options with the waist limits ``limits`` (anything ``WaistLimits.of`` reads)."""
        return replace(self, **WaistLimits.of(limits).options())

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
        """The status rule's and loop's options (:mod:`.status` layout)."""
        return ST.option_vector(
            self.control_dt, self.step, self.n_sub, self.fall_bound, -self.q2_limit, self.q2_limit,
            self.q2d_limit, self.settle_angle_tol, self.settle_angle_tol, self.settle_rate_tol, self.settle_hold,
            self.reach_fraction)

    def sensor_vector(self) -> np.ndarray:
        v = np.zeros(SK.N_SENSOR)
        v[SK.SE_ANGLE_NOISE], v[SK.SE_RATE_NOISE] = self.angle_noise, self.rate_noise
        v[SK.SE_DELAY] = float(round(self.delay * self.control_rate))
        v[SK.SE_LEAN_BIAS] = self.lean_bias
        kf = estimator_settings(self.estimator)
        if kf is not None:
            v[SK.SE_KF:SK.SE_KF + N_KF] = kf.vector(self.angle_noise, self.rate_noise, lag=v[SK.SE_DELAY])
        return v

    def plant(self, params: AcrobotParams) -> np.ndarray:
        return plant_vector(
            params, tau_max=self.tau_max, viscous=self.viscous, coulomb=self.coulomb,
            coriolis=self.coriolis, ankle_tau_max=self.ankle_tau_max,
        )

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["physics_dt"] = self.step
        kf = estimator_settings(self.estimator)
        d["estimator"] = "none" if kf is None else ("kf" if kf == KalmanSettings() else kf.to_dict())
        return d


@dataclass
class SimulationResult(ST.StatusFlags):
    """Recorded run: signals at the control instants and a status.

    t (n,), q (n, 2), qd (n, 2), tau2 (n,) [N m, the servo torque at each control instant],
    internals: sigma, D, h, g, g_dot, u, phase, b4 (each (n,)), setpoints: tau_ff, q2_ref,
    q2d_ref, kp, kv (each (n,)). status in STATUS_NAMES; times in s (NaN where undefined).
    ``upright``: the run stayed upright within its limits; ``settled``: it came to rest upright
    (simulation.status). ``held_commands``: control periods whose command was non-finite, so the
    guard held the last finite one (model.kernels.guard_command). ``estimate``: with an estimator,
    what it handed the controller and its uncertainty (estimation.kalman.ESTIMATE_NAMES: q1_hat,
    q1_dot_hat, offset_hat and their stds, each (n,)); empty without one.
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
    held_commands: int = 0
    extra: dict = field(default_factory=dict)
    estimate: dict = field(default_factory=dict)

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
            "upright": self.upright,
            "settled": self.settled,
            "settle_time": num(self.settle_time),
            "settle_band": {"angle": self.options.get("settle_angle_tol"), "rate": self.options.get("settle_rate_tol"),
                            "hold": self.options.get("settle_hold")},
            "reach_time": num(self.reach_time) if ctrl.get("has_sigma") else None,
            "max_abs_q2": num(self.max_abs_q2),
            "max_abs_tau2": num(self.max_abs_tau2),
            "held_commands": self.held_commands,
            "estimator": self.options.get("estimator", "none"),
            "final_estimate": ({k: num(v[-1]) for k, v in self.estimate.items()} if self.estimate else None),
            "final_state": [num(v) for v in self.final_state],
            "duration": num(self.t[-1] - self.t[0]),
            "params": self.params.to_dict(),
            "controller": ctrl.get("controller"),
            "gains": ctrl.get("gains", {}),
            "gravity_model": ctrl.get("gravity_model"),
            "options": {k: (num(v) if isinstance(v, float) else v) for k, v in self.options.items()},
        }


def _check_state(x0) -> np.ndarray:
    x = np.asarray(x0, dtype=float).reshape(-1)
    if x.shape != (4,):
        raise SimulationError(f"initial state {x0!r} must have 4 entries (q1, q2, q1_dot, q2_dot)")
    for n, v in zip(("q1", "q2", "q1_dot", "q2_dot"), x):
        rules.FINITE(float(v), f"initial {n}", SimulationError)
    rules.LEAN(float(x[0]), "initial q1", SimulationError)
    return x


def _check_record_every(v) -> int:
    return rules.whole_in(1)(v, "record_every", SimulationError)


def _check_duration(duration) -> float:
    return rules.DURATION(duration, "duration", SimulationError)


def with_overrides(options: SimulationOptions | None, overrides: dict) -> SimulationOptions:
    """``options`` (default: SimulationOptions()) with keyword ``overrides`` of its fields, as
    :func:`simulate` and ``simulate_batch`` take them."""
    if options is None:
        return SimulationOptions(**overrides)
    if not isinstance(options, SimulationOptions):
        raise SimulationError(f"options={options!r} must be a SimulationOptions")
    return replace(options, **overrides) if overrides else options


def simulate(
    params: AcrobotParams,
    controller,
    x0,
    duration: float,
    options: SimulationOptions | None = None,
    plant_params: AcrobotParams | None = None,
    record_every: int = 1,
    **option_overrides,
) -> SimulationResult:
    """Simulate the acrobot under ``controller`` from x0 = (q1, q2, q1_dot, q2_dot).

    ``controller`` is any object with the controller interface (controllers.base): a compiled
    controller runs in the compiled loop (:func:`.kernels.run_one`), any other object in the
    Python loop (:func:`.loop.run_python`) with the same tick and status rule. ``params``
    describe the plant; the controller carries its own model (which may differ, e.g. in
    robustness studies; ``plant_params`` overrides the plant if given). Options are a
    :class:`SimulationOptions` or keyword overrides of its fields. ``record_every`` N keeps every
    N-th control tick and the last one (decimated recording: an hour at 1 kHz is 1.2 GB at
    N = 1, 12 MB at N = 100); the status and metrics always see every tick.
    """
    options = with_overrides(options, option_overrides)
    check_controller(controller)
    x = _check_state(x0)
    duration = _check_duration(duration)
    plant_p = plant_params or params
    every = _check_record_every(record_every)
    n_steps = control_steps(duration, options, recorded=True, record_every=every)
    n = SK.recorded_rows(n_steps + 1, every)
    rec_t = np.zeros(n)
    rec_x = np.zeros((n, 4))
    rec_tau = np.zeros(n)
    rec_out = np.zeros((n, N_OUT))
    res = np.zeros(ST.N_RES)
    s = x.copy()
    args = (options.plant(plant_p), options.option_vector(), options.sensor_vector(), s, 0.0, n_steps, every,
            rec_t, rec_x, rec_tau, rec_out, int(options.seed), res)
    kernel = compiled_kernel(controller)
    if kernel is not None and options.integrator == "rk4":
        law, cm, gains = kernel
        SK.run_one(*law.functions, cm, gains, *args)
    else:
        run_python(controller, *args, physics=rk4_physics if options.integrator == "rk4" else scipy_physics)
    m = SK.recorded_rows(int(res[ST.R_STEPS]) + 1, every)
    status = STATUS_NAMES[int(res[ST.R_STATUS])]
    out = rec_out[:m]
    internals = {name: out[:, OUT_SIGMA + i].copy() for i, name in enumerate(INTERNAL_NAMES)}
    setpoints = {k: out[:, CMD_WAIST + i].copy() for i, k in enumerate(("tau_ff", "q2_ref", "q2d_ref", "kp", "kv"))}
    estimate = ({n: out[:, OUT_ESTIMATE + i].copy() for i, n in enumerate(ESTIMATE_NAMES)}
                if estimator_settings(options.estimator) is not None else {})
    if np.any(out[:, CMD_ANKLE:CMD_ANKLE + SERVO_SIZE]):  # an ankle command: recorded beside the waist's
        setpoints.update({f"ankle_{k}": out[:, CMD_ANKLE + i].copy() for i, k in enumerate(SERVO_FIELDS)})
    return SimulationResult(
        t=rec_t[:m].copy(), q=rec_x[:m, :2].copy(), qd=rec_x[:m, 2:].copy(), tau2=rec_tau[:m].copy(),
        internals=internals, setpoints=setpoints, status=status, settle_time=float(res[ST.R_SETTLE]),
        reach_time=float(res[ST.R_REACH]), max_abs_q2=float(res[ST.R_MAX_Q2]), max_abs_tau2=float(res[ST.R_MAX_TAU]),
        params=plant_p, controller=_describe(controller), options=options.to_dict(),
        plant_params=plant_params, message=MESSAGES[status], held_commands=int(res[ST.R_HELD]), estimate=estimate,
    )


def _describe(controller) -> dict:
    from ..controllers.registry import spec_of

    d = describe_controller(controller)
    spec = spec_of(controller)
    d["has_sigma"] = bool(spec.has_sigma) if spec is not None else "sigma" in (getattr(controller, "internals", None) or {})
    return d
