"""Sliding-mode balance controller (note eqs. 19-26) with torque output (eq. 8) or through the
joint PD position/velocity interface (eqs. 27-28)."""

from __future__ import annotations

import contextlib
import contextvars
import math
from dataclasses import dataclass

from numba import njit

from ..model.kernels import inertia_terms
from . import kernels as K
from .base import KernelController, _positive, gain, no_reset


#: scaling of the defaults with the robot (see SlidingModeGains.for_model)
SIGMA_LIN_PER_M11 = 3.75  # (N m/s) per (kg m^2): 10 for the note's example (M11 = 8/3)
KP_PER_B = 6000.0  # (N m/rad) per (kg m^2): 2000 for the example (b = 1/3), 77.5 rad/s
KV_PER_B = 180.0  # (N m s/rad) per (kg m^2): 60 for the example, damping ratio 1.16


@dataclass(frozen=True)
class SlidingModeGains:
    """Gains of eqs. 19-28 (defaults chosen in docs/gains.md).

    lam:       1/s, pole of the sliding surface (s + lam)^3 D = 0 (eq. 22).
    uhat:      rad/s^2, switching gain on the commanded waist acceleration (eq. 24).
    sigma_lin: sigma units (N m s^-1 scale), boundary-layer width of sat(sigma/sigma_lin) (eq. 26).
    use_sgn:   True for the discontinuous sgn() law of eq. 24 instead of sat().
    u_max:     rad/s^2, saturation of the commanded acceleration (inf: none).
    v_max:     rad/s, saturation of the commanded velocity, PD interface only (inf: none).
    kp:        N m/rad, PD servo stiffness (PD interface only).
    kv:        N m s/rad, PD servo damping (PD interface only).
    """

    lam: float = gain(4.0, "1/s", "pole lambda of the sliding surface (s + lambda)^3 D = 0 (eq. 22)")
    uhat: float = gain(100.0, "rad/s^2", "switching gain u_hat on the commanded waist acceleration (eq. 24)")
    sigma_lin: float = gain(10.0, "N m/s", "boundary-layer width sigma_lin of sat(sigma/sigma_lin) (eq. 26)")
    use_sgn: bool = gain(False, "-", "use sgn() of eq. 24 instead of sat()", flag="--sgn")
    u_max: float = gain(math.inf, "rad/s^2", "saturation of the commanded acceleration")
    v_max: float = gain(math.inf, "rad/s", "saturation of the commanded velocity (PD interface)")
    kp: float = gain(2000.0, "N m/rad", "PD servo stiffness (PD interface)")
    kv: float = gain(60.0, "N m s/rad", "PD servo damping (PD interface)")

    @classmethod
    def for_model(cls, params, **overrides) -> "SlidingModeGains":
        """Defaults scaled to the robot (docs/gains.md): lam and uhat are rates and an
        acceleration and stay; sigma_lin has the units of sigma (an inertia times rad/s^3) and
        scales with M11 at upright (sigma_lin = 3.75 M11); the servo keeps its bandwidth
        77.5 rad/s and damping 1.16 on the link-2 inertia b (kp = 6000 b, kv = 180 b).
        For the note's example these are exactly the class defaults."""
        return cls(**{**model_defaults(params), **overrides})

    def __post_init__(self):
        _positive("lam", self.lam)
        _positive("uhat", self.uhat, allow_zero=True)
        _positive("sigma_lin", self.sigma_lin)
        _positive("u_max", self.u_max, allow_inf=True)
        _positive("v_max", self.v_max, allow_inf=True)
        _positive("kp", self.kp, allow_zero=True)
        _positive("kv", self.kv, allow_zero=True)


#: servo bandwidth of the identified whole robot (docs/gains.md, "Atlas")
ATLAS_SERVO_BANDWIDTH = 35.0  # rad/s
ATLAS_SIGMA_LIN_PER_M11 = 10.0


def effective_waist_inertia(p) -> float:
    """b_eff = det M(0) / M11(0): the waist inertia felt with the ankle free [kg m^2]."""
    m11, _, det = inertia_terms(p.a, p.b, p.c, 1.0)
    return det / m11


def model_defaults(params, servo: bool = True) -> dict:
    """The defaults of a rigid two-link model (the note's example and any acrobot given by its
    mass properties): lam = 4 1/s and u_hat = 100 rad/s^2 stay (a rate and an acceleration);
    sigma_lin has the units of sigma (an inertia times rad/s^3) and scales with M11 at upright,
    sigma_lin = 3.75 M11; the servo keeps bandwidth 77.5 rad/s and damping 1.16 on the link-2
    inertia b (kp = 6000 b, kv = 180 b). For the note's example: the class defaults."""
    m11 = inertia_terms(params.a, params.b, params.c, 1.0)[0]
    g = {"lam": 4.0, "uhat": 100.0, "sigma_lin": SIGMA_LIN_PER_M11 * m11}
    if servo:
        g.update(kp=KP_PER_B * params.b, kv=KV_PER_B * params.b)
    return g


