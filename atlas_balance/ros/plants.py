"""The simulator node's plants, without rclpy: each gives the messages' content of its current
state (joint names, positions, velocities, efforts; the pelvis IMU's orientation and body rate),
takes back_bkx's command and advances one control period.

* :class:`AcrobotPlant`: the package's acrobot (the compiled RK4 ``model.kernels.advance``, the
  waist servo and the one command guard, the one status rule), as ``simulate`` runs it; the
  joints and IMU it publishes are the inverse of the controller's mapping (identification.mapping's
  joint_angles, lean_quaternion), so a lockstep run over ROS reproduces the in-process run.
* :class:`AtlasPlant`: the 3D MuJoCo Atlas (atlas.sim.AtlasStepper), every joint published.
"""

from __future__ import annotations

import math

import numpy as np

from ..identification.mapping import WAIST_JOINT, WaistCommand, acrobot_command, joint_angles, lean_quaternion, quat_matrix
from ..model.kernels import N_CMD, advance, command_vector, guard_command, servo_torque
from ..model.limits import WaistLimits, joint_limits
from ..model.params import AcrobotParams, RobotTerms
from ..simulation import SimulationOptions
from ..simulation import status as ST


class AcrobotPlant:
    def __init__(self, params: AcrobotParams, terms: RobotTerms, x0, options: SimulationOptions):
        self.params, self.terms, self.opts = params, terms, options
        self.plant = options.plant(params)
        self.so = options.option_vector()
        self.s = np.array(x0, dtype=float)
        self.dt = options.control_dt
        self.cmd = np.zeros(N_CMD)
        self.last = np.zeros(N_CMD)
        self.held = 0
        self.k = 0
        self.rule = ST.StatusTracker(self.so, 0.0, self.s[1])
        self.status = -1
        self.rows = []

    @property
    def t(self) -> float:
        return self.k * self.dt

    def observe(self) -> int:
        s = self.s
        self.status = self.rule.observe(self.t, s[0], s[1], s[2], s[3])
        return self.status

    def messages(self):
        """(names, positions, velocities, efforts, quat_wxyz, omega_body) of the current state."""
        q1, q2, q1d, q2d = (float(v) for v in self.s)
        j = joint_angles(self.terms, q1, q2, q1d, q2d)
        names = list(j)
        tau2 = float(servo_torque(self.plant, self.cmd, q2, q2d))
        efforts = [0.0, -tau2]  # the passive ankle; back_bkx's torque in the URDF sign
        theta = q1 + self.terms.posture_offset
        quat = lean_quaternion(theta, self.terms.imu_reference)
        R = quat_matrix(*quat)
        w = (-q1d, 0.0, 0.0)  # world angular velocity of link 1 (lean left = about -x)
        omega = tuple(R[0][i] * w[0] + R[1][i] * w[1] + R[2][i] * w[2] for i in range(3))  # R^T w
        return names, [j[n][0] for n in names], [j[n][1] for n in names], efforts, quat, omega

    def step(self, cmd: WaistCommand | None) -> None:
        """Advance one control period under ``cmd`` (None: the passive command); the same
        guard as every loop (non-finite held, every entry bounded)."""
        v = command_vector() if cmd is None else command_vector(*acrobot_command(self.terms, cmd))
        self.held += guard_command(self.plant, v, self.last)
        self.cmd[:] = v
        self.rule.after_control(self.k, self.t, math.nan)
        self.rows.append((self.t, *self.s.tolist()))
        so = self.so
        self.rule.note_torque(advance(self.plant, self.cmd, self.s, so[ST.SO_PHYSICS_DT], int(so[ST.SO_N_SUB])))
        self.k += 1

    def finish(self) -> dict:
        res = self.rule.finish()
        name = ST.STATUS_NAMES[int(res[ST.R_STATUS])]
        self.rows.append((self.t, *self.s.tolist()))
        return {"status": name, "message": ST.MESSAGES[name], "settle_time": float(res[ST.R_SETTLE]),
                "upright": bool(ST.upright(name)), "settled": bool(ST.settled(name)), "duration": self.t,
                "max_abs_q1": float(np.max(np.abs(np.array(self.rows)[:, 1]))),
                "max_abs_q2": float(res[ST.R_MAX_Q2]), "max_abs_back_torque": float(res[ST.R_MAX_TAU]),
                "held_commands": self.held}

    def trajectory(self) -> np.ndarray:
        """(n, 5): t, q1, q2, q1_dot, q2_dot at every control instant."""
        return np.array(self.rows)


