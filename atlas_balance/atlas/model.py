"""MuJoCo model of the whole robot standing on one foot (needs the ``mujoco`` extra).

Built from the user's URDF through ``mujoco.MjSpec``:

* a free joint between the world and the URDF root (MuJoCo's URDF import would otherwise weld
  the root to the world and drop its mass); the total mass is checked against the URDF;
* a ground plane with friction; only the two feet collide with it (the rest of the body has
  collisions off: a robot whose hand reaches the floor has fallen anyway);
* one actuator per joint: a position servo (kp, kv, force limited to the URDF effort) holding
  every joint at its posture angle, a torque-plus-PD servo on back_bkx whose set-points the
  balance controller writes each control period, force limited to the back_bkx effort, and a
  servo on the stance ankle roll that is used only to hold the pose while the contact settles
  and for static experiments; during balance runs its gains are exactly zero;
* the stance ankle roll and back_bkx joints have their URDF damping set to zero (the acrobot
  has none); the URDF position limits stay active as joint-limit constraints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..identification.reduce import SWING_LIFT, WAIST_JOINT, load_robot, posture_angles, stance_names
from ..identification.urdf import RobotModel, UrdfError


class MujocoMissingError(InputError):
    """MuJoCo is an optional extra."""


def import_mujoco():
    try:
        import mujoco  # noqa: F401
    except ImportError:
        raise MujocoMissingError(
            "this needs MuJoCo: install atlas-balance[mujoco] (pip install 'atlas-balance[mujoco]')"
        ) from None
    return mujoco


#: Servo stiffness of the frozen joints: the URDF effort reached at this error [rad].
HOLD_ERROR = 0.002
#: Damping of the frozen-joint servos as a fraction of their stiffness [s].
HOLD_DAMPING_TIME = 0.02
#: Rotor inertia added to every held joint [kg m^2]: keeps the stiff servos on light distal
#: links (hands, lidar, feet) stable at a 1 ms step; the two acrobot joints get none.
HOLD_ARMATURE = 0.1
#: Ankle lock (settling and static experiments) [N m/rad, N m s/rad].
ANKLE_LOCK_KP = 2.0e4
ANKLE_LOCK_KV = 1.0e3
FRICTION = (1.0, 0.005, 0.0001)
#: Foot-ground contact: stiff (time constant 4 ms, impedance 0.95-0.99) so the free-ankle foot
#: does not rock on a soft contact; MuJoCo's default (20 ms) let it roll by 0.03 rad.
CONTACT_SOLREF = (0.004, 1.0)
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)


@dataclass
class AtlasModel:
    """A compiled single-support model and the indices the balance loop needs."""

    model: object
    robot: RobotModel
    stance: str
    posture: dict  # joint -> rad (including the swing-leg lift)
    names: dict
    ids: dict = field(default_factory=dict)
    hold_gains: dict = field(default_factory=dict)

    def new_data(self):
        mujoco = import_mujoco()
        return mujoco.MjData(self.model)


def _with_free_root(text: str, root: str) -> str:
    i = text.find("<robot")
    j = text.find(">", i)
    if i < 0 or j < 0:
        raise UrdfError("URDF has no <robot> element")
    extra = (f'<link name="atlas_balance_world"/><joint name="atlas_balance_free" type="floating">'
             f'<parent link="atlas_balance_world"/><child link="{root}"/></joint>')
    return text[: j + 1] + extra + text[j + 1:]


def build_model(urdf: str | Path | RobotModel, stance: str = "right", posture="zero",
                lift: float = SWING_LIFT, physics_dt: float = 0.001, robot: RobotModel | None = None,
                keep_visual: bool = False) -> AtlasModel:
    """Compile the single-support model. ``posture`` as in
    :func:`atlas_balance.identification.posture_angles`; ``lift`` bends the swing leg [rad]."""
    mujoco = import_mujoco()
    names = stance_names(stance)
    if robot is None:
        robot = load_robot(urdf, stance)
    path = Path(robot.source)
    robot.joint(names["ankle"])
    robot.joint(WAIST_JOINT)
    q_post = posture_angles(robot, posture, stance, lift)
    if not (math.isfinite(physics_dt) and 0 < physics_dt <= 0.002):
        raise InputError(f"physics_dt={physics_dt!r} must be in (0, 0.002] s")
    try:
        text = path.read_text()
    except OSError as exc:
        raise UrdfError(f"cannot read URDF file {str(path)!r}: {exc.strerror}") from None
    try:
        spec = mujoco.MjSpec.from_string(_with_free_root(text, robot.root))
    except Exception as exc:  # MuJoCo raises ValueError with its parser message
        raise UrdfError(f"MuJoCo cannot load URDF {str(path)!r}: {str(exc).splitlines()[0]}") from None
    spec.option.timestep = physics_dt
    if keep_visual:  # for rendering only: keep the non-colliding collision shapes as visuals
        spec.compiler.discardvisual = False
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    feet = {names["foot"], names["swing_foot"]}
    for body in spec.bodies:
        for g in body.geoms:
            if body.name in feet:
                g.contype, g.conaffinity = 1, 0
                g.friction = list(FRICTION)
                g.condim = 3
                g.solref = list(CONTACT_SOLREF)
                g.solimp = list(CONTACT_SOLIMP)
            else:
                g.contype, g.conaffinity = 0, 0
    floor = spec.worldbody.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [5.0, 5.0, 0.1]
    floor.contype, floor.conaffinity = 0, 1
    floor.friction = list(FRICTION)
    floor.solref = list(CONTACT_SOLREF)
    floor.solimp = list(CONTACT_SOLIMP)
    # a weld of the stance foot to the world, off by default: static experiments switch it on
    weld = spec.add_equality()
    weld.name = "stance_foot_weld"
    weld.type = mujoco.mjtEq.mjEQ_WELD
    weld.objtype = mujoco.mjtObj.mjOBJ_BODY
    weld.name1 = names["foot"]
    weld.name2 = "world"
    weld.active = False
    weld.solref = [0.002, 1.0]
    hold = {}
    for j in spec.joints:
        if j.type != mujoco.mjtJoint.mjJNT_HINGE:
            continue
        uj = robot.joints.get(j.name)
        effort = uj.effort if uj is not None and math.isfinite(uj.effort) else 100.0
        a = spec.add_actuator()
        a.name = f"act_{j.name}"
        a.target = j.name
        a.trntype = mujoco.mjtTrn.mjTRN_JOINT
        a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        a.forcelimited = True
        a.forcerange = [-effort, effort]
        a.ctrllimited = False
        if j.name == WAIST_JOINT:
            # force = ctrl + bias, ctrl = tau_ff + kp q_ref + kv qd_ref, bias = -kp q - kv qd
            a.gainprm[0] = 1.0
            j.damping = np.zeros_like(np.asarray(j.damping, float)) if np.ndim(j.damping) else 0.0
        elif j.name == names["ankle"]:
            a.gainprm[0] = ANKLE_LOCK_KP
            a.biasprm[1], a.biasprm[2] = -ANKLE_LOCK_KP, -ANKLE_LOCK_KV
            j.damping = np.zeros_like(np.asarray(j.damping, float)) if np.ndim(j.damping) else 0.0
            j.frictionloss = 0.0
        else:
            kp = effort / HOLD_ERROR
            kv = HOLD_DAMPING_TIME * kp
            a.gainprm[0] = kp
            a.biasprm[1], a.biasprm[2] = -kp, -kv
            hold[j.name] = (kp, kv)
            j.armature = HOLD_ARMATURE
    try:
        model = spec.compile()
    except Exception as exc:
        raise UrdfError(f"MuJoCo cannot compile URDF {str(path)!r}: {str(exc).splitlines()[0]}") from None
    total = float(np.sum(model.body_mass))
    if abs(total - robot.total_mass) > 1e-6 * max(1.0, robot.total_mass):
        raise UrdfError(f"MuJoCo model mass {total:.6g} kg differs from the URDF's {robot.total_mass:.6g} kg")
    am = AtlasModel(model, robot, stance, q_post, names, hold_gains=hold)
    jid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
    bid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    aid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n)  # noqa: E731
    ankle_j, waist_j = jid(names["ankle"]), jid(WAIST_JOINT)
    talus = robot.joints[names["ankle"]].parent
    am.ids = {
        "ankle_jnt": ankle_j, "waist_jnt": waist_j, "ankle_qpos": int(model.jnt_qposadr[ankle_j]), "ankle_dof": int(model.jnt_dofadr[ankle_j]),
        "waist_qpos": int(model.jnt_qposadr[waist_j]), "waist_dof": int(model.jnt_dofadr[waist_j]),
        "ankle_act": aid(f"act_{names['ankle']}"), "waist_act": aid(f"act_{WAIST_JOINT}"),
        "talus": bid(talus), "foot": bid(names["foot"]), "swing_foot": bid(names["swing_foot"]),
        "utorso": bid(robot.joints[WAIST_JOINT].child), "root": bid(robot.root),
        "floor_geom": mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor"),
        "foot_weld": mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, "stance_foot_weld"),
    }
    am.ids["foot_geoms"] = [i for i in range(model.ngeom) if model.geom_bodyid[i] == am.ids["foot"]]
    am.ids["swing_geoms"] = [i for i in range(model.ngeom) if model.geom_bodyid[i] == am.ids["swing_foot"]]
    am.ids["hinge_qpos"] = {model.joint(i).name: int(model.jnt_qposadr[i]) for i in range(model.njnt)
                            if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE}
    am.ids["act_of"] = {model.joint(int(model.actuator_trnid[i, 0])).name: i for i in range(model.nu)}
    am.waist_effort = float(model.actuator_forcerange[am.ids["waist_act"], 1])
    am.waist_range = tuple(float(v) for v in model.jnt_range[waist_j])
    return am


def place(am: AtlasModel, data, ankle: float, waist: float, foot_z: float = 0.0) -> None:
    """Set the posture with the stance ankle roll at ``ankle`` and back_bkx at ``waist``
    (URDF joint angles), the stance foot flat with its sole at height ``foot_z``, at rest;
    servo set-points at the same angles."""
    mujoco = import_mujoco()
    m = am.model
    data.qpos[:] = 0.0
    data.qvel[:] = 0.0
    data.qpos[3] = 1.0
    hq = am.ids["hinge_qpos"]
    for jn, v in am.posture.items():
        if jn in hq:
            data.qpos[hq[jn]] = v
    data.qpos[am.ids["ankle_qpos"]] = ankle
    data.qpos[am.ids["waist_qpos"]] = waist
    mujoco.mj_kinematics(m, data)
    Rf = data.xmat[am.ids["foot"]].reshape(3, 3).copy()
    pf = data.xpos[am.ids["foot"]].copy()
    # lowest point of the foot geoms in the foot frame (boxes)
    zmin = math.inf
    for gi in am.ids["foot_geoms"]:
        if m.geom_type[gi] != mujoco.mjtGeom.mjGEOM_BOX:
            continue
        Rg = data.geom_xmat[gi].reshape(3, 3)
        s = m.geom_size[gi]
        for sx in (-1, 1):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    w = data.geom_xpos[gi] + Rg @ (s * np.array([sx, sy, sz]))
                    zmin = min(zmin, float((Rf.T @ (w - pf))[2]))
    # root pose so that the foot frame is the identity with its sole at foot_z
    Rr = Rf.T  # world_R_root = (root_R_foot)^-1 when world_R_foot = I and the root was I
    pr = -Rf.T @ pf + np.array([0.0, 0.0, foot_z - zmin])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, Rr.ravel())
    data.qpos[3:7] = quat
    data.qpos[0:3] = pr
    for jn, ai in am.ids["act_of"].items():
        if jn in (WAIST_JOINT,):
            continue
        data.ctrl[ai] = data.qpos[hq[jn]]
    mujoco.mj_forward(m, data)


def weld_foot(am: AtlasModel, data) -> None:
    """Weld the stance foot to the world where it is now (static experiments)."""
    mujoco = import_mujoco()
    m, i = am.model, am.ids["foot_weld"]
    f = am.ids["foot"]
    # eq_data (weld): anchor on body 2 (3), relpose of body 1 in body 2 (pos 3, quat 4), torquescale
    # relpose = pose of body 2 (world) in body 1's (foot) frame
    R = data.xmat[f].reshape(3, 3)
    m.eq_data[i, :] = 0.0
    m.eq_data[i, 3:6] = -R.T @ data.xpos[f]
    q = data.xquat[f]
    m.eq_data[i, 6:10] = (q[0], -q[1], -q[2], -q[3])
    m.eq_data[i, 10] = 1.0
    data.eq_active[i] = 1
    mujoco.mj_forward(m, data)


def talus_reference(am: AtlasModel) -> np.ndarray:
    """World orientation of link 1's base (the talus) at the posture with the foot flat and the
    ankle at its posture angle: the zero of the absolute lean theta."""
    d = am.new_data()
    place(am, d, am.posture.get(am.names["ankle"], 0.0), am.posture.get(WAIST_JOINT, 0.0))
    return d.xmat[am.ids["talus"]].reshape(3, 3).copy()