def atlas_defaults(params, servo: bool = True) -> dict:
    """The defaults of a model identified from a whole robot (``robot = "atlas"``, written by
    ``identify``; docs/gains.md, "Atlas"): sigma_lin = 10 M11, a smaller slope u_hat/sigma_lin
    that the 3D robot's fast unmodelled waist dynamics (flexing servos, foot contact) tolerate,
    and a critically damped servo of bandwidth 35 rad/s on b_eff (kp = b_eff w^2,
    kv = 2 b_eff w). On the Atlas v5 acrobot with its URDF limits sliding-pd recovers
    0.0162 rad with these and 0.0122 rad with :func:`model_defaults`."""
    m11 = inertia_terms(params.a, params.b, params.c, 1.0)[0]
    g = {"lam": 4.0, "uhat": 100.0, "sigma_lin": ATLAS_SIGMA_LIN_PER_M11 * m11}
    if servo:
        be = effective_waist_inertia(params)
        g.update(kp=be * ATLAS_SERVO_BANDWIDTH**2, kv=2.0 * be * ATLAS_SERVO_BANDWIDTH)
    return g


#: the b4 = 0 guard of the law: |b4| is floored at this fraction of |b4(0)| (docs/conventions.md).
#: The note's example passes within 1.6 % of b4(0) (demo, fitted gravity model): untouched.
B4_GUARD = 0.005

class GainScaleWarning(UserWarning):
    """Explicit gains far from this robot's defaults: probably tuned for another robot."""


FAR_OFF = 30.0  # a gain more than this factor from the robot's default is reported

_GENERATED = contextvars.ContextVar("atlas_balance_generated_gains", default=False)


@contextlib.contextmanager
def generated_gains():
    """Within this context, gains far from the defaults are not reported: for the gains an
    analysis generates itself (a tuning search's candidates, a servo-bandwidth sweep), which
    are far off on purpose. Gains a user gives are reported everywhere else."""
    token = _GENERATED.set(True)
    try:
        yield
    finally:
        _GENERATED.reset(token)


def warn_if_far_off(params, gains, servo: bool) -> None:
    """Warn when sigma_lin (or, through the PD servo, kp or kv) is more than FAR_OFF times from
    the robot's default (docs/gains.md): the 1 kg example's gains on a 170 kg robot fall over.
    Silent inside :func:`generated_gains`."""
    if _GENERATED.get():
        return
    rule = atlas_defaults if getattr(params, "robot", "acrobot") == "atlas" else model_defaults
    ref = rule(params, servo)
    far = []
    for k in ("sigma_lin", "kp", "kv"):
        if k in ref and ref[k] > 0:
            v = float(getattr(gains, k))
            if not (ref[k] / FAR_OFF <= v <= ref[k] * FAR_OFF):
                far.append(f"{k}={v:g} (this robot's default {ref[k]:.4g})")
    if far:
        import warnings

        warnings.warn(f"sliding-mode gains far from this robot's defaults: {', '.join(far)}; gains tuned for "
                      "another robot? The defaults scale with the robot: make_controller(name, params), or no "
                      "gain flag on the command line (docs/gains.md)",
                      GainScaleWarning, stacklevel=4)


# gains vector layout (SlidingModeTorque.gain_layout)
GAIN_LAYOUT = ("lam", "uhat", "sigma_lin", "use_sgn", "u_max", "v_max", "kp", "kv")
G_LAM, G_UHAT, G_SIGMA_LIN, G_USE_SGN, G_U_MAX, G_V_MAX, G_KP, G_KV = range(8)
# controller state of the PD version: the integrated set-points of eqs. 27-28
CS_Q2_CMD, CS_Q2D_CMD = 0, 1


