"""Calibration on the robot: the measurement routine a real robot runs before it balances on the
waist alone, here on the simulated robot (an :class:`~atlas_balance.atlas.sim.AtlasBalance`,
possibly with :func:`~atlas_balance.atlas.robustness.perturb_upper_body` applied), starting from
the URDF's identification. It sees what a robot's sensors give: the lean of link 1 (the talus
roll and its rate, as the 3D loop measures it), the waist encoder, and the joint torques as the
robot's torque sensing reads them (the actuator forces plus white noise of std ``torque_noise``
per sample, seeded).

**1. Static postures** (the note's Figs 4-5). On a grid of (q1, q2) about the URDF's balanced
pose, keeping the poses whose predicted centre of mass is within ``support_fraction`` of the
foot's half-width, the stance ankle roll and back_bkx are servoed (the 3D loop's settling lock,
within the robot's effort limits) until the robot is at rest, then the two torques are averaged
over ``hold`` s. A pose that does not come to rest, saturates a servo or rolls the foot off the
ground is left out (and counted). At rest the torques are the gravity vector; in acrobot terms
with offsets (the planar multibody's exact form: a link's gravity moment is a sinusoid of its
absolute angle),

    g(1) = -(u1 sin q1 + v1 cos q1 + u2 sin(q1 + q2) + v2 cos(q1 + q2)),
    g(2) = -(u2 sin(q1 + q2) + v2 cos(q1 + q2)),

one linear least-squares fit of both channels (q1 from the URDF's balanced pose). The waist
channel alone fixes (u2, v2); the ankle channel then needs only the lean's spread, so the fit is
well conditioned although the poses lie along the g = 0 band. From it: e = -hypot(u2, v2),
d = -hypot(u1, v1) (the note's eq. 3 constants), the balanced pose (g(1) = 0 with the waist at
its posture: ``posture_offset``), the static waist torque there (``waist_gravity_ff``), and
Kg1, Kg2 of eq. 4 as ``identify`` fits them (the acrobot's g = -g(1) over the FIT box;
``Kg1_multibody``, ``Kg2_multibody``: the fitted sinusoids themselves over the same box).

**2. Waist moves with the ankle free** (Figs 6-7). From the measured balanced pose, the ankle
released (zero torque), a square-wave waist torque (the first segment half as long). First the
note's fast moves (FAST_MOVES: 0.8 x the effort reversing every 0.1 s, open loop, started half a
swing to the side so that the waist swings about its posture), then two slow ones of
``move_amplitude`` reversing every ``move_half_period`` s (both signs) on top of a stabilising
LQR built from the measured gravity and the fast moves' inertia (an open-loop run that long
falls: the upright is unstable; an LQR of the URDF's inertia chatters at the torque limit on a
robot whose inertia differs). The waist torque, the lean and the waist angle obey the acrobot's
equations of motion, written in momentum form so that no acceleration is differentiated (M
depends on q2 only, and the ankle's torque is exactly zero):

    d/dt (M11 q1d + M12 q2d) = -g(1),
    d/dt (M12 q1d + b q2d) = tau2 - g(2) - c sin q2 (q1d^2 + q1d q2d),

with M11 = a + b + 2c cos q2, M12 = b + c cos q2. With the gravity of step 1 and c = -e L1 / g,
both are linear in (a, b): one least-squares fit of their increments over ``MOMENTUM_LAG``, over
the slow moves (the fast ones' fit is reported as ``M12_M11_fast``). Then M12/M11 at upright
and the waist's authority b4 = Kg2 - Kg1 M12/M11 (eq. 15). Why these experiments: with the
ankle held the waist cannot move fast enough to show its inertia (the ankle torque M12 q2dd
must stay within what the foot's centre of pressure carries, about m g x 0.05 m: waist
accelerations of ~1 rad/s^2, and the foot rocks even so), while the free ankle carries no
torque at all; and at the note's 0.1 s the compliant posture servos of link 1 (the stance hip
roll most) answer, so the fast moves read a coupling stronger than the rigid robot's, which the
slow moves do not (scripts/calibration_study.py measures both against the truth).

**Identifiable.** The statics give d, e, the balanced pose and the waist feed-forward; the
dynamics give a and b; c is not independent once L1 is known (c = m2 L1 Lc2 = -e L1 / g; a free
fit of c from the moves is ill-conditioned: its regressors are nearly a combination of those of
a and b, the lean following the waist as q1d ~ -(M12/M11) q2d). L1 is kinematics (the joint positions), taken from the URDF. The seven mass
properties are not identifiable from these experiments: a..e fix m2 Lc2, Ic2 + m2 Lc2^2,
m1 Lc1 + m2 L1 and Ic1 + m1 Lc1^2 + m2 L1^2, not how the mass splits between the links.
**Gauge** (what the params file holds): L1 and m2 of the URDF, Lc2 = -e / (m2 g),
Ic2 = b - m2 Lc2^2, and for link 1 the URDF's shape rho = Ic1 / (m1 Lc1^2) with
m1 Lc1 = -d/g - m2 L1 and (1 + rho) m1 Lc1^2 = a - m2 L1^2. These reproduce a..e exactly (and
so everything the controllers use); m1, Lc1, Lc2, Ic1, Ic2 individually are not measurements.
When no such set exists (b < m2 Lc2^2, a <= m2 L1^2, link 1's centre of mass at or below the
ankle) :class:`CalibrationError` says which.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..errors import InputError
from ..identification.reduce import FIT_Q1, FIT_Q2, GRAVITY, WAIST_JOINT, Identification
from ..model.kernels import N_CMD, guard_command, plant_vector
from ..model.params import AcrobotParams, ParameterError, RobotTerms

__all__ = ["Calibration", "CalibrationError", "Estimate", "calibrate", "simulated_identification",
           "params_in_gauge", "TORQUE_NOISE"]

#: default std of the torque sensing [N m per sample]
TORQUE_NOISE = 1.0
#: the measuring servos (the 3D loop's settling lock) [N m/rad, N m s/rad]
HOLD_KP, HOLD_KV = 2.0e4, 1.0e3
#: a held pose is at rest when the means of its lean and waist angle over the last REST_BLOCKS
#: blocks of REST_BLOCK s agree within REST_ANGLE (1.25e-5 rad: 0.25 N m of the measuring servo;
#: the foot contact keeps a micro-vibration of ~1e-3 rad/s, so the speeds never all vanish) [rad, s]
REST_ANGLE, REST_BLOCK, REST_BLOCKS = 1.25e-5, 0.25, 3
#: a held pose whose stance foot rolls more than this is on its edge, not flat [rad]
FOOT_ROLL_TOL = 2e-3
#: the window over which momentum increments are fitted [s]
MOMENTUM_LAG = 0.05
#: the waist moves stop (and the calibration fails) at this lean [rad] or this close to a waist stop [rad]
MOVE_LEAN_BOUND, MOVE_WAIST_MARGIN = 0.2, 0.03
SETTLE = 0.3  # s, the ankle locked before the release, as the 3D loop settles
#: the note's fast moves (Figs 6-7): 0.8 x the waist effort reversing every 0.1 s, 8 reversals,
#: the waist held by this weak spring [N m/rad] (atlas.experiments.fast_moves)
FAST_MOVES = {"amplitude_fraction": 0.8, "half_period": 0.1, "reversals": 8}
FAST_HOLD_KP = 300.0


class CalibrationError(InputError):
    """A calibration setting out of range, or a robot the routine cannot calibrate."""


@dataclass(frozen=True)
class Estimate:
    """A fitted value, its standard deviation (from the fit's residuals; model errors of the
    acrobot itself are not in it) and the URDF identification's value (nan if it has none)."""

    value: float
    std: float
    urdf: float

    def to_json(self) -> dict:
        return {"value": self.value, "std": self.std, "urdf": self.urdf}


