"""The robot's joints and IMU <-> the acrobot's state and command: pure functions of the
``RobotTerms`` an identification writes, used by the 3D loop (atlas.sim) and the ROS nodes.

The joint mapping is the one of docs/atlas.md (the conventions of :mod:`.reduce`, pinned against
the URDF's forward kinematics in tests/test_identification.py), for either stance foot:

    theta = akx - akx_posture              (absolute lean of link 1, foot flat: ``ankle`` source)
    q1    = theta - theta0                 (theta0 = posture_offset of the params file)
    q2    = -(back_bkx - back_bkx_posture)

and for the ``imu`` source theta is the pelvis's roll from its reference orientation: with
M = R R_ref^T (R the IMU orientation in the world, R_ref the one at the posture with the foot
flat), the robot leaning left by theta about the world's -x after any heading psi about z is
M = Rz(psi) Rx(-theta), whose last row (0, -sin theta, cos theta) does not depend on psi:
theta = -atan2(M21, M22), the 3D loop's formula for the talus (atlas.sim). Its rate is the
angular velocity about the heading axis: theta_dot = -(h . R omega_body), h = (M00, M10, 0)/|.|.

Commands go out as back_bkx's five interfaces (ros2_control multi-interface forward command,
in this order): position, velocity [URDF sign], effort, stiffness, damping, so that the joint's
servo tau_bkx = effort + stiffness (position - bkx) + damping (velocity - bkx_dot) is the
acrobot servo's tau2 = tau_ff + kp (q2_ref - q2) + kv (q2d_ref - q2_dot) with tau_bkx = -tau2:
position = posture - q2_ref, velocity = -q2d_ref, effort = -(tau_ff + waist_gravity_ff), and the
gains unchanged (the sign enters both sides).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from ..model.params import RobotTerms
from .reduce import WAIST_JOINT

COMMAND_FIELDS = ("position", "velocity", "effort", "stiffness", "damping")


@dataclass(frozen=True)
class WaistCommand:
    """back_bkx's command in the URDF's sign and units: rad, rad/s, N m, N m/rad, N m s/rad."""

    position: float
    velocity: float
    effort: float
    stiffness: float
    damping: float

    def to_list(self) -> list[float]:
        return [self.position, self.velocity, self.effort, self.stiffness, self.damping]

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_list(cls, data) -> "WaistCommand":
        if len(data) != 5:
            raise ValueError(f"a back_bkx command has 5 entries ({', '.join(COMMAND_FIELDS)}), got {len(data)}")
        return cls(*(float(v) for v in data))


def quat_matrix(w: float, x: float, y: float, z: float):
    """Rotation matrix (rows) of the unit quaternion (w, x, y, z)."""
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def lean_quaternion(theta: float, reference=(1.0, 0.0, 0.0, 0.0), heading: float = 0.0) -> tuple:
    """(w, x, y, z) of the IMU leaning ``theta`` to the robot's left (about world -x) from its
    ``reference`` orientation, after a heading turn about z: q = qz(heading) qx(-theta) q_ref.
    The inverse of :func:`lean_from_imu` (used by the acrobot simulator and the tests)."""
    def mul(a, b):
        aw, ax, ay, az = a
        bw, bx, by, bz = b
        return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)

    qx = (math.cos(-theta / 2), math.sin(-theta / 2), 0.0, 0.0)
    qz = (math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2))
    return mul(qz, mul(qx, tuple(reference)))


def lean_from_imu(quat_wxyz, omega_body, reference=(1.0, 0.0, 0.0, 0.0)) -> tuple[float, float]:
    """(theta, theta_dot): the absolute lean of link 1 [rad, + = left] and its rate from the
    pelvis IMU's orientation (w, x, y, z) and body-frame angular velocity [rad/s] (module doc)."""
    R = quat_matrix(*quat_wxyz)
    Q = quat_matrix(*reference)
    # M = R Q^T: M[i][j] = sum_k R[i][k] Q[j][k]
    m = lambda i, j: R[i][0] * Q[j][0] + R[i][1] * Q[j][1] + R[i][2] * Q[j][2]  # noqa: E731
    theta = -math.atan2(m(2, 1), m(2, 2))
    hx, hy = m(0, 0), m(1, 0)
    n = math.hypot(hx, hy)
    wx, wy, wz = omega_body
    # world angular velocity R omega, its component along the heading axis
    ow_x = R[0][0] * wx + R[0][1] * wy + R[0][2] * wz
    ow_y = R[1][0] * wx + R[1][1] * wy + R[1][2] * wz
    theta_dot = -(hx * ow_x + hy * ow_y) / n if n > 0 else math.nan
    return theta, theta_dot


