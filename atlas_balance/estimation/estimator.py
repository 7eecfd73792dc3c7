"""The estimator's settings and its Python-level face (docs/estimation.md).

``estimator="kf"`` (or a :class:`KalmanSettings`) puts the compiled filter of :mod:`.kalman`
between the measurement and the controller in every loop; ``"none"`` hands the controller the
raw measurement. :func:`estimator_settings` is the one rule reading such a value.
:class:`StateEstimator` runs the same compiled filter from Python, for the loops that call the
controller from Python (the 3D Atlas loop, the ROS node).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from ..errors import InputError
from . import kalman as KF

ESTIMATORS = ("none", "kf")
#: the noise a perfect sensor is taken to have (the filter needs R > 0)
LEAN_SD_FLOOR = 1e-5
RATE_SD_FLOOR = 1e-4


class EstimatorError(InputError):
    """A bad estimator setting."""


def _sd(name, v, allow_none=True):
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise EstimatorError(f"{name}={v!r} must be a finite standard deviation >= 0")
    return float(v)


@dataclass(frozen=True)
class KalmanSettings:
    """The filter's noise model (SI units).

    lean_sd, lean_rate_sd: the least noise std the filter assumes on the IMU lean and its rate
        [rad, rad/s] (None: LEAN_SD_FLOOR / RATE_SD_FLOOR); a run's larger sensor noise
        (SimulationOptions.angle_noise / rate_noise, the 3D run's lean noise) wins. On a whole
        robot the floor stands for what the acrobot does not model (ROBOT: the pelvis's jitter).
    waist_sd, waist_rate_sd: the same for the waist encoder [rad, rad/s] (None: 0).
    accel_sd: the unmodelled lean acceleration, white [rad/s^2/sqrt(Hz)]: how far the filter
        trusts the acrobot model over the measurement, and so how fast it learns the offset
        (and how much a wrong model misleads it).
    learn_q2, learn_q2d: the offset is learned only while |q2| <= learn_q2 [rad] and
        |q2_dot| <= learn_q2d [rad/s]; elsewhere (a stroke, a waist held bent) it is a consider
        state, held (Schmidt), so that the acrobot model's error there is not taken for an offset.
    linearised: the linearised filter (the model at upright) instead of the extended one; for
        comparison (docs/estimation.md, "Extended, not linearised").
    offset_sd: prior std of the lean offset beta [rad]; offset_drift: its random walk
        [rad/sqrt(s)] (0: a constant offset, estimated ever more firmly).
    """

    lean_sd: float | None = None
    lean_rate_sd: float | None = None
    waist_sd: float | None = None
    waist_rate_sd: float | None = None
    accel_sd: float = 0.3
    offset_sd: float = 0.005
    offset_drift: float = 1e-5
    learn_q2: float = 0.15
    learn_q2d: float = 0.3
    linearised: bool = False

    def __post_init__(self):
        for n in ("lean_sd", "lean_rate_sd", "waist_sd", "waist_rate_sd"):
            _sd(n, getattr(self, n))
        for n in ("accel_sd", "offset_sd", "offset_drift", "learn_q2", "learn_q2d"):
            _sd(n, getattr(self, n), allow_none=False)
        if not isinstance(self.linearised, bool):
            raise EstimatorError(f"linearised={self.linearised!r} must be True or False")
        if not self.accel_sd > 0:
            raise EstimatorError(f"accel_sd={self.accel_sd!r} must be > 0")

    def vector(self, lean_noise=0.0, rate_noise=0.0, waist_noise=None, waist_rate_noise=None, lag=0) -> np.ndarray:
        """The compiled filter's settings (kalman ``KF_*`` layout) for a sensor with these noise
        stds (the run's; the larger of them and a floor set here wins) and ``lag`` control periods
        of measurement delay to predict across."""
        if not (float(lag) == int(lag) and 0 <= int(lag) <= KF.MAX_LAG):
            raise EstimatorError(f"lag={lag!r} must be a whole number of control periods in [0, {KF.MAX_LAG}]")
        waist_noise = lean_noise if waist_noise is None else waist_noise
        waist_rate_noise = rate_noise if waist_rate_noise is None else waist_rate_noise

        def pick(own, run, floor):
            return max(own if own is not None else floor, run)

        v = np.zeros(KF.N_KF)
        v[KF.KF_ON] = 1.0
        v[KF.KF_LEAN_SD] = pick(self.lean_sd, lean_noise, LEAN_SD_FLOOR)
        v[KF.KF_RATE_SD] = pick(self.lean_rate_sd, rate_noise, RATE_SD_FLOOR)
        v[KF.KF_Q2_SD] = pick(self.waist_sd, waist_noise, 0.0)
        v[KF.KF_Q2D_SD] = pick(self.waist_rate_sd, waist_rate_noise, 0.0)
        v[KF.KF_ACCEL_SD] = self.accel_sd
        v[KF.KF_OFFSET_SD] = self.offset_sd
        v[KF.KF_DRIFT_SD] = self.offset_drift
        v[KF.KF_LEARN_Q2] = self.learn_q2
        v[KF.KF_LEARN_Q2D] = self.learn_q2d
        v[KF.KF_LINEARISED] = 1.0 if self.linearised else 0.0
        v[KF.KF_LAG] = float(int(lag))
        return v

    def to_dict(self) -> dict:
        return {"estimator": "kf", **asdict(self)}


#: the filter on a whole robot (the 3D Atlas loop, the ROS node), tuned on the 3D Atlas
#: (docs/estimation.md, "Tuning on the robot"): its model calibrated, so trusted (accel_sd 0.001:
#: a lean bias is learned in seconds, and the estimate is smooth enough for the robot to come to
#: rest under 1 mrad of IMU noise), and what the acrobot does not model (the pelvis's vibration,
#: the foot's compliance) taken as a floor of 2 mrad and 40 mrad/s on the IMU. The default
#: KalmanSettings() (accel_sd 0.3) is the acrobot's with a model known to ~10 %: it trusts the
#: measurement more (the robustness study's parameter rows), and learns an offset slowly.
ROBOT = KalmanSettings(lean_sd=2e-3, lean_rate_sd=0.04, accel_sd=0.001)


def estimator_settings(value, robot: bool = False) -> KalmanSettings | None:
    """The one reading of an estimator setting: "none" (or None) -> None, "kf" -> the default
    KalmanSettings (ROBOT on a whole ``robot``), a KalmanSettings as it is; anything else is an
    EstimatorError naming it."""
    if value is None or (isinstance(value, str) and value == "none"):
        return None
    if isinstance(value, str) and value == "kf":
        return ROBOT if robot else KalmanSettings()
    if isinstance(value, KalmanSettings):
        return value
    raise EstimatorError(f"estimator={value!r} must be one of {', '.join(ESTIMATORS)} or a KalmanSettings")


def estimator_name(value) -> str:
    return "none" if estimator_settings(value) is None else "kf"


class Estimate(NamedTuple):
    """One tick's estimate: the state handed to the controller and the filter's view of it."""

    q: tuple  # (q1_hat, q2) [rad]
    qd: tuple  # (q1_dot_hat, q2_dot) [rad/s]
    offset: float  # beta [rad]: measured lean = q1 + beta
    sd: tuple  # (q1, q1_dot, offset) standard deviations
    held: int  # measurements not used so far (non-finite)


class StateEstimator:
    """The compiled filter driven from Python: ``reset`` on the first measurement, ``update`` on
    each later one (one control period apart), each returning the :class:`Estimate`. The model
    is the controller's (AcrobotParams), as in the compiled loops."""

    def __init__(self, params, settings: KalmanSettings | str = "kf", lean_noise=0.0, rate_noise=0.0,
                 waist_noise=None, waist_rate_noise=None, lag: int = 0):
        s = estimator_settings(settings)
        if s is None:
            raise EstimatorError("StateEstimator needs a filter: settings='kf' or a KalmanSettings")
        self.settings = s
        self.kf = s.vector(lean_noise, rate_noise, waist_noise, waist_rate_noise, lag)
        self.model = tuple(float(v) for v in params.constants)  # a, b, c, d, e
        self.es = np.zeros(KF.N_ES)
        self.dt = math.nan
        self.out = np.zeros(KF.N_ESTIMATE)

    def reset(self, q, qd, dt: float) -> Estimate:
        self.dt = float(dt)
        KF.kf_reset(self.kf, self.es, *self.model, float(q[0]), float(q[1]), float(qd[0]), float(qd[1]))
        return self._estimate(*KF.kf_state(self.kf, self.es, *self.model[:3]))

    def update(self, q, qd) -> Estimate:
        """The estimate after this measurement, predicted across the delay (``lag``) with the
        commands given to :meth:`command`."""
        r = KF.kf_step(self.kf, self.es, *self.model, self.dt, float(q[0]), float(q[1]), float(qd[0]), float(qd[1]))
        return self._estimate(*KF.kf_forward(self.kf, self.es, *self.model, self.dt, *r))

    def command(self, cmd) -> None:
        """The waist command sent this tick (a Command or its five waist fields); a non-finite one
        is not stored (the servo's guard holds the last)."""
        try:
            v = [float(x) for x in (cmd.tau_ff, cmd.q2_ref, cmd.q2d_ref, cmd.kp, cmd.kv)] if hasattr(cmd, "tau_ff") \
                else [float(x) for x in cmd[:5]]
        except (TypeError, ValueError, IndexError):
            return  # not a command: the loop says so (its own check of the controller's return value)
        if all(math.isfinite(x) for x in v):
            KF.kf_command(self.es, *v)

    def _estimate(self, q1, q2, q1d, q2d) -> Estimate:
        KF.kf_outputs(self.kf, self.es, *self.model[:3], q1, q2, q1d, self.out, 0)
        o = self.out
        return Estimate((q1, q2), (q1d, q2d), float(o[2]), (float(o[3]), float(o[4]), float(o[5])),
                        int(self.es[KF.ES_HELD]))

    @property
    def mode_covariance(self) -> tuple[float, float, float]:
        return KF.mode_covariance(self.es)

    @property
    def covariance(self) -> np.ndarray:
        return KF.covariance(self.es)


class Estimated:
    """A controller behind the estimator: itself a controller object (``reset``, ``__call__``),
    for the loops that call the controller from Python (the 3D Atlas loop, the ROS node): each
    call runs the filter on the measured (q, qd) and calls the inner controller on the estimate
    (the compiled loops do the same in their tick, simulation.kernels.estimate). As there, the
    filter's uncertainty of the fall goes into a compiled controller's model vector (``CM_P_*``,
    restored by :meth:`close`), and an inner controller with ``observe_estimate`` gets each
    :class:`Estimate` before its call. ``rows`` keeps the estimate of every call
    (ESTIMATE_NAMES, :meth:`record`); ``last`` is the latest :class:`Estimate`."""

    stateful = True

    def __init__(self, controller, params=None, settings="kf", lean_noise=0.0, rate_noise=0.0, waist_noise=0.0,
                 waist_rate_noise=0.0, lag: int = 0):
        from ..controllers.kernels import CM_P_HH, CM_P_QH, CM_P_QQ

        params = params if params is not None else getattr(controller, "params", None)
        if params is None:
            raise EstimatorError(f"controller {getattr(controller, 'name', type(controller).__name__)!r} has no "
                                 "'params' (AcrobotParams): the estimator runs on the controller's model")
        self.inner = controller
        self.params = params
        self.name = getattr(controller, "name", type(controller).__name__)
        self.filter = StateEstimator(params, settings, lean_noise, rate_noise, waist_noise, waist_rate_noise, lag)
        mv = getattr(controller, "model_vector", None)
        self._slots = [CM_P_QQ, CM_P_QH, CM_P_HH]
        self._cm = mv if isinstance(mv, np.ndarray) else None
        self._saved = self._cm[self._slots].copy() if self._cm is not None else None
        self._observe = getattr(controller, "observe_estimate", None)
        self.rows: list = []
        self.last: Estimate | None = None

    def _pass(self, est: Estimate) -> None:
        if self._cm is not None:
            self._cm[self._slots] = self.filter.mode_covariance
        if self._observe is not None:
            self._observe(est)
        self.rows.append(self.filter.out.copy())
        self.last = est

    def reset(self, t0: float, q, qd, dt: float) -> None:
        """Start the filter on this measurement and the inner controller on its estimate; the call
        at the same instant (every loop calls the controller right after its reset) uses that
        estimate, it is no filter step."""
        self.rows.clear()
        est = self.filter.reset(q, qd, dt)
        self._pass(est)
        self._fresh = True
        self.inner.reset(t0, est.q, est.qd, dt)

    def __call__(self, t: float, q, qd):
        if self.last is None:
            raise EstimatorError("an Estimated controller was called before its reset")
        if self._fresh:
            self._fresh = False
            est = self.last
        else:
            est = self.filter.update(q, qd)
            self._pass(est)
        cmd = self.inner(t, est.q, est.qd)
        self.filter.command(cmd)
        return cmd

    @property
    def internals(self):
        return getattr(self.inner, "internals", None)

    @property
    def gains(self):
        """The inner controller's gains (what a caller that asks a controller for them reads)."""
        return getattr(self.inner, "gains", None)

    def describe(self) -> dict:
        from ..controllers.base import describe_controller

        d = dict(describe_controller(self.inner))
        d["estimator"] = self.filter.settings.to_dict()
        return d

    def record(self) -> dict:
        """The estimate of every call, by name (ESTIMATE_NAMES), as arrays."""
        from ..controllers.kernels import ESTIMATE_NAMES

        a = np.array(self.rows) if self.rows else np.zeros((0, len(ESTIMATE_NAMES)))
        return {n: a[:, i].copy() for i, n in enumerate(ESTIMATE_NAMES)}

    def close(self) -> None:
        """Give the inner controller's model vector back its values (no uncertainty)."""
        if self._cm is not None:
            self._cm[self._slots] = self._saved