@dataclass
class Calibration:
    """What :func:`calibrate` measured and fitted.

    params: the AcrobotParams to write (robot="atlas"; the gauge of the module docstring);
    terms: the RobotTerms to write (the URDF's stance, posture, waist limits and IMU reference
    with the fitted posture_offset and waist_gravity_ff); identification: the URDF's
    Identification with the fitted values in place (what the params file's [identification]
    holds); estimates: name -> :class:`Estimate`; residuals: rms of each fit; poses: the static
    poses (measured and fitted joint torques); moves: the slow waist moves' records (t, q1, q2,
    rates, tau2, and both sides of the fitted momentum equations); settings; cpu_time [s]."""

    params: AcrobotParams
    terms: RobotTerms
    identification: Identification
    estimates: dict
    residuals: dict
    poses: dict
    moves: list
    settings: dict
    rejected: dict = field(default_factory=dict)
    cpu_time: float = math.nan
    #: the static fit's (u1, v1, u2, v2) of the gravity form in the module docstring (q1 from the
    #: URDF's balanced pose)
    gravity: tuple = ()

    IDENTIFIABLE: ClassVar[tuple] = ("d", "e", "posture_offset", "waist_gravity_ff", "Kg1", "Kg2", "a", "b",
                                     "M12_M11", "b4")
    GAUGE: ClassVar[str] = ("L1 and m2 from the URDF; Lc2 = -e/(m2 g), Ic2 = b - m2 Lc2^2; link 1 keeps the URDF's "
             "Ic1/(m1 Lc1^2) with m1 Lc1 = -d/g - m2 L1; c = -e L1/g")

    def value(self, name: str) -> float:
        return self.estimates[name].value

    def to_dict(self) -> dict:
        """The params file's [identification] entries (the identification's, then the fitted
        values, their std and the URDF's under ``calibration``)."""
        flat = {"source": "atlas-balance calibrate", "poses": int(len(self.poses["q1"])),
                "torque_noise": self.settings["torque_noise"], "seed": self.settings["seed"],
                "gauge": self.GAUGE}
        for k, est in self.estimates.items():
            flat[k] = est.value
            flat[f"{k}_std"] = est.std
            flat[f"{k}_urdf"] = est.urdf
        return {**self.identification.to_dict(), "calibration": flat}

    def params_file_text(self, fmt: str = ".toml") -> str:
        """The params file (``identify --out``'s format): :func:`load_params` and
        :func:`load_robot_terms` read it, and so every ``--params``."""
        from ..identification.params_file import params_file_text

        return params_file_text(self, fmt)

    def write(self, path) -> None:
        """Write the params file (.toml or .json by the suffix) atomically."""
        from pathlib import Path

        from ..output import atomic_path

        suffix = Path(path).suffix.lower()
        if suffix not in (".toml", ".json"):
            raise CalibrationError(f"params file {str(path)!r} must end in .toml or .json")
        with atomic_path(path) as tmp:
            tmp.write_text(self.params_file_text(suffix))

    def to_json(self) -> dict:
        return {
            "params": self.params.to_dict(),
            "terms": self.terms.to_dict(),
            "estimates": {k: v.to_json() for k, v in self.estimates.items()},
            "residuals": dict(self.residuals),
            "rejected": dict(self.rejected),
            "poses": {k: list(map(float, v)) for k, v in self.poses.items()},
            "moves": [{k: v for k, v in m.items() if not isinstance(v, np.ndarray)} for m in self.moves],
            "settings": dict(self.settings),
            "identifiable": list(self.IDENTIFIABLE),
            "not_identifiable": "the split of the mass properties between the links (m1 vs m2, Lc vs Ic): "
                                "only a..e are; L1 is taken from the URDF's kinematics",
            "gauge": self.GAUGE,
            "cpu_time": self.cpu_time,
        }


