"""Whole-robot single-support balance in MuJoCo, with the acrobot controllers on back_bkx.

The loop (1 kHz control by default, physics step 1 ms), :class:`AtlasStepper`, the one loop of
:meth:`AtlasBalance.run` and of the ROS simulator node:

1. place the robot at the posture, stance ankle roll at akx_posture + theta0 + lean, foot flat;
2. settle 0.3 s with the stance ankle locked by a stiff servo (contact comes to rest);
3. release the ankle (servo gains exactly zero: zero ankle torque from then on), and run:
   each control period, after ``mj_step1`` (kinematics of the current state), measure
   q1 = theta - theta0 (theta: absolute lean of the talus about -x), q2 = -(back_bkx -
   back_bkx_posture) and their rates, call the controller, and write its command to the
   back_bkx servo as joint-space set-points; the servo (force-limited to the URDF effort,
   position-limited by the joint range) runs at the physics rate with those set-points.

A constant waist feed-forward equal to the static waist gravity torque at the balanced pose is
added (``gravity_ff``): the acrobot model has none at its upright (it assumes link 2's COM on the
link line), the real upper body does (its COM is ~0.09 rad off the link-1 line).
"""

from __future__ import annotations

import math
import struct
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import rules
from ..controllers import check_controller, drives_waist, get as get_controller
from ..controllers.base import compiled_kernel, describe_controller
from ..errors import InputError
from ..identification.reduce import SWING_LIFT, WAIST_JOINT, Identification, identify
from ..estimation.estimator import ROBOT, Estimated, EstimatorError, estimator_settings
from ..model.kernels import N_CMD, guard_command, plant_vector
from ..model.limits import JOINT_MARGIN, WaistLimits, joint_limits, planning_limits
from ..simulation import status as ST
from ..simulation.kernels import MAX_DELAY
from ..simulation.warmup import warm_status_and_guard
from .model import AtlasModel, build_model, import_mujoco, place, talus_reference

STATUSES = ST.STATUS_NAMES
FALL_BOUND = 0.3  # rad of q1
#: an initial lean of the 3D robot [rad]: |lean| < FALL_BOUND
LEAN_RULE = rules.lean_within(FALL_BOUND)
#: a bias on the measured lean of the 3D robot [rad] (measured = true + bias): |bias| < FALL_BOUND
LEAN_BIAS_RULE = rules.lean_bias_within(FALL_BOUND)
FOOT_TIP_BOUND = 0.05  # rad of stance-foot roll
PELVIS_DROP = 0.3  # m: the pelvis this far below its start counts as fallen
PUSH_DURATION = 0.05  # s
#: how the controller measures q1 (AtlasBalance.run): the talus roll, the pelvis IMU, the ankle angle
LEAN_SOURCES = ("talus", "imu", "ankle")
CONTROL_RATE = 1000.0  # Hz: AtlasBalance's default


class AtlasSimError(InputError):
    pass


@dataclass
class AtlasResult(ST.StatusFlags):
    """Signals at the control instants (n,) / (n, 2) and the run's status.

    q, qd: acrobot coordinates (q1 = lean from the balanced pose, q2 = waist), rad, rad/s;
    back_bkx, ankle: URDF joint angles; back_torque, ankle_torque: joint torques applied in the
    step [N m]; com_y: lateral COM relative to the stance ankle axis [m] (+ = left);
    foot_edges: (right, left) sole edges relative to the ankle axis [m]. estimate: with an
    estimator, what it handed the controller at each instant and its uncertainty (by
    ESTIMATE_NAMES: q1_hat, q1_dot_hat, offset_hat and their stds, (n,) each); empty without.
    ``final_q1``, ``final_q2``: the true lean from the balanced pose and waist from its posture
    at the last instant [rad] (the last row of q; the controller may have measured otherwise).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    back_bkx: np.ndarray
    ankle: np.ndarray
    back_torque: np.ndarray
    ankle_torque: np.ndarray
    com_y: np.ndarray
    foot_roll: np.ndarray
    status: str
    message: str
    controller: str
    gains: dict
    lean: float
    push: float
    foot_edges: tuple
    waist_limits: tuple
    wall_time: float
    sim_time: float
    settle_time: float = math.nan
    extra: dict = field(default_factory=dict)
    estimate: dict = field(default_factory=dict)

    @property
    def final_q1(self) -> float:
        """The true lean at the end [rad], from the balanced pose as ``lean`` is (+ = left)."""
        return float(self.q[-1, 0])

    @property
    def final_q2(self) -> float:
        """The true waist angle at the end [rad], from its posture (acrobot q2)."""
        return float(self.q[-1, 1])

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / self.wall_time if self.wall_time > 0 else math.inf

    def summary(self) -> dict:
        def num(v):
            v = float(v)
            return v if math.isfinite(v) else None

        return {
            "status": self.status,
            "message": self.message,
            "upright": self.upright,
            "settled": self.settled,
            "controller": self.controller,
            "gains": {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.gains.items()},
            "lean": self.lean,
            "push": self.push,
            "duration": num(self.t[-1]),
            "settle_time": num(self.settle_time),
            "max_abs_back_bkx": num(np.max(np.abs(self.back_bkx))),
            "max_abs_back_torque": num(np.max(np.abs(self.back_torque))),
            "max_abs_ankle_torque": num(np.max(np.abs(self.ankle_torque))),
            "max_abs_q1": num(np.max(np.abs(self.q[:, 0]))),
            "max_abs_q2": num(np.max(np.abs(self.q[:, 1]))),
            "max_abs_foot_roll": num(np.max(np.abs(self.foot_roll))),
            "final_state": [num(v) for v in np.concatenate([self.q[-1], self.qd[-1]])],
            "final_q1": num(self.final_q1),
            "final_q2": num(self.final_q2),
            "waist_limits": list(self.waist_limits),
            "foot_edges": list(self.foot_edges),
            "real_time_factor": num(self.real_time_factor),
            "final_estimate": ({k: num(v[-1]) for k, v in self.estimate.items()} if self.estimate else None),
            **self.extra,
        }

    def save_npz(self, path, metadata: dict | None = None) -> None:
        """The recorded signals, and ``header``: the run's metadata as JSON (default its
        summary: status, controller, gains, lean, push, limits; the command adds the identified
        parameters), as simulate's NPZ runs carry (simulation.io.load_run reads both)."""
        import json

        from ..output import json_clean

        meta = {"format": "atlas-balance atlas run v1", **(metadata if metadata is not None else self.summary())}
        meta.pop("frames", None)
        np.savez(path, t=self.t, q=self.q, qd=self.qd, back_bkx=self.back_bkx, ankle=self.ankle,
                 back_torque=self.back_torque, ankle_torque=self.ankle_torque, com_y=self.com_y,
                 foot_roll=self.foot_roll, foot_edges=np.array(self.foot_edges),
                 status=np.array(self.status), header=np.array(json.dumps(json_clean(meta))),
                 **{f"estimate_{k}": v for k, v in self.estimate.items()})