def acrobot_state(terms: RobotTerms, bkx: float, bkx_dot: float, theta: float, theta_dot: float):
    """(q1, q2, q1_dot, q2_dot) from back_bkx's angle and rate and the absolute lean theta."""
    return (theta - terms.posture_offset, -(bkx - terms.waist_posture), theta_dot, -bkx_dot)


def lean_from_ankle(terms: RobotTerms, akx: float, akx_dot: float) -> tuple[float, float]:
    """(theta, theta_dot) from the stance ankle roll with the foot assumed flat."""
    return akx - terms.ankle_posture, akx_dot


def joint_angles(terms: RobotTerms, q1: float, q2: float, q1d: float, q2d: float) -> dict:
    """The inverse mapping: {joint: (angle, rate)} of the stance ankle roll and back_bkx for an
    acrobot state (foot flat), as a simulator of the acrobot publishes them."""
    theta = q1 + terms.posture_offset
    return {terms.ankle_joint: (theta + terms.ankle_posture, q1d),
            WAIST_JOINT: (terms.waist_posture - q2, -q2d)}


def waist_command(terms: RobotTerms, tau_ff: float, q2_ref: float, q2d_ref: float, kp: float, kv: float,
                  feed_forward: bool = True) -> WaistCommand:
    """back_bkx's command for the acrobot command (module doc), clipped to the URDF's limits:
    position within [lower, upper], effort within +-effort, velocity within +-velocity; gains
    >= 0. Never returns a non-finite entry: the caller passes a guarded (finite) command."""
    ff = terms.waist_gravity_ff if feed_forward else 0.0
    pos = min(max(terms.waist_posture - q2_ref, terms.waist_lower), terms.waist_upper)
    vel = min(max(-q2d_ref, -terms.waist_velocity), terms.waist_velocity)
    eff = min(max(-(tau_ff + ff), -terms.waist_effort), terms.waist_effort)
    return WaistCommand(pos, vel, eff, max(kp, 0.0), max(kv, 0.0))


def acrobot_command(terms: RobotTerms, cmd: WaistCommand) -> tuple[float, float, float, float, float]:
    """The inverse: (tau_ff, q2_ref, q2d_ref, kp, kv) of the acrobot servo that a back_bkx
    command applies (what the acrobot simulator does with a command it receives). No
    feed-forward is removed: on the acrobot plant ``terms.waist_gravity_ff`` is 0 unless the
    params file has one, and then the plant has no static waist load, so the simulator removes
    it (the in-process acrobot loop never adds it)."""
    return (-cmd.effort - terms.waist_gravity_ff, terms.waist_posture - cmd.position, -cmd.velocity,
            cmd.stiffness, cmd.damping)


def hold_command(bkx_measured: float, damping: float, terms: RobotTerms | None = None) -> WaistCommand:
    """The safe command when the state is missing, stale or invalid: hold the waist where it is
    measured (position = measured, clipped to the URDF range), no velocity, no effort, damping
    only (stiffness 0)."""
    pos = bkx_measured if math.isfinite(bkx_measured) else (terms.waist_posture if terms else 0.0)
    if terms is not None:
        pos = min(max(pos, terms.waist_lower), terms.waist_upper)
    return WaistCommand(float(pos), 0.0, 0.0, 0.0, float(max(damping, 0.0)))


__all__ = ["COMMAND_FIELDS", "WAIST_JOINT", "WaistCommand", "acrobot_command", "acrobot_state", "hold_command",
           "joint_angles", "lean_from_ankle", "lean_from_imu", "lean_quaternion", "quat_matrix", "waist_command"]