# ----------------------------------------------------------------------------- gauge


def params_in_gauge(a: float, b: float, d: float, e: float, urdf: AcrobotParams) -> AcrobotParams:
    """The seven parameters (robot="atlas") with constants (a, b, -e L1/g, d, e) in the gauge of
    the module docstring: L1, m2 and link 1's Ic1/(m1 Lc1^2) from ``urdf``. CalibrationError
    when no physical set has these constants."""
    g, L1, m2 = urdf.g, urdf.L1, urdf.m2
    vals = {"a": a, "b": b, "d": d, "e": e}
    bad = [k for k, v in vals.items() if not math.isfinite(v)]
    if bad:
        raise CalibrationError(f"the fit gave non-finite {', '.join(bad)}: the measurements cannot calibrate this robot")
    if not (d < 0 and e < 0):
        raise CalibrationError(f"the measured gravity constants d={d:.4g}, e={e:.4g} N m are not those of an upright "
                               "robot (both must be < 0)")
    Lc2 = -e / (m2 * g)
    Ic2 = b - m2 * Lc2**2
    if Ic2 < 0:
        raise CalibrationError(f"the measured waist inertia b={b:.4g} kg m^2 is below m2 Lc2^2 = {m2 * Lc2**2:.4g} "
                               f"(the measured e with the URDF's m2 = {m2:.4g} kg): no upper body has both")
    s1 = -d / g - m2 * L1  # m1 Lc1
    a1 = a - m2 * L1**2  # Ic1 + m1 Lc1^2
    if not s1 > 0:
        raise CalibrationError(f"the measured d={d:.4g} N m puts link 1's centre of mass at or below the ankle "
                               f"(m1 Lc1 = -d/g - m2 L1 = {s1:.4g} kg m)")
    if not a1 > 0:
        raise CalibrationError(f"the measured a={a:.4g} kg m^2 is not above m2 L1^2 = {m2 * L1**2:.4g}: link 1 "
                               "would have no inertia about the ankle")
    rho = urdf.Ic1 / (urdf.m1 * urdf.Lc1**2) if urdf.m1 * urdf.Lc1**2 > 0 else 0.0
    Lc1 = a1 / ((1.0 + rho) * s1)
    m1 = s1 / Lc1
    try:
        return AcrobotParams(m1=m1, m2=m2, L1=L1, Lc1=Lc1, Lc2=Lc2, Ic1=rho * m1 * Lc1**2, Ic2=Ic2, g=g,
                             robot="atlas")
    except ParameterError as exc:
        raise CalibrationError(f"the fitted constants make no acrobot: {exc}") from None


# ----------------------------------------------------------------------------- the truth


def simulated_identification(ab) -> Identification:
    """The identification reduction applied to the simulated robot's mass properties as MuJoCo
    has them now (inside perturb_upper_body: the perturbed ones), at the URDF's posture: the
    ground truth a calibration is compared with. It reads masses, centres of mass and
    inertias only, never a simulated motion or torque."""
    from ..identification.reduce import Bodies, PlanarRobot, bodies_from_mujoco, identify_planar
    from .model import import_mujoco, place
    from .robustness import upper_body

    mujoco = import_mujoco()
    am, m = ab.am, ab.am.model
    d = am.new_data()
    place(am, d, ab.ankle_post, ab.waist_post)
    mujoco.mj_forward(m, d)
    foot = am.ids["foot"]
    bodies, ids = bodies_from_mujoco(m, d, exclude=(foot,))
    R, p = d.xmat[foot].reshape(3, 3), d.xpos[foot].copy()
    frame = Bodies(bodies.mass, (bodies.com - p) @ R, np.einsum("ji,njk,kl->nil", R, bodies.inertia, R),
                   bodies.names)
    upper = set(upper_body(ab))
    is2 = np.array([i in upper for i in ids])
    waist = R.T @ (d.xanchor[am.ids["waist_jnt"]] - p)
    pr = PlanarRobot(frame.subset(~is2), frame.subset(is2), np.zeros(2), waist[1:].copy(),
                     ab.ident.planar.axis_angle, ab.ident.foot_y, ab.ident.planar.foot_bottom_z)
    return identify_planar(pr, ab.ident.stance, ab.ident.posture, ab.ident.waist_limits, ab.ident.params.g)