class AtlasBalance:
    """A compiled single-support model with its identification: run many balance trials.

    Two models live here. The *simulated robot* is the URDF's, compiled into MuJoCo (``am``;
    ``atlas.robustness.perturb_upper_body`` changes it in place), with ``ident`` its
    identification (the reduction of the URDF's mass properties). The *controller's model* is
    what the controllers are built from and what the loop measures the lean against:
    ``params`` (the acrobot parameters), ``theta0`` (the balanced pose's lean offset),
    ``waist_gravity`` (the static waist feed-forward) and ``terms`` (the params file's
    [identification] terms, from which the planning limits come). By default it is the URDF's
    identification; ``params=`` (or :meth:`use_params`) takes it from a params file written by
    ``identify`` or ``calibrate`` instead, the simulated robot staying the URDF's.
    """

    def __init__(self, urdf=None, stance="right", posture="zero", lift=SWING_LIFT, physics_dt=0.001,
                 control_rate=CONTROL_RATE, model: AtlasModel | None = None, robot=None, params=None):
        rules.CONTROL_RATE(control_rate, "control_rate", AtlasSimError)
        self.am = model or build_model(urdf, stance, posture, lift, physics_dt, robot=robot)
        # am.posture already holds the swing-leg lift: identify it as it is (lift 0 on top)
        self.ident: Identification = identify(self.am.robot, self.am.stance, self.am.posture, lift=0.0)
        ctrl_dt = 1.0 / control_rate
        self.n_sub = int(round(ctrl_dt / self.am.model.opt.timestep))
        if self.n_sub < 1 or abs(self.n_sub * self.am.model.opt.timestep - ctrl_dt) > 1e-9:
            raise AtlasSimError(
                f"control period {ctrl_dt!r} s must be a whole number of physics steps "
                f"({self.am.model.opt.timestep!r} s)")
        self.control_dt = ctrl_dt
        self.R_ref = talus_reference(self.am)
        self.ankle_post = self.am.posture.get(self.am.names["ankle"], 0.0)
        self.waist_post = self.am.posture.get(WAIST_JOINT, 0.0)
        self._set_model(self.ident.params, robot_terms(self.ident), "URDF identification")
        if params is not None:
            self.use_params(params)

    def _set_model(self, params, terms, source: str) -> None:
        self._model_params = params
        self.terms = terms
        self.theta0 = terms.posture_offset
        self.waist_gravity = terms.waist_gravity_ff  # the static waist gravity torque at the balanced pose
        self.model_source = source

    @property
    def params(self):
        """The controller's acrobot parameters (the URDF identification's unless :meth:`use_params`)."""
        return self._model_params

    def use_params(self, params, terms=None) -> None:
        """Build the controllers from another model of this robot: ``params`` a params file
        (TOML/JSON as ``identify --out`` and ``calibrate --out`` write it: its [acrobot] table
        and the [identification] terms posture_offset, waist_gravity_ff, the waist limits, the
        IMU reference), an :class:`~atlas_balance.model.params.AcrobotParams` with its
        ``terms`` (a :class:`~atlas_balance.model.params.RobotTerms`), or an object with both
        as ``.params`` and ``.terms`` (an ``atlas.calibration.Calibration``). The simulated
        robot does not change. The terms must be of this robot's stance and posture (the zero
        of the joints the lean and the waist are measured from)."""
        from ..model.params import AcrobotParams, RobotTerms, load_params, load_robot_terms

        if isinstance(params, (str, Path)):
            source = f"params file {str(params)!r}"
            terms, params = load_robot_terms(str(params)), load_params(str(params))
        elif hasattr(params, "params") and hasattr(params, "terms") and terms is None:
            source = f"{type(params).__name__}"
            params, terms = params.params, params.terms
        else:
            source = "given parameters"
        if not isinstance(params, AcrobotParams) or not isinstance(terms, RobotTerms):
            raise AtlasSimError("params must be a params file, AcrobotParams with their RobotTerms, or an object "
                                f"with .params and .terms (got {type(params).__name__} and {type(terms).__name__})")
        if terms.stance != self.am.stance:
            raise AtlasSimError(f"{source} is for standing on the {terms.stance} foot; this robot stands on its "
                                f"{self.am.stance} foot")
        for joint in sorted(set(terms.posture) | set(self.am.posture)):
            mine, theirs = self.am.posture.get(joint, 0.0), terms.posture.get(joint, 0.0)
            if abs(mine - theirs) > 1e-9:
                raise AtlasSimError(f"{source} is for another posture ({joint} {theirs!r} rad there, {mine!r} rad "
                                    "here): write it with the same --posture and --lift")
        self._set_model(params, terms, source)

    def measure(self, data) -> tuple[float, float, float, float]:
        """(q1, q2, q1_dot, q2_dot) of the current state (after mj_step1 / mj_forward)."""
        ids = self.am.ids
        R = data.xmat[ids["talus"]].reshape(3, 3) @ self.R_ref.T
        theta = -math.atan2(R[2, 1], R[2, 2])
        thd = -float(data.cvel[ids["talus"], 0])
        q2 = -(float(data.qpos[ids["waist_qpos"]]) - self.waist_post)
        q2d = -float(data.qvel[ids["waist_dof"]])
        return theta - self.theta0, q2, thd, q2d

    @property
    def limits(self) -> WaistLimits:
        """The waist limits a controller plans with on this robot: model.limits.planning_limits of
        its URDF terms (the effort less the static gravity feed-forward the loop adds, the range
        about the posture less the status rule's JOINT_MARGIN, the velocity)."""
        return planning_limits(self.terms)

    def controller(self, controller, **gains):
        """(controller object, its gains) for a registered name (default gains of the identified
        robot, ``params.robot = "atlas"``, overridden by ``gains``) or a controller object."""
        if not isinstance(controller, str):
            if gains:
                raise AtlasSimError("gains are given with a controller name, not with a controller object")
            check_controller(controller)
            return controller, dict(describe_controller(controller).get("gains", {}))
        spec = get_controller(controller)
        g = {**spec.default_gains(self.params), **spec.limit_defaults(self.limits), **gains}
        return spec.make(self.params, limits=self.limits, **gains), g

    def options_vector(self, angle_tol: float, waist_tol: float, rate_tol: float, settle_hold: float):
        """The status rule's parameters for this robot (simulation.status): fall bound, the
        waist range in acrobot coordinates (q2 = posture - back_bkx) less a margin, the settle
        band (the waist may rest off its posture within ``waist_tol``)."""
        lo, hi = self.am.waist_range
        dt = self.control_dt
        return ST.option_vector(dt, self.am.model.opt.timestep, self.n_sub, FALL_BOUND,
                                self.waist_post - hi + JOINT_MARGIN, self.waist_post - lo - JOINT_MARGIN, math.inf,
                                angle_tol, waist_tol, rate_tol, settle_hold, 0.05)

    def run(self, controller="sliding-pd", lean: float = 0.0, push: float = 0.0,
            duration: float = 5.0, gains: dict | None = None, settle: float = 0.3,
            gravity_ff: bool = True, settle_hold: float = 0.5, angle_tol: float = 0.01,
            rate_tol: float = 0.05, waist_tol: float = 0.05, record_frames: int = 0,
            lean_source: str = "talus", lean_noise: float = 0.0, lean_rate_noise: float = 0.0,
            lean_bias: float = 0.0, seed: int = 0, delay: float = 0.0, estimator="none") -> AtlasResult:
        """One run of ``controller`` (a registered name or any controller object): the
        :class:`AtlasStepper` loop with the controller, its measurement and the command guard in
        the loop. The status is the package's one rule (simulation.status) with this robot's
        parameters: fall bound FALL_BOUND on q1, the URDF waist range, the settle band
        |q1| <= angle_tol, |q2| <= waist_tol (the waist may come to rest a little off its
        posture, on the equilibrium line g = 0: the 3D robot's small model errors move the rest
        pose there), rates <= rate_tol for ``settle_hold`` s; and the 3D plant's faults:
        ``fell`` when the pelvis drops PELVIS_DROP or the lifted foot touches the ground,
        ``foot_tipped`` when the stance foot rolls FOOT_TIP_BOUND onto its edge.

        The waist command is the controller's, guarded, plus the static gravity feed-forward
        (``gravity_ff``; none for a controller whose registry spec does not drive the waist),
        applied unclipped (MuJoCo limits the joint's force to its effort).

        ``lean_source`` is how the controller measures q1 (the status always uses the talus):
        ``talus`` (the talus's absolute roll, default), ``imu`` (the pelvis orientation and
        body rate, as the ROS node reads /imu/data) or ``ankle`` (the stance ankle angle with
        the foot assumed flat): identification.mapping. ``lean_bias`` [rad] is added to that
        measured lean and white noise of std ``lean_noise`` [rad] and ``lean_rate_noise`` [rad/s]
        (one draw per control tick, numpy generator seeded with ``seed``) to the lean and its
        rate: the sensor errors of an IMU-derived lean (atlas_balance.atlas.robustness).
        ``delay`` [s]: the controller gets the measurement (q1, q2 and their rates) of
        round(delay / control_dt) control ticks earlier (the first one before that), at most
        simulation.kernels.MAX_DELAY ticks; the bias and noise are added to the delayed
        measurement, as the acrobot simulation's measure() does (delay, then bias and noise).
        The result's ``extra["measurement"]`` (in its summary) records these options.

        ``estimator`` ("none", "kf" or an estimation.KalmanSettings) puts the state estimator
        between that measurement and the controller (estimation.EstimatedInput; its model the
        controller's, its noise the lean noise given here); the result's ``estimate`` records it."""
        import_mujoco()
        if lean_source not in LEAN_SOURCES:
            raise AtlasSimError(f"lean_source={lean_source!r} must be one of {', '.join(LEAN_SOURCES)}")
        check_case(lean, push, settle)
        rules.DURATION(duration, "duration", AtlasSimError)
        lag = check_measurement(lean_noise, lean_rate_noise, lean_bias, seed, delay, 1.0 / self.control_dt)
        try:
            kf = estimator_settings(estimator, robot=True)
        except EstimatorError as err:
            raise AtlasSimError(str(err)) from None
        ctrl, g = self.controller(controller, **(gains or {}))
        est = None if kf is None else Estimated(ctrl, getattr(ctrl, "params", self.params), kf, lean_noise,
                                                lean_rate_noise, lag=lag)
        name = controller if isinstance(controller, str) else describe_controller(ctrl)["controller"]
        # zero control (a spec that does not drive the waist) gets no feed-forward either
        drives = drives_waist(controller if isinstance(controller, str) else ctrl)
        ff = self.waist_gravity if (gravity_ff and drives) else 0.0
        n = int(round(duration / self.control_dt))
        st = AtlasStepper(self, lean, push, settle, settle_hold, angle_tol, rate_tol, waist_tol,
                          frame_every=max(1, (n + 1) // record_frames) if record_frames else 0, capacity=n + 1)
        d = st.data
        # hot loop: local names, plain floats
        wpost, dt = self.waist_post, self.control_dt
        observe, step = st.observe, st.step
        sensor_error = lean_noise > 0.0 or lean_rate_noise > 0.0 or lean_bias != 0.0
        rng = np.random.default_rng(seed)
        if est is not None:
            ctrl = est  # the controller behind the estimator (a Python object: the filter, then the law)
        compiled = compiled_kernel(ctrl) is not None
        step_into = ctrl.step_into if compiled else None
        plant = plant_vector(self.params, tau_max=self.am.waist_effort)
        cmdv, last, held, guard = np.zeros(N_CMD), np.zeros(N_CMD), 0, guard_command
        warm_status_and_guard(st.rule.so, plant)  # compile (first run) or load the kernels before the clock starts
        t0 = time.perf_counter()
        c0 = time.process_time()
        for k in range(n + 1):
            status, q1, q2, q1d, q2d = observe()
            if lean_source != "talus":  # the controller measures the lean as the ROS node does
                q1m, q1dm = measured_lean(self, d, lean_source)
            else:
                q1m, q1dm = q1, q1d
            if lag:  # the measurement of lag ticks earlier (the first before that); q2, q2d are measured from here
                if k == 0:
                    ring = deque([(q1m, q2, q1dm, q2d)] * lag, maxlen=lag + 1)
                ring.append((q1m, q2, q1dm, q2d))
                q1m, q2, q1dm, q2d = ring[0]
            if sensor_error:
                q1m += lean_bias + lean_noise * rng.standard_normal()
                q1dm += lean_rate_noise * rng.standard_normal()
            if k == 0:
                ctrl.reset(0.0, (q1m, q2), (q1dm, q2d), dt)
            if compiled:  # the same compiled law as ctrl(t, q, qd), without building a Command
                cmdv[:] = step_into(k * dt, q1m, q2, q1dm, q2d)[:N_CMD]
            else:
                ctrl(k * dt, (q1m, q2), (q1dm, q2d)).to_vector(cmdv)
            held += guard(plant, cmdv, last)  # the one command guard: non-finite held, all bounded
            tau_ff, q2r, q2dr, kp, kv = cmdv[:5].tolist()
            end = status >= 0 or k == n
            # the acrobot servo in back_bkx's sign (identification.mapping), with the feed-forward
            step(wpost - q2r, -q2dr, -(tau_ff + ff), kp, kv, end)
            if end:
                break
        cpu = time.process_time() - c0
        wall = time.perf_counter() - t0
        if est is not None:
            est.close()
        fin = st.finish()
        r = st.record()
        c = RECORD_INDEX
        t_end = float(r[-1, c["t"]])
        out = AtlasResult(
            t=r[:, c["t"]], q=r[:, c["q1"]:c["q2"] + 1], qd=r[:, c["q1_dot"]:c["q2_dot"] + 1],
            back_bkx=r[:, c["back_bkx"]], ankle=r[:, c["ankle"]], back_torque=r[:, c["back_torque"]],
            ankle_torque=r[:, c["ankle_torque"]], com_y=r[:, c["com_y"]], foot_roll=r[:, c["foot_roll"]],
            status=fin["status"], message=fin["message"], controller=name, gains=g, lean=float(lean),
            push=float(push), foot_edges=tuple(self.ident.foot_y), waist_limits=tuple(self.am.waist_range),
            wall_time=wall, sim_time=t_end, settle_time=fin["settle_time"],
        )
        out.extra["held_commands"] = held
        out.extra["estimator"] = "none" if kf is None else ("kf" if kf == ROBOT else kf.to_dict())
        if est is not None:
            out.estimate = est.record()
            out.extra["held_measurements"] = est.last.held if est.last is not None else 0
        out.extra["ankle_torque_nonzero_substeps"] = int(np.sum(r[:, c["ankle_torque_in_substeps"]]))
        out.extra["cpu_real_time_factor"] = t_end / cpu if cpu > 0 else math.inf
        out.extra["posture_offset"] = self.theta0
        out.extra["waist_gravity_ff"] = ff
        out.extra["measurement"] = {"lean_source": lean_source, "lean_noise": float(lean_noise),
                                    "lean_rate_noise": float(lean_rate_noise), "lean_bias": float(lean_bias),
                                    "delay": float(delay), "delay_ticks": lag, "seed": int(seed)}
        if st.frames:
            out.extra["frames"] = st.frames
        return out


def check_measurement(lean_noise: float, lean_rate_noise: float, lean_bias: float, seed: int, delay: float,
                      control_rate: float = CONTROL_RATE) -> int:
    """The controller's sensor errors of a run (AtlasBalance.run): noise standard deviations
    >= 0, the bias within LEAN_BIAS_RULE, a seed, a delay of at most MAX_DELAY control periods at
    ``control_rate`` [Hz]. Returns the delay in control ticks."""
    for nm, v in (("lean_noise", lean_noise), ("lean_rate_noise", lean_rate_noise)):
        rules.NON_NEGATIVE(v, nm, AtlasSimError)
    LEAN_BIAS_RULE(lean_bias, "lean_bias", AtlasSimError)
    rules.SEED(seed, "seed", AtlasSimError)
    rules.delay_within(control_rate, MAX_DELAY)(delay, "delay", AtlasSimError)
    return int(round(delay * control_rate))  # control ticks, as the rule counts them


def check_case(lean: float, push: float, settle: float) -> None:
    """The 3D case a run starts from (AtlasStepper): finite lean, push and settle time, the lean
    within the fall bound."""
    for nm, v in (("push", push), ("settle", settle)):
        if not math.isfinite(v):
            raise AtlasSimError(f"{nm}={v!r} is not finite")
    LEAN_RULE(lean, "lean", AtlasSimError)


def plant_fault(d, xpos, root, root_z0, foot_roll, k, swing_list) -> tuple[int, str]:
    """The 3D plant's own faults (simulation.status codes) and why: the pelvis dropped, the
    stance foot tipping, the lifted foot on the ground (checked every 10th tick)."""
    if float(xpos[root, 2]) < root_z0 - PELVIS_DROP:
        return ST.STATUS_FELL, f"the pelvis dropped {PELVIS_DROP} m"
    if abs(foot_roll) >= FOOT_TIP_BOUND:
        return ST.STATUS_FOOT_TIPPED, f"the stance foot rolled {foot_roll:+.3f} rad (tipping on its edge)"
    if k % 10 == 0 and d.ncon and np.isin(d.contact.geom[: d.ncon], swing_list).any():
        return ST.STATUS_FELL, "the lifted foot touched the ground"
    return ST.NO_FAULT, ""


def measured_lean(ab: "AtlasBalance", d, lean_source: str) -> tuple[float, float]:
    """(q1, q1_dot) as the ROS controller node measures them from what the simulator publishes
    (identification.mapping): the pelvis IMU, or the stance ankle angle with the foot flat."""
    from ..identification.mapping import lean_from_ankle, lean_from_imu

    ids = ab.am.ids
    if lean_source == "imu":
        theta, thd = lean_from_imu(d.xquat[ids["root"]].tolist(), d.qvel[3:6].tolist(), ab.terms.imu_reference)
    else:
        theta, thd = lean_from_ankle(ab.terms, float(d.qpos[ids["ankle_qpos"]]), float(d.qvel[ids["ankle_dof"]]))
    return theta - ab.theta0, thd


def push_initial_velocity(ab: AtlasBalance, push: float) -> tuple[float, float]:
    """Acrobot (q1_dot, q2_dot) right after a lateral impulse ``push`` [N s] (+ = toward the
    robot's left) at the torso's centre of mass, from the impulse-momentum balance
    M(0) dq_dot = J^T P with J the torso COM's lateral Jacobian at the balanced pose."""
    pr = ab.ident.planar
    y1, z1, y2, z2 = pr.configure(ab.theta0, 0.0)
    names = pr.link2.names
    torso = ab.am.robot.joints[WAIST_JOINT].child
    i = names.index(torso) if torso in names else int(np.argmax(pr.link2.mass))
    from ..identification.reduce import _rot_yz

    wy, wz = _rot_yz(pr.waist_yz[0], pr.waist_yz[1], ab.theta0)
    zp = float(z2[i])
    J = np.array([zp, zp - float(wz)])
    p = ab.params
    M = np.array([[p.a + p.b + 2 * p.c, p.b + p.c], [p.b + p.c, p.b]])
    dq = np.linalg.solve(M, J * push)
    return float(dq[0]), float(dq[1])


def acrobot_prediction(ab: AtlasBalance, controller: str, lean: float = 0.0, push: float = 0.0,
                       duration: float = 6.0, gains: dict | None = None) -> dict:
    """The same case on the identified acrobot (package simulator) with the same gains, its waist
    held to back_bkx's torque and range (model.limits.joint_limits; like the 3D joint, not to
    the velocity, a limit of the command)."""
    from ..simulation import SimulationOptions, simulate

    ctrl, g = ab.controller(controller, **(gains or {}))
    qd1, qd2 = push_initial_velocity(ab, push) if push else (0.0, 0.0)
    joint = joint_limits(ab.terms)
    opts = SimulationOptions(control_rate=1.0 / ab.control_dt, fall_bound=FALL_BOUND).with_limits(
        WaistLimits(tau_max=joint.tau_max, q2_max=joint.q2_max))
    res = simulate(ab.params, ctrl, [lean, 0.0, qd1, qd2], duration, opts)
    s = res.summary()
    return {"status": s["status"], "max_abs_q2": s["max_abs_q2"], "max_abs_tau2": s["max_abs_tau2"],
            "settle_time": s["settle_time"], "initial_state": [lean, 0.0, qd1, qd2]}


def largest_recovered(recovers, hi: float, iterations: int, lo: float = 0.0) -> float:
    """Bisection of [lo, hi] in ``iterations`` halvings for the largest magnitude with
    ``recovers(magnitude)`` true, assuming lo recovers (resolution (hi - lo) / 2^iterations)."""
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if recovers(mid):
            lo = mid
        else:
            hi = mid
    return lo


def recovery_limits(ab: AtlasBalance, controller: str, kind: str = "lean", duration: float = 6.0,
                    hi: float | None = None, iterations: int = 7, gains: dict | None = None,
                    accept=("balanced",)) -> dict:
    """Largest recoverable lean [rad] or push [N s] toward each side, in 3D and on the acrobot,
    by bisection (a case is recovered when its status is in ``accept``)."""
    if kind not in ("lean", "push"):
        raise AtlasSimError(f"kind={kind!r} must be 'lean' or 'push'")
    hi = hi if hi is not None else (0.06 if kind == "lean" else 60.0)
    out = {}
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        for model in ("3d", "acrobot"):
            def recovers(mag, model=model, sgn=sgn):
                kw = {kind: sgn * mag}
                if model == "3d":
                    return ab.run(controller, duration=duration, gains=gains, **kw).status in accept
                return acrobot_prediction(ab, controller, duration=duration, gains=gains, **kw)["status"] in accept

            out[f"{model}_{side}"] = largest_recovered(recovers, hi, iterations)
    out["kind"] = kind
    out["unit"] = "rad" if kind == "lean" else "N s"
    out["resolution"] = hi / 2**iterations
    return out


def robot_terms(ident: Identification):
    """The RobotTerms a params file written by ``identify`` for this identification holds."""
    from ..model.params import RobotTerms

    w = ident.waist_limits
    return RobotTerms(stance=ident.stance, posture=dict(ident.posture), posture_offset=ident.posture_offset,
                      waist_gravity_ff=ident.waist_gravity_ff, waist_lower=w["lower"], waist_upper=w["upper"],
                      waist_effort=w["effort"], waist_velocity=w["velocity"], imu_link=ident.imu_link,
                      imu_reference=ident.imu_reference)


#: the columns of AtlasStepper.record(), one row per control instant t: the true acrobot state
#: (talus roll), back_bkx, the lateral COM from the stance ankle axis [m] and the stance foot's
#: roll at t (observe); then what the instant's command gave (step, after mj_step2): the stance
#: ankle angle after that physics step's integration (one physics step after t), back_bkx's
#: actuator torque and the stance ankle's torque (actuator + passive) in that step (NaN when no
#: command was applied), and whether a later physics step of the period saw a nonzero ankle
#: torque (1.0) or not (0.0)
RECORD_COLUMNS = ("t", "q1", "q2", "q1_dot", "q2_dot", "back_bkx", "com_y", "foot_roll",
                  "ankle", "back_torque", "ankle_torque", "ankle_torque_in_substeps")
RECORD_INDEX = {name: i for i, name in enumerate(RECORD_COLUMNS)}
#: a record row's two parts, packed straight into the record's buffer by observe() and step():
#: half the cost of a numpy row assignment, and no Python floats kept alive per row
_OBSERVED = struct.Struct(f"{RECORD_COLUMNS.index('ankle')}d")
_APPLIED = struct.Struct(f"{len(RECORD_COLUMNS) - RECORD_COLUMNS.index('ankle')}d")


class AtlasStepper:
    """The 3D loop, one control period at a time: the one loop of :meth:`AtlasBalance.run` and
    of the ROS simulator node (ros.plants.AtlasPlant). It places the robot at the lean, settles
    the contact ``settle`` s with the stance ankle locked by a stiff servo and the waist held,
    releases the ankle (servo gains exactly zero: zero ankle torque from then on), and then runs
    the back_bkx servo (joint-space set-points written each period, force-limited by MuJoCo to
    the URDF effort; the passive command until the first one), the push, the plant's faults, the
    status rule and its messages, and records every control instant (:data:`RECORD_COLUMNS`).

    Each period: :meth:`observe` (the status of the current state, and that state), the caller
    reads ``data`` and decides the command, :meth:`step` (apply it, advance one period), and at
    the end :meth:`finish`. The command is the joint's, in the URDF's sign; turning an acrobot
    command into it (the gravity feed-forward, the guard, any clipping) is the caller's.
    ``frame_every``: keep (t, xpos, qpos) of every such instant in ``frames`` (0: none);
    ``capacity``: the instants the record holds before it grows (the run's length, if known)."""

    def __init__(self, ab: AtlasBalance, lean: float = 0.0, push: float = 0.0, settle: float = 0.3,
                 settle_hold: float = 0.5, angle_tol: float = 0.01, rate_tol: float = 0.05, waist_tol: float = 0.05,
                 frame_every: int = 0, capacity: int = 4096):
        mujoco = import_mujoco()
        check_case(lean, push, settle)
        self.ab, self.mj = ab, mujoco
        am, m, ids = ab.am, ab.am.model, ab.am.ids
        self.m, self.ids = m, ids
        d = self.data = am.new_data()
        ankle0 = ab.ankle_post + ab.theta0 + lean
        place(am, d, ankle0, ab.waist_post)
        wa, aa = ids["waist_act"], ids["ankle_act"]
        # settle: ankle locked, waist held against its static gravity torque
        kp_h, kv_h = 2.0e4, 1.0e3
        m.actuator_biasprm[wa, 1:3] = (-kp_h, -kv_h)
        d.ctrl[wa] = kp_h * ab.waist_post - ab.waist_gravity
        m.actuator_gainprm[aa, 0] = 2.0e4
        m.actuator_biasprm[aa, 1:3] = (-2.0e4, -1.0e3)
        d.ctrl[aa] = ankle0
        for _ in range(int(round(settle / m.opt.timestep))):
            mujoco.mj_step(m, d)
        # release the ankle: zero torque from now on
        m.actuator_gainprm[aa, 0] = 0.0
        m.actuator_biasprm[aa, :] = 0.0
        d.ctrl[aa] = 0.0
        d.time = 0.0
        # the waist servo applies the passive command (no torque) until the first command
        m.actuator_biasprm[wa, 1:3] = 0.0
        d.ctrl[wa] = 0.0
        mujoco.mj_step1(m, d)
        self.root_z0 = float(d.xpos[ids["root"], 2])
        self.swing = list(ids["swing_geoms"])
        self.rule = ST.StatusTracker(ab.options_vector(angle_tol, waist_tol, rate_tol, settle_hold), 0.0,
                                     ab.measure(d)[1])
        self.push_force = push / PUSH_DURATION
        self.dt = ab.control_dt
        self.k = 0
        self.status, self.message = -1, ""
        self.refused = 0  # commands with a non-finite entry, applied as the passive command
        self._rec = np.full((max(1, int(capacity)), len(RECORD_COLUMNS)), math.nan)
        self._rec_buffer = self._rec.data.cast("B")
        self._capacity = len(self._rec)
        self._rows = 0  # instants observed
        self._applied = 0  # instants whose command was applied
        self.frames: list[tuple] = []  # (t, xpos, qpos) every ``frame_every`` instants
        # what observe() and step() read each period, unpacked into local names there
        self._observe_refs = (d, d.xmat, d.cvel, d.qpos, d.qvel, d.subtree_com, d.xanchor, d.xpos,
                              ids["talus"], ids["foot"], ids["root"], ids["waist_qpos"], ids["waist_dof"],
                              ids["ankle_jnt"], ab.R_ref.tolist(), ab.theta0, ab.waist_post, self.dt,
                              int(frame_every), self.root_z0, self.swing, math.atan2, plant_fault,
                              self.rule.observe, _OBSERVED.pack_into, _OBSERVED.size + _APPLIED.size)
        self._step_refs = (m, d, wa, aa, ids["ankle_dof"], ids["ankle_qpos"], ids["utorso"], m.actuator_biasprm,
                           d.ctrl, d.actuator_force, d.qfrc_passive, d.qpos, d.xfrc_applied, self.push_force,
                           self.dt, mujoco.mj_step, mujoco.mj_step1, mujoco.mj_step2, ab.n_sub - 1,
                           self.rule.after_control, _APPLIED.pack_into, _OBSERVED.size + _APPLIED.size,
                           _OBSERVED.size)

    @property
    def t(self) -> float:
        return self.k * self.dt

    def state(self) -> tuple[float, float, float, float]:
        """The true acrobot state (talus roll), as the status rule sees it."""
        return self.ab.measure(self.data)

    def observe(self) -> tuple[int, float, float, float, float]:
        """(status, q1, q2, q1_dot, q2_dot): the status of the current true state (>= 0: the
        run ends here, ``message`` says why) and that state (talus roll)."""
        (d, xmat, cvel, qpos, qvel, scom, xanchor, xpos, talus, foot, root, wq, wd, aj, Rr, th0, wpost, dt,
         frame_every, root_z0, swing, atan2, fault_of, rule_observe, pack_row, row_size) = self._observe_refs
        k = self.k
        t = k * dt
        r_t = xmat[talus].tolist()
        # rotation of the talus relative to its reference, about world x (row 2 of R R_ref^T)
        s21 = r_t[6] * Rr[1][0] + r_t[7] * Rr[1][1] + r_t[8] * Rr[1][2]
        s22 = r_t[6] * Rr[2][0] + r_t[7] * Rr[2][1] + r_t[8] * Rr[2][2]
        q1 = -atan2(s21, s22) - th0
        q1d = -float(cvel[talus, 0])
        bkx = float(qpos[wq])
        q2 = wpost - bkx
        q2d = -float(qvel[wd])
        r_f = xmat[foot].tolist()
        foot_roll = atan2(r_f[7], r_f[8])
        com_y = float(scom[root, 1]) - float(xanchor[aj, 1])
        if frame_every and k % frame_every == 0:
            self.frames.append((t, xpos.copy(), qpos.copy()))
        # the plant's own faults, then the one status rule
        fault, why = fault_of(d, xpos, root, root_z0, foot_roll, k, swing)
        status = rule_observe(t, q1, q2, q1d, q2d, fault)
        if status >= 0:
            self.message = why if status == fault else {
                ST.STATUS_FELL: f"|q1| reached {FALL_BOUND} rad",
                ST.STATUS_JOINT_LIMIT: "back_bkx reached its position limit",
            }.get(status, ST.MESSAGES[STATUSES[status]])
        self.status = status
        if k >= self._capacity:
            self._grow()
        pack_row(self._rec_buffer, k * row_size, t, q1, q2, q1d, q2d, bkx, com_y, foot_roll)
        self._rows = k + 1
        return status, q1, q2, q1d, q2d

    def step(self, position: float, velocity: float, effort: float, stiffness: float, damping: float,
             last: bool = False) -> None:
        """Apply back_bkx's command (URDF sign: tau = effort + stiffness (position - q) +
        damping (velocity - q_dot), force-limited by MuJoCo; a command with a non-finite entry
        is the passive command, counted in ``refused``) and advance one control period.
        ``last``: the run ends at this instant; the command is applied only for the torque it
        gives (recorded), the state stays."""
        (m, d, wa, aa, ad, aq, utorso, biasprm, ctrl, act_force, qfrc_passive, qpos, xfrc, push_force, dt,
         mj_step, mj_step1, mj_step2, n_extra, after_control, pack_applied, row_size, observed_size) = self._step_refs
        k = self.k
        t = k * dt
        after_control(k, t, math.nan)  # (the 3D run reports no reaching time)
        u = effort + stiffness * position + damping * velocity
        if not (u - u == 0.0 and stiffness - stiffness == 0.0 and damping - damping == 0.0):
            u = stiffness = damping = 0.0  # nothing non-finite reaches the actuator
            self.refused += 1
        biasprm[wa, 1] = -stiffness
        biasprm[wa, 2] = -damping
        ctrl[wa] = u
        if push_force != 0.0:
            xfrc[utorso, 1] = push_force if t < PUSH_DURATION else 0.0
        mj_step2(m, d)
        ankle, back_torque = float(qpos[aq]), float(act_force[wa])
        ankle_torque = float(act_force[aa]) + float(qfrc_passive[ad])
        in_substeps = 0.0
        if not last:
            for _ in range(n_extra):
                mj_step(m, d)
                if act_force[aa] != 0.0 or qfrc_passive[ad] != 0.0:
                    in_substeps = 1.0
            mj_step1(m, d)
            self.k = k + 1
        pack_applied(self._rec_buffer, k * row_size + observed_size, ankle, back_torque, ankle_torque, in_substeps)
        self._applied = k + 1

    def _grow(self) -> None:
        rec = np.full((2 * len(self._rec), len(RECORD_COLUMNS)), math.nan)
        rec[: len(self._rec)] = self._rec
        self._rec, self._rec_buffer, self._capacity = rec, rec.data.cast("B"), len(rec)

    def record(self) -> np.ndarray:
        """(n, len(RECORD_COLUMNS)): every recorded control instant."""
        return self._rec[: self._rows].copy()

    def finish(self) -> dict:
        """The run's status, message, settle time and extremes. The last observed instant is
        recorded, with NaN for what its command would have given when none was applied."""
        if self._rows > self._applied:  # observed, no command applied (the simulator node's last instant)
            i = RECORD_INDEX
            self._rec[self._rows - 1, [i["ankle"], i["ankle_torque_in_substeps"]]] = (
                float(self.data.qpos[self.ids["ankle_qpos"]]), 0.0)
            self._applied = self._rows
        res = self.rule.finish()
        name = STATUSES[int(res[ST.R_STATUS])]
        self.m.actuator_biasprm[self.ids["waist_act"], :] = 0.0  # the shared model's waist servo
        r = self.record()
        return {"status": name, "message": self.message or ST.MESSAGES[name], "settle_time": float(res[ST.R_SETTLE]),
                "upright": bool(ST.upright(name)), "settled": bool(ST.settled(name)), "duration": self.t,
                **{f"max_abs_{c}": _max_abs(r[:, RECORD_INDEX[c]]) for c in ("q1", "q2", "back_torque")},
                "refused_commands": self.refused}


def _max_abs(column: np.ndarray) -> float:
    """The largest |value| of a record column, ignoring NaN (0 when there is none)."""
    a = np.abs(column[~np.isnan(column)])
    return float(max(0.0, a.max())) if a.size else 0.0


def lean_sources(ab: AtlasBalance, controller="sliding-pd", lean: float = 0.01, duration: float = 6.0) -> dict:
    """How the three ways of measuring q1 differ on one motion, and what each does as the
    controller's input (docs/ros2.md). One run with the controller on the talus roll records, at
    every control instant, q1 and its rate from the talus, the pelvis IMU and the ankle angle
    (foot assumed flat) and the stance foot's roll; then one run per source with the
    controller on it (``AtlasBalance.run(lean_source=...)``) gives its status."""
    from ..identification.mapping import waist_command

    ctrl, _ = ab.controller(controller)
    st = AtlasStepper(ab, lean=lean)
    n = int(round(duration / ab.control_dt))
    measured = []
    cmdv, last = np.zeros(N_CMD), np.zeros(N_CMD)
    plant = plant_vector(ab.params, tau_max=ab.am.waist_effort)
    for k in range(n + 1):
        status, q1, q2, q1d, q2d = st.observe()
        if k == 0:
            ctrl.reset(0.0, (q1, q2), (q1d, q2d), ab.control_dt)
        measured.append(measured_lean(ab, st.data, "imu") + measured_lean(ab, st.data, "ankle"))
        if status >= 0 or k == n:
            break
        ctrl(st.t, (q1, q2), (q1d, q2d)).to_vector(cmdv)
        guard_command(plant, cmdv, last)
        tau_ff, q2r, q2dr, kp, kv = cmdv[:5].tolist()
        st.step(*waist_command(ab.terms, tau_ff, q2r, q2dr, kp, kv).to_list())
    base = st.finish()
    rec, c = st.record(), RECORD_INDEX
    # columns: talus q1, its rate, imu q1, rate, ankle q1, rate, the stance foot's roll
    r = np.column_stack([rec[:, c["q1"]], rec[:, c["q1_dot"]], np.array(measured), rec[:, c["foot_roll"]]])
    out = {"controller": describe_controller(ctrl)["controller"], "lean": lean, "duration": duration,
           "talus_run_status": base["status"],
           "imu_minus_talus_max": float(np.max(np.abs(r[:, 2] - r[:, 0]))),
           "imu_minus_talus_rate_max": float(np.max(np.abs(r[:, 3] - r[:, 1]))),
           "ankle_minus_talus_max": float(np.max(np.abs(r[:, 4] - r[:, 0]))),
           "ankle_minus_talus_rate_max": float(np.max(np.abs(r[:, 5] - r[:, 1]))),
           "foot_roll_max": float(np.max(np.abs(r[:, 6]))),
           # the ankle source misses the foot's roll on its contact: talus lean = ankle angle -
           # foot roll (about +x), so this residual is rounding only
           "ankle_minus_foot_roll_minus_talus_max": float(np.max(np.abs(r[:, 4] - r[:, 6] - r[:, 0]))),
           "max_abs_q1": float(np.max(np.abs(r[:, 0])))}
    for src in LEAN_SOURCES:
        res = ab.run(controller, lean=lean, duration=duration, lean_source=src)
        out[f"status_{src}"] = res.status
        out[f"settle_time_{src}"] = float(res.settle_time)
    return out
