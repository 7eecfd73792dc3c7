"""Reduce a multibody robot standing on one foot to the planar acrobot (lateral / roll balance).

Definitions (docs/atlas.md has the figure-free version):

* Frozen posture: every joint at its posture angle; the stance foot flat. All geometry is
  expressed in the stance-foot frame with its origin on the ankle roll axis: x along the
  ankle roll axis (forward), y to the robot's left, z up. Only the frontal (y, z) plane is used.
* Link 1: every body between the stance ankle roll joint and back_bkx (stance leg above the
  ankle, pelvis, lower torso, the lifted leg). Link 2: everything above back_bkx.
* Angles are positive when the robot leans to its LEFT (rotation about -x). The absolute lean
  of link 1 is theta; the waist's relative angle is psi.  For the URDF's axes (ankle roll and
  back_bkx both about +x of their child frames) theta = akx - akx_posture with the foot flat and
  psi = -(back_bkx - back_bkx_posture).
* Balanced posture offset theta0: the lean at which the whole-body centre of mass is over the
  ankle axis with the waist at its posture angle.  The acrobot's upright is that pose:
  q1 = theta - theta0, q2 = psi.
* Composite bodies at the balanced pose give m1, m2, L1 (ankle axis to waist axis), Lc1 (ankle
  axis to link-1 COM), Lc2 (waist axis to link-2 COM), all in the frontal plane, and Ic1, Ic2
  (roll inertia about an axis through each COM parallel to the ankle axis).

What the planar acrobot neglects is reported, never hidden: the angle between the two roll axes,
the link-1 COM's angle off the ankle–waist line, the link-2 COM's angle off the link-1 line
(at q2 = 0 the acrobot assumes both COMs lie on the line through the joints), and the
off-plane (x) offsets, which do not enter roll dynamics about parallel axes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.gravity import fit_gravity_model
from ..model.params import AcrobotParams
from .urdf import RobotModel, UrdfError, load_urdf

GRAVITY = 9.81

#: Fit box for all gravity-model fits here (q1, q2 about the balanced posture) [rad]: the
#: lean range where the COM is over the foot and the v5 waist's range of motion.
FIT_Q1 = (-0.08, 0.08)
FIT_Q2 = (-0.5, 0.5)

WAIST_JOINT = "back_bkx"
#: swing-leg lift [rad] of identify and of the 3D loop, the same default for both (hip -lift,
#: knee 2 lift, ankle -lift): the 3D robot stands with its swing foot clear of the ground
SWING_LIFT = 0.5
STANCES = ("right", "left")
POSTURE_PRESETS = ("zero", "arms-down")


class IdentificationError(InputError):
    """Bad stance, posture or robot for the reduction."""


def stance_names(stance: str) -> dict:
    """Joint and link names of the stance and swing legs (DRC naming)."""
    if stance not in STANCES:
        raise IdentificationError(f"unknown stance foot {stance!r} (choose right or left)")
    s, w = ("r", "l") if stance == "right" else ("l", "r")
    return {
        "ankle": f"{s}_leg_akx", "ankle_pitch": f"{s}_leg_aky", "foot": f"{s}_foot",
        "swing_hpy": f"{w}_leg_hpy", "swing_kny": f"{w}_leg_kny", "swing_aky": f"{w}_leg_aky",
        "swing_foot": f"{w}_foot", "swing_prefix": f"{w}_leg_",
    }


def required_joints(stance: str = "right") -> dict:
    """{joint: what it is} of the joints the reduction stands on: the stance ankle roll (the
    acrobot's joint 1) and the waist roll back_bkx (joint 2)."""
    return {stance_names(stance)["ankle"]: f"the {stance} ankle roll, the acrobot's joint 1 for --stance {stance}",
            WAIST_JOINT: "the waist roll, the acrobot's joint 2"}


def load_robot(path, stance: str = "right") -> RobotModel:
    """The URDF file ``path`` for standing on ``stance`` foot: a missing stance ankle or waist
    joint is reported by its name (:func:`required_joints`)."""
    return load_urdf(path, required_joints(stance))


def posture_angles(robot: RobotModel, posture: str | dict = "zero", stance: str = "right",
                   lift: float = 0.0) -> dict:
    """Joint angles of a posture: ``zero`` (every joint at 0, as in the file), ``arms-down``
    (shoulder roll shx = -1.3 / +1.3 rad for left / right, the arms beside the torso), a mapping
    {joint: rad}, or a TOML/JSON file holding one (optionally under ``[posture]``).

    ``lift`` [rad] bends the swing leg (hip pitch -lift, knee 2 lift, ankle pitch -lift) to clear
    the ground; 0 keeps the posture as given.
    """
    names = stance_names(stance)
    if isinstance(posture, dict):
        q = dict(posture)
        label = "posture"
    elif posture == "zero":
        q = {}
        label = posture
    elif posture == "arms-down":
        q = {"l_arm_shx": -1.3, "r_arm_shx": 1.3}
        label = posture
    else:
        q = _load_posture_file(posture)
        label = f"posture file {posture!r}"
    movable = set(robot.movable_joints())
    out = {}
    for k, v in q.items():
        if k not in movable:
            raise IdentificationError(f"{label}: robot has no movable joint {k!r}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise IdentificationError(f"{label}: joint {k!r} angle {v!r} is not a finite number")
        j = robot.joints[k]
        if not (j.lower - 1e-9 <= v <= j.upper + 1e-9):
            raise IdentificationError(
                f"{label}: joint {k!r} angle {v!r} is outside its limits [{j.lower}, {j.upper}]")
        out[k] = float(v)
    if lift:
        for key, f in (("swing_hpy", -1.0), ("swing_kny", 2.0), ("swing_aky", -1.0)):
            jn = names[key]
            if jn in movable:
                out[jn] = out.get(jn, 0.0) + f * lift
    return out


def _load_posture_file(spec: str) -> dict:
    p = Path(spec)
    if p.is_dir():
        raise IdentificationError(f"posture {spec!r} is a folder, not a .toml/.json file of joint angles")
    if p.suffix.lower() not in (".toml", ".json"):
        raise IdentificationError(
            f"unknown posture {spec!r} (use zero, arms-down or a .toml/.json file of joint angles)")
    try:
        text = p.read_text()
    except OSError as exc:
        raise IdentificationError(f"cannot read posture file {spec!r}: {exc.strerror}") from None
    try:
        if p.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import tomllib

            data = tomllib.loads(text)
    except ValueError as exc:
        raise IdentificationError(f"posture file {spec!r} is malformed: {exc}") from None
    if isinstance(data, dict) and isinstance(data.get("posture"), dict):
        data = data["posture"]
    if not isinstance(data, dict):
        raise IdentificationError(f"posture file {spec!r} must hold a table of joint angles")
    return data


@dataclass
class Bodies:
    """Point-mass-plus-inertia description of rigid bodies, all in one frame.

    mass (n,), com (n, 3), inertia (n, 3, 3) about each COM in the frame's axes, names (n,).
    """

    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    names: list

    def subset(self, mask) -> "Bodies":
        mask = np.asarray(mask, bool)
        return Bodies(self.mass[mask], self.com[mask], self.inertia[mask],
                      [n for n, k in zip(self.names, mask) if k])


def composite_roll(b: Bodies, point_yz) -> tuple[float, np.ndarray, float]:
    """(mass, COM (y, z), roll inertia about the x-parallel axis through the COM)."""
    m = float(b.mass.sum())
    c = (b.mass[:, None] * b.com).sum(axis=0) / m
    dy = b.com[:, 1] - c[1]
    dz = b.com[:, 2] - c[2]
    I = float(np.sum(b.inertia[:, 0, 0] + b.mass * (dy**2 + dz**2)))
    return m, c[1:] - np.asarray(point_yz, float), I


def _rot_yz(y, z, ang):
    """Rotate (y, z) about the x axis by ``ang`` in the lean-LEFT sense (about -x)."""
    c, s = np.cos(ang), np.sin(ang)
    return y * c + z * s, -y * s + z * c


@dataclass
class PlanarRobot:
    """The frozen robot in the stance-foot frame, ready to lean and bend in the frontal plane."""

    link1: Bodies
    link2: Bodies
    ankle_yz: np.ndarray  # (2,) always (0, 0): the frame origin is on the ankle axis
    waist_yz: np.ndarray  # (2,) waist axis in the frontal plane
    axis_angle: float  # rad, angle between the waist and ankle roll axes (neglected)
    foot_y: tuple  # (min, max) lateral extent of the foot sole relative to the ankle axis [m]
    foot_bottom_z: float  # m, sole height relative to the ankle axis

    def configure(self, theta, psi):
        """Broadcast: COM positions (y, z) of all bodies for absolute lean theta and waist psi.
        Returns (y1, z1, y2, z2) arrays of shape broadcast(theta, psi) + (n_i,)."""
        theta = np.asarray(theta, float)[..., None]
        psi = np.asarray(psi, float)[..., None]
        wy, wz = self.waist_yz
        y2, z2 = _rot_yz(self.link2.com[:, 1] - wy, self.link2.com[:, 2] - wz, psi)
        y2, z2 = y2 + wy, z2 + wz
        y1, z1 = _rot_yz(self.link1.com[:, 1], self.link1.com[:, 2], theta)
        y2, z2 = _rot_yz(y2, z2, theta)
        return y1, z1, y2, z2

    def com_y(self, theta, psi):
        y1, _, y2, _ = self.configure(theta, psi)
        M = self.link1.mass.sum() + self.link2.mass.sum()
        return ((y1 * self.link1.mass).sum(-1) + (y2 * self.link2.mass).sum(-1)) / M

    def gravity_state(self, theta, psi, g=GRAVITY):
        """g := -g(1) = M g y_com [N m] (positive when gravity pulls the lean further left)."""
        M = self.link1.mass.sum() + self.link2.mass.sum()
        return M * g * self.com_y(theta, psi)

    def waist_gravity(self, theta, psi, g=GRAVITY):
        """Gravity term g(2) of the waist [N m]: -(gravity torque on link 2 about the waist,
        in the lean-left sense)."""
        y1, z1, y2, z2 = self.configure(theta, psi)
        wy, wz = _rot_yz(self.waist_yz[0], self.waist_yz[1], np.asarray(theta, float))
        return -g * ((y2 - np.asarray(wy)[..., None]) * self.link2.mass).sum(-1)

    def balanced_lean(self, psi=0.0) -> float:
        """theta0: the lean at which the COM is over the ankle axis (errata 11)."""
        y1, z1, y2, z2 = self.configure(0.0, psi)
        m = np.concatenate([self.link1.mass, self.link2.mass])
        yc = float((np.concatenate([y1, y2]) * m).sum() / m.sum())
        zc = float((np.concatenate([z1, z2]) * m).sum() / m.sum())
        return -math.atan2(yc, zc)

    def mass_matrix(self, theta, psi) -> np.ndarray:
        """Exact 2x2 planar mass matrix [[M11, M12], [M12, M22]] of (theta, psi)."""
        y1, z1, y2, z2 = self.configure(theta, psi)
        wy, wz = _rot_yz(self.waist_yz[0], self.waist_yz[1], float(theta))
        M11 = np.sum(self.link1.inertia[:, 0, 0] + self.link1.mass * (y1**2 + z1**2))
        r2w = (y2 - wy, z2 - wz)
        M22 = np.sum(self.link2.inertia[:, 0, 0] + self.link2.mass * (r2w[0]**2 + r2w[1]**2))
        M12 = np.sum(self.link2.inertia[:, 0, 0] + self.link2.mass * (r2w[0] * y2 + r2w[1] * z2))
        M11 = M11 + np.sum(self.link2.inertia[:, 0, 0] + self.link2.mass * (y2**2 + z2**2))
        return np.array([[M11, M12], [M12, M22]])


def _foot_sole(robot: RobotModel, foot: str, R_foot, p_foot, R_ref, p_ref):
    """Lateral extent and height of the sole (lowest faces of the foot's collision boxes),
    in the reference (stance-foot) frame."""
    pts = []
    for c in robot.links[foot].collisions:
        if c.kind != "box":
            continue
        sx, sy, sz = c.size
        corners = np.array([[ix * sx / 2, iy * sy / 2, iz * sz / 2]
                            for ix in (-1, 1) for iy in (-1, 1) for iz in (-1, 1)])
        w = (R_foot @ (c.xyz[:, None] + c.R @ corners.T)).T + p_foot
        pts.append((R_ref.T @ (w - p_ref).T).T)
    if not pts:
        raise UrdfError(f"stance foot link {foot!r} has no collision boxes (the foot's shape is needed)")
    pts = np.concatenate(pts)
    zmin = pts[:, 2].min()
    sole = pts[pts[:, 2] <= zmin + 1e-3]
    return (float(sole[:, 1].min()), float(sole[:, 1].max())), float(zmin)


def _names(links, most: int = 6) -> str:
    links = sorted(links)
    shown = ", ".join(repr(n) for n in links[:most])
    return shown + (f" and {len(links) - most} more" if len(links) > most else "")


def _check_masses(robot: RobotModel, ankle: str, below_foot: set, upper: set) -> None:
    """Both links of the acrobot need mass: say which links of which robot have none."""
    src = f"robot description {robot.source!r}" if robot.source else "robot description"
    lower = [n for n in robot.links if n not in below_foot and n not in upper]
    massless = lambda names: [n for n in names if not robot.links[n].mass > 0]  # noqa: E731
    if not any(robot.links[n].mass > 0 for n in robot.links):
        raise IdentificationError(
            f"{src} has no mass: none of its links ({_names(robot.links)}) has an <inertial> "
            f"with a <mass value> > 0, so it cannot be simulated")
    if not any(robot.links[n].mass > 0 for n in upper):
        raise IdentificationError(
            f"{src} has no mass above joint {WAIST_JOINT!r} (link 2): its links {_names(massless(upper))} "
            f"have no <inertial> with a <mass value> > 0")
    if not any(robot.links[n].mass > 0 for n in lower):
        raise IdentificationError(
            f"{src} has no mass between the stance ankle {ankle!r} and joint {WAIST_JOINT!r} (link 1): "
            f"its links {_names(massless(lower))} have no <inertial> with a <mass value> > 0")


def planar_robot(robot: RobotModel, stance: str = "right", posture: dict | None = None) -> PlanarRobot:
    """Frozen robot at ``posture`` in the stance-foot frame (from the URDF's mass properties)."""
    names = stance_names(stance)
    for jn in (names["ankle"], WAIST_JOINT):
        j = robot.joint(jn)
        if j.type not in ("revolute", "continuous"):
            raise UrdfError(f"joint {jn!r} is {j.type}, expected a revolute joint")
    posture = posture or {}
    poses = robot.forward_kinematics(posture)
    ankle = robot.joints[names["ankle"]]
    foot = ankle.child
    R_f, p_f = poses[foot]  # frame origin on the ankle axis (URDF joint frame = child frame)
    ax_a = R_f @ ankle.axis
    # reference frame: x along the ankle roll axis (pointing forward), z up as in the foot
    if ax_a[0] < 0:
        ax_a = -ax_a
    R_ref = R_f.copy()
    waist = robot.joints[WAIST_JOINT]
    R_w, p_w = poses[waist.child]
    ax_w = R_w @ waist.axis
    axis_angle = float(math.acos(min(1.0, abs(float(ax_a @ ax_w)))))
    # upper body: the subtree of back_bkx; lower: everything else except the stance foot
    upper = set(robot.subtree_links(waist.child))
    below_foot = set(robot.subtree_links(foot))
    if upper & below_foot:
        raise UrdfError(f"joint {WAIST_JOINT!r} is not above the stance ankle {names['ankle']!r}")
    _check_masses(robot, names["ankle"], below_foot, upper)
    ms, coms, Is, nm, is2 = [], [], [], [], []
    for ln, link in robot.links.items():
        if ln in below_foot or link.mass <= 0:
            continue
        R, p = poses[ln]
        c = R_ref.T @ (p + R @ link.com - p_f)
        I = R_ref.T @ R @ link.inertia @ R.T @ R_ref
        ms.append(link.mass)
        coms.append(c)
        Is.append(I)
        nm.append(ln)
        is2.append(ln in upper)
    bodies = Bodies(np.array(ms), np.array(coms), np.array(Is), nm)
    is2 = np.array(is2)
    wp = R_ref.T @ (p_w - p_f)
    # where the waist axis crosses the frontal plane x = 0 (a point of the axis line)
    axw = R_ref.T @ ax_w
    if abs(axw[0]) > 1e-9:
        wp = wp - axw * (wp[0] / axw[0])
    foot_y, zb = _foot_sole(robot, foot, R_f, p_f, R_ref, p_f)
    return PlanarRobot(bodies.subset(~is2), bodies.subset(is2), np.zeros(2), wp[1:].copy(),
                       axis_angle, foot_y, zb)


@dataclass
class Identification:
    """The seven acrobot parameters and what the reduction knows about them (SI, rad)."""

    params: AcrobotParams
    total_mass: float
    M12_M11: float  # acrobot model at q2 = 0
    M12_M11_exact: float  # multibody planar mass matrix at the balanced pose
    Kg1: float  # of g = -g(1) = Kg1 q1 + Kg2 q2, acrobot fit over FIT box
    Kg2: float
    Kg1_exact: float  # same fit on the multibody gravity (no acrobot approximation)
    Kg2_exact: float
    waist_limits: dict  # lower, upper, effort, velocity
    posture_offset: float  # theta0 [rad], lean of the balanced pose from the posture (q1 convention)
    com_offset_at_posture: float  # m, lateral COM offset from the ankle at the posture, unleaned
    com_height: float  # m, COM distance from the ankle axis
    com_exit_lean: tuple  # (q1 toward the robot's right, q1 toward its left) where the COM leaves the foot
    foot_y: tuple  # m, sole lateral extent relative to the ankle axis
    neglected: dict  # angles the acrobot treats as zero [rad]
    stance: str
    posture: dict
    fit_box: dict
    planar: PlanarRobot = field(repr=False, default=None)
    #: static waist gravity torque at the balanced pose [N m, acrobot tau2 sense]: what the waist
    #: must supply to hold the upper body there (the acrobot has none at its upright); fed forward
    #: by the 3D loop and by the ROS controller node
    waist_gravity_ff: float = 0.0
    #: the IMU link (the URDF root, the pelvis) and its world orientation (w, x, y, z) at the
    #: posture with the stance foot flat: the zero of the IMU lean (identification.mapping)
    imu_link: str = ""
    imu_reference: tuple = (1.0, 0.0, 0.0, 0.0)

    def equilibrium_line(self) -> dict:
        """g = 0 in URDF joint angles: back_bkx = slope (ankle - theta0) (zero-posture joints)."""
        k = self.Kg1_exact / self.Kg2_exact
        return {"form": "back_bkx = slope * (akx - akx0)", "slope": k, "akx0": self.posture_offset,
                "note_form": "q2 = 4(-q1 + 0.125) in the note's (ankle, waist) = (-q1, q2)"}

    def to_dict(self) -> dict:
        p = self.params
        return {
            "L1": p.L1, "m1": p.m1, "Lc1": p.Lc1, "Ic1": p.Ic1, "m2": p.m2, "Lc2": p.Lc2, "Ic2": p.Ic2,
            "g": p.g, "a": p.a, "b": p.b, "c": p.c, "d": p.d, "e": p.e,
            "total_mass": self.total_mass, "M12_M11": self.M12_M11, "M12_M11_exact": self.M12_M11_exact,
            "Kg1": self.Kg1, "Kg2": self.Kg2, "Kg1_exact": self.Kg1_exact, "Kg2_exact": self.Kg2_exact,
            "waist_limits": self.waist_limits, "posture_offset": self.posture_offset,
            "com_offset_at_posture": self.com_offset_at_posture, "com_height": self.com_height,
            "com_exit_lean": list(self.com_exit_lean), "foot_y": list(self.foot_y),
            "neglected": self.neglected, "stance": self.stance, "posture": self.posture,
            "fit_box": self.fit_box, "equilibrium_line": self.equilibrium_line(),
            "waist_gravity_ff": self.waist_gravity_ff, "imu_link": self.imu_link,
            "imu_reference": list(self.imu_reference),
        }


def reduce_planar(pr: PlanarRobot, g: float = GRAVITY) -> tuple[AcrobotParams, dict]:
    """Acrobot parameters from the frozen robot at its balanced pose; also the neglected angles."""
    th0 = pr.balanced_lean(0.0)
    y1, z1, y2, z2 = pr.configure(th0, 0.0)
    b1 = Bodies(pr.link1.mass, np.stack([np.zeros_like(y1), y1, z1], 1), pr.link1.inertia, pr.link1.names)
    b2 = Bodies(pr.link2.mass, np.stack([np.zeros_like(y2), y2, z2], 1), pr.link2.inertia, pr.link2.names)
    wy, wz = _rot_yz(pr.waist_yz[0], pr.waist_yz[1], th0)
    m1, r1, I1 = composite_roll(b1, (0.0, 0.0))
    m2, r2, I2 = composite_roll(b2, (float(wy), float(wz)))
    L1 = math.hypot(wy, wz)
    # lean-left angles from vertical of the link-1 line, link-1 COM and link-2 COM line
    ang = lambda yz: math.atan2(yz[0], yz[1])  # noqa: E731
    beta1 = ang((float(wy), float(wz)))
    alpha1 = ang(r1)
    alpha2 = ang(r2)
    params = AcrobotParams(m1=m1, m2=m2, L1=L1, Lc1=float(np.hypot(*r1)), Lc2=float(np.hypot(*r2)),
                           Ic1=I1, Ic2=I2, g=g, robot="atlas")
    neglected = {
        "roll_axes_angle": pr.axis_angle,
        "link1_line_from_vertical": beta1,
        "link1_com_off_link1_line": alpha1 - beta1,
        "link2_com_off_link1_line": alpha2 - beta1,
        "link2_com_from_vertical": alpha2,
    }
    return params, neglected


def identify_planar(pr: PlanarRobot, stance: str, posture: dict, waist_limits: dict,
                    g: float = GRAVITY) -> Identification:
    params, neglected = reduce_planar(pr, g)
    th0 = pr.balanced_lean(0.0)
    fit = fit_gravity_model(params, FIT_Q1, FIT_Q2)
    n = 41
    Q1, Q2 = np.meshgrid(np.linspace(*FIT_Q1, n), np.linspace(*FIT_Q2, n), indexing="ij")
    G = pr.gravity_state(th0 + Q1, Q2, g)
    (k1, k2), *_ = np.linalg.lstsq(np.stack([Q1.ravel(), Q2.ravel()], 1), G.ravel(), rcond=None)
    M = pr.mass_matrix(th0, 0.0)
    a, b, c = params.a, params.b, params.c
    y1, z1, y2, z2 = pr.configure(0.0, 0.0)
    m = np.concatenate([pr.link1.mass, pr.link2.mass])
    yc = float((np.concatenate([y1, y2]) * m).sum() / m.sum())
    zc = float((np.concatenate([z1, z2]) * m).sum() / m.sum())
    r = math.hypot(yc, zc)
    fy = pr.foot_y
    exit_ = (math.asin(max(-1.0, fy[0] / r)), math.asin(min(1.0, fy[1] / r)))
    return Identification(
        params=params, total_mass=float(m.sum()), M12_M11=(b + c) / (a + b + 2 * c),
        M12_M11_exact=float(M[0, 1] / M[0, 0]), Kg1=fit.model.Kg1, Kg2=fit.model.Kg2,
        Kg1_exact=float(k1), Kg2_exact=float(k2), waist_limits=waist_limits, posture_offset=th0,
        com_offset_at_posture=yc, com_height=r, com_exit_lean=exit_, foot_y=fy,
        neglected=neglected, stance=stance, posture=dict(posture),
        fit_box={"q1": list(FIT_Q1), "q2": list(FIT_Q2)}, planar=pr,
        waist_gravity_ff=float(pr.waist_gravity(th0, 0.0)),
    )


def identify(robot: RobotModel, stance: str = "right", posture: str | dict = "zero",
             lift: float = SWING_LIFT, g: float = GRAVITY) -> Identification:
    """Reduce ``robot`` standing on ``stance`` foot at ``posture`` to the acrobot (see module doc).

    The total mass includes the stance foot (it stays on the ground and is in neither link).
    """
    names = stance_names(stance)
    robot.joint(names["ankle"])
    w = robot.joint(WAIST_JOINT)
    q = posture_angles(robot, posture, stance, lift)
    pr = planar_robot(robot, stance, q)
    limits = {"lower": w.lower, "upper": w.upper, "effort": w.effort, "velocity": w.velocity}
    ident = identify_planar(pr, stance, q, limits, g)
    ident.total_mass = robot.total_mass
    ident.imu_link = robot.root
    ident.imu_reference = root_reference_quaternion(robot, q, names["foot"])
    return ident


def root_reference_quaternion(robot: RobotModel, posture: dict, foot: str) -> tuple:
    """World orientation (w, x, y, z) of the root link (the pelvis, where the IMU sits) with
    every joint at ``posture`` and the stance ``foot`` flat (its frame aligned with the world's,
    as the 3D loop places it): the orientation at which the IMU lean is zero."""
    poses = robot.forward_kinematics(posture)
    R_foot = poses[foot][0]
    R_root = poses[robot.root][0]
    return _quaternion(R_foot.T @ R_root)


def _quaternion(R) -> tuple:
    """(w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = (0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s)
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = ((R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s)
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = ((R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = ((R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s)
    q = np.array(q) / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    return tuple(float(v) for v in q)


def bodies_from_mujoco(model, data, exclude=()) -> tuple[Bodies, list]:
    """Bodies (world frame) from a MuJoCo model after mj_kinematics / mj_forward: mass,
    COM (xipos) and inertia rotated from the principal frame (ximat, body_inertia)."""
    ms, coms, Is, names, ids = [], [], [], [], []
    for i in range(1, model.nbody):
        if i in exclude or model.body_mass[i] <= 0:
            continue
        R = data.ximat[i].reshape(3, 3)
        ms.append(float(model.body_mass[i]))
        coms.append(data.xipos[i].copy())
        Is.append(R @ np.diag(model.body_inertia[i]) @ R.T)
        names.append(model.body(i).name)
        ids.append(i)
    return Bodies(np.array(ms), np.array(coms), np.array(Is), names), ids