# ----------------------------------------------------------------------------- step 1: statics


def _gravity_basis(q1, q2):
    """Regressors of (g(1), g(2)) in (u1, v1, u2, v2): rows [ankle; waist]."""
    q1, q2 = np.asarray(q1, float), np.asarray(q2, float)
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
    z = np.zeros_like(q1)
    return np.stack([-s1, -c1, -s12, -c12], -1), np.stack([z, z, -s12, -c12], -1)


def _gravity(x, q1, q2):
    A1, A2 = _gravity_basis(q1, q2)
    return A1 @ x, A2 @ x


def _hold_poses(ab, grid, support_fraction, hold, settle_max, noise, rng, progress):
    """Measured (q1, q2, tau1, tau2) averages of the held poses, and the rejected ones."""
    from .model import import_mujoco, place

    mujoco = import_mujoco()
    am, m, ids, ident = ab.am, ab.am.model, ab.am.ids, ab.ident
    wa, aa, foot = ids["waist_act"], ids["ankle_act"], ids["foot"]
    th0 = ident.posture_offset
    dt = m.opt.timestep
    n_hold, n_block, n_max = int(round(hold / dt)), int(round(REST_BLOCK / dt)), int(round(settle_max / dt))
    limit = (0.99 * m.actuator_forcerange[aa, 1], 0.99 * m.actuator_forcerange[wa, 1])
    half = support_fraction * min(abs(ident.foot_y[0]), abs(ident.foot_y[1]))
    targets = [(q1, q2) for q1 in np.linspace(*FIT_Q1, grid[0]) for q2 in np.linspace(*FIT_Q2, grid[1])
               if abs(float(ident.planar.com_y(th0 + q1, q2))) <= half]
    saved = (m.actuator_gainprm[aa].copy(), m.actuator_biasprm[aa].copy(), m.actuator_biasprm[wa].copy())
    rows, rejected = [], {"not_at_rest": 0, "foot_not_flat": 0, "servo_saturated": 0}

    def sample():
        """(q1 from the URDF's balanced pose, q2, tau1, tau2 as the torque sensing reads them):
        tau1 = tau_akx (q1 turns as akx), tau2 = -tau_bkx (q2 = -bkx)."""
        q = ab.measure(d)
        return (q[0] + ab.theta0 - th0, q[1], float(d.actuator_force[aa]) + noise * rng.standard_normal(),
                -float(d.actuator_force[wa]) + noise * rng.standard_normal())

    try:
        m.actuator_gainprm[aa, 0] = HOLD_KP
        m.actuator_biasprm[aa, 1:3] = (-HOLD_KP, -HOLD_KV)
        m.actuator_biasprm[wa, 1:3] = (-HOLD_KP, -HOLD_KV)
        for i, (q1, q2) in enumerate(targets):
            d = am.new_data()
            ankle, waist = ab.ankle_post + th0 + q1, ab.waist_post - q2
            place(am, d, ankle, waist)
            d.ctrl[aa], d.ctrl[wa] = ankle, HOLD_KP * waist
            blocks, k, at_rest = [], 0, False
            while k < n_max and not at_rest:
                acc = np.empty((n_block, 2))
                for j in range(n_block):
                    mujoco.mj_step(m, d)
                    acc[j] = ab.measure(d)[:2]
                k += n_block
                blocks.append(acc.mean(0))
                recent = np.array(blocks[-REST_BLOCKS:])
                at_rest = len(blocks) >= REST_BLOCKS and float(np.ptp(recent, axis=0).max()) < REST_ANGLE
            if not at_rest:
                rejected["not_at_rest"] += 1
                continue
            acc = np.empty((n_hold, 4))
            roll = force = 0.0
            for j in range(n_hold):
                mujoco.mj_step(m, d)
                acc[j] = sample()
                r = d.xmat[foot]
                roll = max(roll, abs(math.atan2(float(r[7]), float(r[8]))))
                force = max(force, abs(float(d.actuator_force[aa])) / limit[0],
                            abs(float(d.actuator_force[wa])) / limit[1])
            if roll > FOOT_ROLL_TOL:
                rejected["foot_not_flat"] += 1
            elif force >= 1.0:
                rejected["servo_saturated"] += 1
            else:
                rows.append(acc.mean(0))
            if progress is not None:
                progress(f"static pose {i + 1}/{len(targets)} (q1 {q1:+.3f}, q2 {q2:+.3f} rad)")
    finally:
        m.actuator_gainprm[aa], m.actuator_biasprm[aa], m.actuator_biasprm[wa] = saved
    return np.array(rows).reshape(-1, 4), rejected, len(targets)