@njit(cache=True, error_model="numpy")
def sliding_mode_u(cm, gains, q1, q2, qd1, qd2, out):
    """Eqs. 19-26: u = u_nom - u_hat sat(sigma / sigma_lin) sign(b4). Returns u."""
    lam, uhat, slin = gains[G_LAM], gains[G_UHAT], gains[G_SIGMA_LIN]
    use_sgn, umax = gains[G_USE_SGN], gains[G_U_MAX]
    m11, m12, b4, a43 = K.transformed_state(cm, q1, q2, qd1, qd2, out)
    c = cm[K.CM_C]
    Kg1 = cm[K.CM_KG1]
    # the b4 = 0 guard (errata 8; docs/conventions.md): within B4_GUARD |b4(0)| of the singular
    # set the law divides by that floor, with b4's sign (b4(0)'s where b4 = 0), so u stays finite
    m11_0, m12_0, _ = inertia_terms(cm[K.CM_A], cm[K.CM_B], c, 1.0)
    b4_0 = cm[K.CM_KG2] - Kg1 * m12_0 / m11_0
    floor = B4_GUARD * abs(b4_0)
    if not (abs(b4) >= floor):
        b4 = floor if (b4 > 0.0 or (b4 == 0.0 and b4_0 > 0.0)) else -floor
    s2 = math.sin(q2)
    D, h, g, gd = out[K.OUT_D], out[K.OUT_H], out[K.OUT_G], out[K.OUT_G_DOT]
    lam2 = lam * lam
    lam3 = lam2 * lam
    sigma = lam3 * D + 3.0 * lam2 * h + 3.0 * lam * g + gd  # eq. 20
    d1 = -c * s2 * (2.0 * q1 + q2) * qd2  # eq. 11/13
    c1 = -c * s2 * (2.0 * qd1 * qd2 + qd2 * qd2)
    d4 = -(Kg1 / m11) * c1  # eq. 16
    unom = -(lam3 * (h + d1) + (a43 + 3.0 * lam2) * g + 3.0 * lam * gd + d4) / b4  # eq. 24
    z = sigma / slin
    if use_sgn > 0.5:
        sat = 1.0 if z > 0.0 else (-1.0 if z < 0.0 else 0.0)
    else:
        sat = 1.0 if z > 1.0 else (-1.0 if z < -1.0 else z)
    sb = 1.0 if b4 > 0.0 else -1.0
    u = unom - uhat * sat * sb  # eq. 26 with the listing's sign(Svec*B)
    if u != u:  # a NaN acceleration (from a non-finite measurement) commands none
        u = 0.0
    if u > umax:
        u = umax
    elif u < -umax:
        u = -umax
    out[K.OUT_SIGMA] = sigma
    out[K.OUT_U] = u
    return u


@K.law(K.STEP_SIG)
def sliding_torque_step(cm_p, gains_p, cs_p, t, dt, q1, q2, qd1, qd2, out_p):
    cm, gains, _ = K.arrays(cm_p, gains_p, cs_p)
    out = K.out_array(out_p)
    u = sliding_mode_u(cm, gains, q1, q2, qd1, qd2, out)
    out[K.OUT_TAU_FF] = K.computed_torque(cm, q1, q2, qd1, qd2, u)  # eq. 8


@K.law(K.STEP_SIG)
def sliding_pd_step(cm_p, gains_p, cs_p, t, dt, q1, q2, qd1, qd2, out_p):
    cm, gains, cs = K.arrays(cm_p, gains_p, cs_p)
    out = K.out_array(out_p)
    u = sliding_mode_u(cm, gains, q1, q2, qd1, qd2, out)
    vmax = gains[G_V_MAX]
    qdc = cs[CS_Q2D_CMD] + u * dt  # eq. 27
    if qdc > vmax:
        qdc = vmax
    elif qdc < -vmax:
        qdc = -vmax
    qc = cs[CS_Q2_CMD] + qdc * dt  # eq. 28
    if math.isfinite(qdc) and math.isfinite(qc):  # the integrators never take a non-finite value
        cs[CS_Q2D_CMD] = qdc
        cs[CS_Q2_CMD] = min(max(qc, -math.pi), math.pi)  # a waist set-point beyond +-pi means nothing
    out[K.OUT_Q2_REF] = cs[CS_Q2_CMD]
    out[K.OUT_Q2D_REF] = cs[CS_Q2D_CMD]
    out[K.OUT_KP] = gains[G_KP]
    out[K.OUT_KV] = gains[G_KV]


@K.law(K.RESET_SIG)
def sliding_pd_reset(cm_p, gains_p, cs_p, t0, q1, q2, qd1, qd2):
    _, _, cs = K.arrays(cm_p, gains_p, cs_p)
    cs[CS_Q2_CMD] = q2  # q0 of eq. 28
    cs[CS_Q2D_CMD] = qd2  # q0_dot of eq. 27


class SlidingModeTorque(KernelController):
    """Eq. 26 converted to waist torque by computed torque (eq. 8). Stateless."""

    name = "sliding-torque"
    law = K.KernelLaw.of(sliding_torque_step, no_reset)
    gain_layout = GAIN_LAYOUT
    stateful = False

    def __init__(self, params, gains: SlidingModeGains | None = None, gravity=None):
        if gains is not None:
            warn_if_far_off(params, gains, servo=self.name == "sliding-pd")
        super().__init__(params, gains or SlidingModeGains.for_model(params), gravity)


class SlidingModePD(SlidingModeTorque):
    """Eq. 26 integrated into velocity and position set-points (eqs. 27-28) for the joint PD
    servo. Stateful: the set-point integrator starts from the measured q2, q2_dot at reset."""

    name = "sliding-pd"
    law = K.KernelLaw.of(sliding_pd_step, sliding_pd_reset)
    stateful = True