class AtlasPlant:
    def __init__(self, ab, lean: float = 0.0, push: float = 0.0):
        from ..atlas.sim import AtlasStepper

        self.ab = ab
        self.st = AtlasStepper(ab, lean=lean, push=push)
        m = ab.am.model
        self.hinges = [(m.joint(i).name, int(m.jnt_qposadr[i]), int(m.jnt_dofadr[i]))
                       for i in range(m.njnt) if m.jnt_type[i] == 3]  # mjJNT_HINGE
        self.act_of = ab.am.ids["act_of"]
        self.root = ab.am.ids["root"]
        self.dt = ab.control_dt

    @property
    def t(self) -> float:
        return self.st.t

    @property
    def params(self) -> AcrobotParams:
        """The acrobot parameters identified from the robot (its default gains scale with them)."""
        return self.ab.params

    def observe(self) -> int:
        return self.st.observe()[0]

    def messages(self):
        d = self.st.data
        names = [h[0] for h in self.hinges]
        pos = [float(d.qpos[h[1]]) for h in self.hinges]
        vel = [float(d.qvel[h[2]]) for h in self.hinges]
        eff = [float(d.actuator_force[self.act_of[n]]) if n in self.act_of else 0.0 for n in names]
        quat = tuple(float(v) for v in d.xquat[self.root])
        omega = tuple(float(v) for v in d.qvel[3:6])  # the free joint's angular velocity, body frame
        return names, pos, vel, eff, quat, omega

    def pelvis_pose(self):
        """((x, y, z) [m], (w, x, y, z)) of the pelvis (the root body) in the world frame."""
        d = self.st.data
        return tuple(float(v) for v in d.xpos[self.root]), tuple(float(v) for v in d.xquat[self.root])

    def step(self, cmd: WaistCommand | None) -> None:
        """Advance one control period under ``cmd`` (None: the passive command; the stepper
        applies a command with a non-finite entry as the passive one)."""
        c = cmd if cmd is not None else WaistCommand(0.0, 0.0, 0.0, 0.0, 0.0)
        self.st.step(*c.to_list())

    def finish(self) -> dict:
        return self.st.finish()

    def trajectory(self) -> np.ndarray:
        """(n, 5): t, q1, q2, q1_dot, q2_dot at every control instant (the stepper's record)."""
        from ..atlas.sim import RECORD_INDEX

        c = RECORD_INDEX
        return self.st.record()[:, [c["t"], c["q1"], c["q2"], c["q1_dot"], c["q2_dot"]]]


def acrobot_options(params: AcrobotParams, terms: RobotTerms, control_rate: float = 1000.0) -> SimulationOptions:
    """The acrobot plant's options: its waist held to back_bkx's torque and range
    (model.limits.joint_limits, the actuator's own; inf for a params file without them, such as
    the note's example) but, like the 3D joint, not to the velocity, a limit of the command; the
    3D fall bound for an identified robot."""
    joint = joint_limits(terms)
    kw = {"control_rate": control_rate}
    if params.robot == "atlas":
        from ..atlas.sim import FALL_BOUND

        kw["fall_bound"] = FALL_BOUND
    return SimulationOptions(**kw).with_limits(WaistLimits(tau_max=joint.tau_max, q2_max=joint.q2_max))


__all__ = ["AcrobotPlant", "AtlasPlant", "acrobot_options", "WAIST_JOINT"]