def _fit_statics(rows):
    """(x, covariance, rms residual of each channel) of the joint fit of g(1), g(2)."""
    q1, q2, tau1, tau2 = rows.T
    A1, A2 = _gravity_basis(q1, q2)
    A = np.concatenate([A1, A2])
    y = np.concatenate([tau1, tau2])
    x, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ x
    dof = max(len(y) - 4, 1)
    cov = float(res @ res) / dof * np.linalg.inv(A.T @ A)
    n = len(q1)
    return x, cov, float(np.sqrt(np.mean(res[:n] ** 2))), float(np.sqrt(np.mean(res[n:] ** 2)))


def _kg_basis():
    """The acrobot fit of identify (model.gravity.fit_gravity_model over the FIT box, n = 121)
    as a linear map: g(1) = d sin q1 + e sin(q1 + q2) is linear in (d, e), so Kg = kd d + ke e."""
    Q1, Q2 = np.meshgrid(np.linspace(*FIT_Q1, 121), np.linspace(*FIT_Q2, 121), indexing="ij")
    A = np.stack([Q1.ravel(), Q2.ravel()], 1)
    kd, *_ = np.linalg.lstsq(A, -np.sin(Q1).ravel(), rcond=None)
    ke, *_ = np.linalg.lstsq(A, -np.sin(Q1 + Q2).ravel(), rcond=None)
    return kd, ke


def _statics_derived(x, th0_urdf, kd, ke):
    """Everything the static fit gives, from x = (u1, v1, u2, v2)."""
    u1, v1, u2, v2 = x
    d, e = -math.hypot(u1, v1), -math.hypot(u2, v2)
    q_star = -math.atan2(v1 + v2, u1 + u2)  # g(1)(q*, 0) = 0 near upright
    ff = -(u2 * math.sin(q_star) + v2 * math.cos(q_star))
    n = 41
    Q1, Q2 = np.meshgrid(np.linspace(*FIT_Q1, n), np.linspace(*FIT_Q2, n), indexing="ij")
    G = -_gravity(x, q_star + Q1.ravel(), Q2.ravel())[0]  # g = -g(1)
    (m1_, m2_), *_ = np.linalg.lstsq(np.stack([Q1.ravel(), Q2.ravel()], 1), G, rcond=None)
    return {"d": d, "e": e, "posture_offset": th0_urdf + q_star, "waist_gravity_ff": ff,
            "Kg1": float(kd[0] * d + ke[0] * e), "Kg2": float(kd[1] * d + ke[1] * e),
            "Kg1_multibody": float(m1_), "Kg2_multibody": float(m2_), "q_star": q_star}


# ----------------------------------------------------------------------------- step 2: waist moves


def _effective_waist_inertia(p: AcrobotParams) -> float:
    """det M / M11 at upright [kg m^2]: the waist's inertia with the ankle free."""
    m11, m12 = p.a + p.b + 2 * p.c, p.b + p.c
    return p.b - m12 * m12 / m11


def _balanced_at(x, q2, th0_urdf):
    """(lean, q2, waist torque) of the fitted gravity's balanced pose with the waist at ``q2``:
    g(1)(q1, q2) = 0 solved in closed form."""
    u1, v1, u2, v2 = x
    s, c = math.sin(q2), math.cos(q2)
    q1 = -math.atan2(v1 + u2 * s + v2 * c, u1 + u2 * c - v2 * s)
    return th0_urdf + q1, q2, float(_gravity(x, q1, q2)[1])


def _cumulative(f, dt):
    return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1])) * dt])


def _waist_move(ab, stabiliser, plant, theta0, ff, amplitude, half_period, reversals, sign, noise, rng,
                start=None):
    """One free-ankle square-wave run from ``start`` = (lean, waist q2, its static feed-forward)
    (default: the balanced pose ``theta0`` with the waist at its posture and ``ff``; the ankle
    locked for SETTLE s, then released), the excitation added to ``stabiliser``'s command (None:
    the note's open loop, the waist held at its start by the weak spring FAST_HOLD_KP): rows (t,
    q1 from the URDF's balanced pose, q2, q1_dot, q2_dot, tau2 as measured). CalibrationError if
    the robot does not stay upright within the waist range."""
    from .model import import_mujoco, place

    mujoco = import_mujoco()
    am, m, ids = ab.am, ab.am.model, ab.am.ids
    wa, aa = ids["waist_act"], ids["ankle_act"]
    d = am.new_data()
    theta_s, q2_s, ff_s = (theta0, 0.0, ff) if start is None else start
    ankle0 = ab.ankle_post + theta_s
    place(am, d, ankle0, ab.waist_post - q2_s)
    saved = (m.actuator_gainprm[aa].copy(), m.actuator_biasprm[aa].copy(), m.actuator_biasprm[wa].copy())
    lo, hi = am.waist_range
    q2_lo, q2_hi = ab.waist_post - hi + MOVE_WAIST_MARGIN, ab.waist_post - lo - MOVE_WAIST_MARGIN
    dt = m.opt.timestep
    n = int(round(half_period * reversals / dt))
    rec = np.empty((n + 1, 6))
    cmd, last = np.zeros(N_CMD), np.zeros(N_CMD)
    try:
        m.actuator_biasprm[wa, 1:3] = (-HOLD_KP, -HOLD_KV)
        d.ctrl[wa] = HOLD_KP * (ab.waist_post - q2_s) - ff_s
        m.actuator_gainprm[aa, 0] = HOLD_KP
        m.actuator_biasprm[aa, 1:3] = (-HOLD_KP, -HOLD_KV)
        d.ctrl[aa] = ankle0
        for _ in range(int(round(SETTLE / dt))):
            mujoco.mj_step(m, d)
        m.actuator_gainprm[aa, 0] = 0.0  # the ankle released: no torque from here on
        m.actuator_biasprm[aa, :] = 0.0
        d.ctrl[aa] = 0.0
        mujoco.mj_step1(m, d)
        for k in range(n + 1):
            t = k * dt
            q1u, q2, q1d, q2d = ab.measure(d)
            theta = q1u + ab.theta0
            q1 = theta - theta0  # the stabiliser's lean: from the measured balanced pose
            if abs(q1) > MOVE_LEAN_BOUND or not (q2_lo < q2 < q2_hi):
                raise CalibrationError(
                    f"the waist moves did not stay upright (lean {q1:+.3f} rad, waist {q2:+.3f} rad at t = {t:.2f} s): "
                    "this robot is too far from its URDF to be stabilised while it is measured")
            if stabiliser is None:  # the note's open-loop experiment: a weak hold of the waist only
                tau_ff, q2r, q2dr, kp, kv = FAST_HOLD_KP * (q2_s - q2) + ff_s - ff, 0.0, 0.0, 0.0, 0.0
            else:
                if k == 0:
                    stabiliser.reset(0.0, (q1, q2), (q1d, q2d), dt)
                stabiliser(t, (q1, q2), (q1d, q2d)).to_vector(cmd)
                guard_command(plant, cmd, last)
                tau_ff, q2r, q2dr, kp, kv = cmd[:5].tolist()
            j = math.floor(t / half_period + 0.5 + 1e-9)  # the first segment half as long
            excitation = sign * amplitude * (1.0 if j % 2 == 0 else -1.0)
            m.actuator_biasprm[wa, 1] = -kp
            m.actuator_biasprm[wa, 2] = -kv
            d.ctrl[wa] = -(tau_ff + ff + excitation) + kp * (ab.waist_post - q2r) - kv * q2dr
            mujoco.mj_step2(m, d)
            rec[k] = (t, theta - ab.ident.posture_offset, q2, q1d, q2d,
                      -float(d.actuator_force[wa]) + noise * rng.standard_normal())
            mujoco.mj_step1(m, d)
    finally:
        m.actuator_gainprm[aa], m.actuator_biasprm[aa], m.actuator_biasprm[wa] = saved
    return rec


def _momentum_rows(rec, x, c, lag_steps, free_c=False):
    """Regressors and targets of the momentum equations' increments (module docstring), in
    (a, b) with c fixed, or in (a, b, c)."""
    t, q1, q2, q1d, q2d, tau2 = rec.T
    dt = float(t[1] - t[0])
    g1, g2 = _gravity(x, q1, q2)
    cq, sq = np.cos(q2), np.sin(q2)
    cor = sq * (q1d**2 + q1d * q2d)
    Y1 = -_cumulative(g1, dt)
    Y2 = _cumulative(tau2 - g2, dt)
    X1 = [q1d, q1d + q2d]
    X2 = [np.zeros_like(q1d), q1d + q2d]
    c1 = 2.0 * cq * q1d + cq * q2d
    c2 = cq * q1d + _cumulative(cor, dt)
    if free_c:
        X1.append(c1)
        X2.append(c2)
    else:
        Y1 = Y1 - c * c1
        Y2 = Y2 - c * c2
    D = lambda v: v[lag_steps:] - v[:-lag_steps]  # noqa: E731
    A = np.concatenate([np.stack([D(v) for v in X1], 1), np.stack([D(v) for v in X2], 1)])
    y = np.concatenate([D(Y1), D(Y2)])
    return A, y, (X1, X2, Y1, Y2, c1, c2)


def _fit_inertia(records, x, c, lag_steps, free_c=False):
    """(theta, covariance, rms residual): least squares over every record's increments. The
    covariance counts one independent sample per ``lag_steps`` (the increments overlap)."""
    rows = [_momentum_rows(r, x, c, lag_steps, free_c)[:2] for r in records]
    A = np.concatenate([r[0] for r in rows])
    y = np.concatenate([r[1] for r in rows])
    theta, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ theta
    s2 = float(res @ res) / max(len(y) - A.shape[1], 1)
    cov = lag_steps * s2 * np.linalg.inv(A.T @ A)
    return theta, cov, float(np.sqrt(np.mean(res**2)))


# ----------------------------------------------------------------------------- the routine


def _check(name, v, lo, hi, integer=False):
    if integer:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
            raise CalibrationError(f"{name}={v!r} must be a whole number in [{lo}, {hi}]")
    elif isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and lo <= v <= hi):
        raise CalibrationError(f"{name}={v!r} must be a number in [{lo}, {hi}]")


def _block(*covs):
    n = sum(len(c) for c in covs)
    out, i = np.zeros((n, n)), 0
    for c in covs:
        out[i:i + len(c), i:i + len(c)] = c
        i += len(c)
    return out


def _propagate(f, z, cov, eps):
    """Standard deviations of f(z) (dict of floats) by central differences."""
    base = f(z)
    J = np.zeros((len(base), len(z)))
    keys = list(base)
    for i in range(len(z)):
        h = np.zeros(len(z))
        h[i] = eps[i]
        up, dn = f(z + h), f(z - h)
        J[:, i] = [(up[k] - dn[k]) / (2 * eps[i]) for k in keys]
    var = np.einsum("ij,jk,ik->i", J, cov, J)
    return base, {k: float(math.sqrt(max(v, 0.0))) for k, v in zip(keys, var)}


def calibrate(ab, torque_noise: float = TORQUE_NOISE, seed: int = 0, grid: tuple = (9, 9),
              support_fraction: float = 0.5, hold: float = 0.5, settle_max: float = 6.0,
              move_amplitude: float = 40.0, move_half_period: float = 0.5, move_reversals: int = 6,
              progress=None) -> Calibration:
    """Calibrate the simulated robot ``ab`` (its MuJoCo model as it is now) starting from its
    URDF identification (``ab.ident``; a params file ``ab`` was given does not enter): the static
    postures on a ``grid`` (n_q1, n_q2) over the FIT box, each at rest then averaged over
    ``hold`` s (at most ``settle_max`` s to come to rest), and two waist moves (module
    docstring). ``torque_noise`` [N m] is the std of the torque sensing's white noise per
    sample (numpy generator seeded with ``seed``). ``progress(text)`` after each pose and move.
    Returns a :class:`Calibration`; CalibrationError for a bad setting (before any work) or when
    the robot cannot be calibrated (too few poses at rest, the moves not upright, no physical
    parameters)."""
    from ..controllers import get as get_controller
    from ..model.limits import planning_limits
    from .sim import robot_terms

    _check("torque_noise", torque_noise, 0.0, 100.0)
    _check("seed", seed, 0, 2**63 - 1, integer=True)
    if not (isinstance(grid, (tuple, list)) and len(grid) == 2):
        raise CalibrationError(f"grid={grid!r} must be two whole numbers (poses along q1, along q2)")
    for i, n in enumerate(grid):
        _check(f"grid[{i}]", n, 2, 41, integer=True)
    _check("support_fraction", support_fraction, 0.05, 0.9)
    _check("hold", hold, 0.01, 10.0)
    _check("settle_max", settle_max, 0.1, 60.0)
    _check("move_amplitude", move_amplitude, 1.0, 0.9 * ab.am.waist_effort)
    _check("move_half_period", move_half_period, 0.05, 2.0)
    _check("move_reversals", move_reversals, 2, 40, integer=True)
    c0 = time.process_time()
    rng = np.random.default_rng(seed)
    ident = ab.ident
    urdf = ident.params
    g = urdf.g
    kd, ke = _kg_basis()

    # 1. static postures
    rows, rejected, n_targets = _hold_poses(ab, grid, support_fraction, hold, settle_max, torque_noise, rng, progress)
    if len(rows) < 6:
        raise CalibrationError(f"only {len(rows)} of {n_targets} static poses came to rest with the foot flat "
                               f"({rejected}): too few to fit the gravity load (a finer grid or a longer settle_max)")
    x, cov_x, rms1, rms2 = _fit_statics(rows)
    st = _statics_derived(x, ident.posture_offset, kd, ke)
    d, e = st["d"], st["e"]
    c = -e * urdf.L1 / g
    terms = dataclasses.replace(robot_terms(ident), posture_offset=st["posture_offset"],
                                waist_gravity_ff=st["waist_gravity_ff"])

    # 2a. the note's fast moves (open loop): a first estimate of the inertia, ~4 % off the rigid
    # robot's (the compliance of link 1 at their frequency), enough to stabilise the slow moves
    dt = ab.am.model.opt.timestep
    lag = max(1, int(round(MOMENTUM_LAG / dt)))
    fast = []
    amp_fast, half_fast = FAST_MOVES["amplitude_fraction"] * ab.am.waist_effort, FAST_MOVES["half_period"]
    # the square wave (first segment half as long) swings the waist from its start to one side by
    # tau T^2 / (2 b_eff): start half that on the other side, balanced there, so it swings about q2 = 0
    swing = amp_fast * half_fast**2 / (2.0 * _effective_waist_inertia(urdf))
    for sign in (1.0, -1.0):
        fast.append(_waist_move(ab, None, None, st["posture_offset"], st["waist_gravity_ff"], amp_fast, half_fast,
                                FAST_MOVES["reversals"], sign, torque_noise, rng,
                                start=_balanced_at(x, -sign * swing / 2.0, ident.posture_offset)))
    (a_fast, b_fast), cov_fast, _ = _fit_inertia(fast, x, c, lag)
    if progress is not None:
        progress(f"fast waist moves (the note's Figs 6-7): a {a_fast:.1f}, b {b_fast:.2f} kg m^2")

    # 2b. slow moves, stabilised by an LQR of the measured gravity and the fast moves' inertia
    interim = params_in_gauge(float(a_fast), float(b_fast), d, e, urdf)
    lqr = get_controller("lqr")
    limits = planning_limits(terms)
    plant = plant_vector(interim, tau_max=ab.am.waist_effort)
    records = []
    for k, sign in enumerate((1.0, -1.0)):
        stab = lqr.make(interim, limits=limits)
        records.append(_waist_move(ab, stab, plant, st["posture_offset"], st["waist_gravity_ff"], move_amplitude,
                                   move_half_period, move_reversals, sign, torque_noise, rng))
        if progress is not None:
            progress(f"waist move {k + 1}/2 ({move_half_period:g} s square wave of {sign * move_amplitude:+g} N m)")
    (a, b), cov_ab, rms_m = _fit_inertia(records, x, c, lag)
    params = params_in_gauge(float(a), float(b), d, e, urdf)

    # estimates with their std: z = (u1, v1, u2, v2, a, b), block-diagonal covariance
    def derived(z):
        s = _statics_derived(z[:4], ident.posture_offset, kd, ke)
        cc = -s["e"] * urdf.L1 / g
        aa, bb = z[4], z[5]
        m11, m12 = aa + bb + 2 * cc, bb + cc
        r = m12 / m11
        return {**{k: s[k] for k in ("Kg1", "Kg2", "Kg1_multibody", "Kg2_multibody", "posture_offset",
                                     "waist_gravity_ff", "d", "e")},
                "M12_M11": r, "b4": s["Kg2"] - s["Kg1"] * r, "a": aa, "b": bb, "c": cc, "M11": m11}

    z = np.concatenate([x, [a, b]])
    cov = _block(cov_x, cov_ab)
    eps = np.concatenate([np.full(4, 1e-4 * np.abs(x).max()), [1e-4 * abs(a), 1e-4 * abs(b)]])
    values, stds = _propagate(derived, z, cov, eps)
    ur = {"Kg1": ident.Kg1, "Kg2": ident.Kg2, "Kg1_multibody": ident.Kg1_exact, "Kg2_multibody": ident.Kg2_exact,
          "posture_offset": ident.posture_offset, "waist_gravity_ff": ident.waist_gravity_ff, "d": urdf.d,
          "e": urdf.e, "M12_M11": ident.M12_M11, "b4": ident.Kg2 - ident.Kg1 * ident.M12_M11, "a": urdf.a,
          "b": urdf.b, "c": urdf.c, "M11": urdf.a + urdf.b + 2 * urdf.c}
    estimates = {k: Estimate(float(values[k]), stds[k], float(ur[k])) for k in values}
    fast_values, fast_stds = _propagate(derived, np.concatenate([x, [a_fast, b_fast]]),
                                        _block(cov_x, cov_fast), eps)
    estimates["M12_M11_fast"] = Estimate(float(fast_values["M12_M11"]), fast_stds["M12_M11"], float(ur["M12_M11"]))

    calibrated = dataclasses.replace(
        ident, params=params, M12_M11=values["M12_M11"], M12_M11_exact=values["M12_M11"], Kg1=values["Kg1"],
        Kg2=values["Kg2"], Kg1_exact=values["Kg1_multibody"], Kg2_exact=values["Kg2_multibody"],
        posture_offset=values["posture_offset"], waist_gravity_ff=values["waist_gravity_ff"])
    fit1, fit2 = _gravity(x, rows[:, 0], rows[:, 1])
    poses = {"q1": rows[:, 0], "q2": rows[:, 1], "tau1": rows[:, 2], "tau2": rows[:, 3],
             "tau1_fit": fit1, "tau2_fit": fit2}
    moves = []
    for sign, rec in zip((1.0, -1.0), records):
        _, _, (X1, X2, Y1, Y2, c1, c2) = _momentum_rows(rec, x, c, lag)
        moves.append({"sign": sign, "t": rec[:, 0], "q1": rec[:, 1], "q2": rec[:, 2], "q1_dot": rec[:, 3],
                      "q2_dot": rec[:, 4], "tau2": rec[:, 5],
                      "p1_impulse": Y1 + c * c1, "p1_fit": a * X1[0] + b * X1[1] + c * c1,
                      "p2_impulse": Y2 + c * c2, "p2_fit": b * X2[1] + c * c2,
                      "max_abs_q1": float(np.abs(rec[:, 1] - st["q_star"]).max()),
                      "max_abs_q2": float(np.abs(rec[:, 2]).max())})
    settings = {"torque_noise": float(torque_noise), "seed": int(seed), "grid": list(grid),
                "support_fraction": support_fraction, "hold": hold, "settle_max": settle_max,
                "move_amplitude": move_amplitude, "move_half_period": move_half_period,
                "move_reversals": move_reversals, "momentum_lag": lag * dt, "lean": "talus roll",
                "fast_moves": dict(FAST_MOVES, hold_kp=FAST_HOLD_KP),
                "stabiliser": "lqr of the measured gravity and the fast moves' inertia"}
    residuals = {"static_ankle_rms": rms1, "static_waist_rms": rms2, "moves_momentum_rms": rms_m,
                 "poses": int(len(rows)), "poses_tried": int(n_targets)}
    return Calibration(params=params, terms=robot_terms(calibrated), identification=calibrated,
                       estimates=estimates, residuals=residuals, poses=poses, moves=moves, settings=settings,
                       rejected=rejected, cpu_time=time.process_time() - c0, gravity=tuple(float(v) for v in x))
