"""The limit-aware controller: the waist moved to the *capture posture* of the measured state as
fast as its angle, rate and torque limits allow, braking so that it never passes them
(docs/limit-aware.md).

The reduction behind it is exact for the acrobot (passive ankle, eqs. 1-6). With

    Q = q1 + Phi(q2),   Phi(q2) = integral_0^q2 M12(s)/M11(s) ds          (the "reduced lean")

the momentum h = M11 q1_dot + M12 q2_dot (eq. 5) and Q obey, for *any* waist motion q2(t),

    dQ/dt = h / M11(q2),     dh/dt = -G1(Q - Phi(q2), q2)                  (eq. 6)

so the waist angle acts as an input to a pendulum in (Q, h): a fast waist move changes neither
(the note's Fig 8 argument, here without linearising). Held at u, the pendulum balances at
Q_eq(u) = q1*(u) + Phi(u), q1*(u) the lean with the centre of mass over the ankle
(G1(q1*, u) = 0), and falls away from it at omega(u) = sqrt(k(u) / M11(u)), k = -dG1/dq1 there.
Its stable manifold is h = -omega M11 (Q - Q_eq(u)), so the waist angle u* that *captures* the
state solves

    F(u) = Q - Q_eq(u) + h / (omega(u) M11(u)) = 0                          (capture posture)

(a Newton step from u = 0, then a safeguarded regula falsi on the range). To first order F = z+/M11 - Q_eq'(0) u with z+ = D + h/omega
of docs/capture-bound.md, so u* = -omega^2 z+ / b4 there. Holding q2 = (1 + r) u* instead of
u* makes the unstable mode decay at r omega (in the linear model dz+/dt = -r omega z+), and all
of (D, h, q2) go to zero; saturating that at +-aim q2_max keeps the whole linear capture region
|z+| < |b4| q2_max / omega^2 recoverable.

The waist reaches that target by the time-optimal stroke under the torque and rate limits,
recomputed every tick: the largest acceleration after which the waist can still stop at the
target with the braking deceleration available (the smaller of now and at the target posture,
where the upper body's weight pulls on the waist), a discrete-time braking curve (exact for a
zero-order-hold acceleration over the control period), and near the target a critically damped
approach of the set bandwidth, so small leans get small, smooth corrections. The acceleration
becomes a torque through the model (computed torque, eq. 8) and is sent through the PD servo
interface: tau_ff that torque, the set-points the plan's position and velocity at mid-period.
Near upright (the target within ``handover`` of the range) the note's sliding-mode law through
its PD interface (eqs. 26-28) takes over, blended in as the target shrinks: small leans get
sliding-pd's gentle correction, and its integrated set-points hold against friction.
The set-points never leave the limits and the command is finite for every finite state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit

from ..model.kernels import inertia_terms, reduced_lean_offset
from ..model.limits import waist_limit
from . import kernels as K
from .base import GainError, KernelController, _positive, gain
from .sliding_mode import ATLAS_SERVO_BANDWIDTH, CS_Q2_CMD, CS_Q2D_CMD, KP_PER_B, KV_PER_B, effective_waist_inertia
from .sliding_mode import GAIN_LAYOUT as SM_LAYOUT
from .sliding_mode import G_KP as SM_KP
from .sliding_mode import G_KV as SM_KV
from .sliding_mode import atlas_defaults as sm_atlas
from .sliding_mode import model_defaults as sm_model
from .sliding_mode import sliding_mode_u


@dataclass(frozen=True)
class LimitAwareGains:
    """Gains of the limit-aware controller (docs/limit-aware.md).

    q2_bound, q2d_bound, tau_bound: the waist limits the controller plans with [rad, rad/s, N m]
        (> 0, inf: none; the rule of WaistLimits). Registry-built controllers take them from the
        run's limits (``make_controller(..., limits=...)``, every command's
        --q2-limit/--q2d-limit/--tau-max) unless given.
    aim: the fraction of the waist's angle, rate and braking torque it plans to use (1: all of
        it; less leaves a margin for model error, delay and noise).
    capture_rate: r, the decay rate of the unstable mode as a multiple of the fall rate omega
        (the waist target is (1 + r) times the capture posture).
    bandwidth: rad/s, the waist's critically damped approach to its target near it.
    kp, kv: the PD servo's stiffness and damping around the planned set-points.
    """

    q2_bound: float = gain(math.inf, "rad", "waist angle limit the controller plans with (default: the run's q2 limit)")
    q2d_bound: float = gain(math.inf, "rad/s", "waist rate limit the controller plans with (default: the run's rate limit)")
    tau_bound: float = gain(math.inf, "N m", "waist torque limit the controller plans with (default: the run's torque limit)")
    aim: float = gain(0.98, "-", "fraction of the waist's angle, rate and braking torque the controller plans to use")
    capture_rate: float = gain(1.0, "-", "decay rate of the unstable mode in units of the fall rate omega")
    bandwidth: float = gain(300.0, "rad/s", "bandwidth of the waist's approach to a target near its limit")
    gentle_bandwidth: float = gain(20.0, "rad/s", "bandwidth of the waist's approach to a target far inside its limit")
    handover: float = gain(0.3, "-", "below this fraction of the waist range the capture posture needs, the LQR stabiliser acts alone")
    confidence: float = gain(2.0, "-", "standard deviations of the estimate's uncertainty the capture posture must exceed the handover by")
    lam: float = gain(4.0, "1/s", "pole lambda of the sliding surface of the stabiliser near upright (eq. 22)")
    uhat: float = gain(100.0, "rad/s^2", "switching gain u_hat of the stabiliser near upright (eq. 24)")
    sigma_lin: float = gain(10.0, "N m/s", "boundary-layer width sigma_lin of the stabiliser near upright (eq. 26)")
    kp: float = gain(2000.0, "N m/rad", "PD servo stiffness around the planned set-point")
    kv: float = gain(60.0, "N m s/rad", "PD servo damping around the planned set-point")

    def __post_init__(self):
        for name in LIMIT_GAINS.values():
            waist_limit(name, getattr(self, name), GainError)
        if not (isinstance(self.aim, (int, float)) and 0.0 < self.aim <= 1.0):
            raise GainError(f"aim={self.aim!r} must be in (0, 1]")
        _positive("capture_rate", self.capture_rate)
        _positive("lam", self.lam)
        _positive("uhat", self.uhat, allow_zero=True)
        _positive("sigma_lin", self.sigma_lin)
        _positive("bandwidth", self.bandwidth)
        _positive("gentle_bandwidth", self.gentle_bandwidth)
        if self.gentle_bandwidth > self.bandwidth:
            raise GainError(f"gentle_bandwidth={self.gentle_bandwidth!r} must not exceed bandwidth={self.bandwidth!r}")
        _positive("kp", self.kp, allow_zero=True)
        _positive("kv", self.kv, allow_zero=True)
        _positive("confidence", self.confidence, allow_zero=True)
        if not (isinstance(self.handover, (int, float)) and 0.0 <= self.handover < 1.0):
            raise GainError(f"handover={self.handover!r} must be in [0, 1)")


#: the run's waist limits (WaistLimits fields) -> the planning gains they default (ControllerSpec.limit_gains)
LIMIT_GAINS = {"q2_max": "q2_bound", "q2d_max": "q2d_bound", "tau_max": "tau_bound"}


def model_defaults(params) -> dict:
    """A rigid two-link model (the note's example): the servo of sliding-pd (kp = 6000 b,
    kv = 180 b, bandwidth sqrt(kp/b) = 77.5 rad/s)."""
    return sm_model(params)


#: capture rate on a whole robot: with 1.0 the 3D Atlas swung from limit to limit from -6 mrad
#: (its waist-to-lean coupling is stronger than the acrobot's, docs/atlas.md); 0.3 settles
ATLAS_CAPTURE_RATE = 0.3
#: aim on a whole robot: at 0.98 the 3D Atlas's waist touched its stop from some stance-side
#: leans (-7.5 mrad) though not from larger ones (the acrobot model's braking is a little
#: optimistic in 3D); 0.96 leaves no such gap and keeps 96 % of the acrobot's physical limit
ATLAS_AIM = 0.96


def atlas_defaults(params) -> dict:
    """A model identified from a whole robot: the critically damped 35 rad/s servo on the
    effective waist inertia that sliding-pd uses on Atlas (docs/gains.md), a slower capture
    (ATLAS_CAPTURE_RATE) and a little more braking margin (ATLAS_AIM)."""
    be = effective_waist_inertia(params)
    w = ATLAS_SERVO_BANDWIDTH
    return {**sm_atlas(params), "capture_rate": ATLAS_CAPTURE_RATE, "aim": ATLAS_AIM}


# gains vector layout
# the first eight entries are sliding-pd's layout (sliding_mode.GAIN_LAYOUT), so the stabiliser
# near upright is the note's law itself (sliding_mode.sliding_mode_u on this very vector)
GAIN_LAYOUT = SM_LAYOUT + ("q2_bound", "q2d_bound", "tau_bound", "aim", "capture_rate", "bandwidth",
                           "gentle_bandwidth", "handover", "confidence")
G_Q2B, G_Q2DB, G_TAUB, G_AIM, G_RATE, G_BW, G_BW_GENTLE, G_HANDOVER, G_CONFIDENCE = range(len(SM_LAYOUT),
                                                                                      len(GAIN_LAYOUT))
G_KP, G_KV = SM_KP, SM_KV

#: urgency: the approach bandwidth is URGENCY omega |target| / (limit - |target|), within
#: [gentle_bandwidth, bandwidth]: the waist's lag (~1/bandwidth) costs a capture posture
#: (1 + omega/bandwidth) times larger, which must still fit inside the limit
URGENCY = 4.0

CAPTURE_STEPS = 8
U_SOLVE_MAX = 1.5  # rad: the capture posture is searched within +-this


@njit(cache=True, error_model="numpy", inline="always")
def _clip(x, lim):
    return lim if x > lim else (-lim if x < -lim else x)


@njit(cache=True, error_model="numpy", inline="always")
def capture_residual(a, b, c, d, e, Q, h, u):
    """(F(u), dF/du without the h-term's derivative, omega(u)) of the capture posture."""
    su, cu = math.sin(u), math.cos(u)
    q1s = math.atan(-e * su / (d + e * cu))  # G1(q1s, u) = d sin q1s + e sin(q1s + u) = 0
    c1u = math.cos(q1s + u)
    kst = -(d * math.cos(q1s) + e * c1u)  # -dG1/dq1 at the balance: > 0 for an upright robot
    m11, m12, _ = inertia_terms(a, b, c, cu)
    if not (kst > 0.0):
        kst = 1e-12
    w = math.sqrt(kst / m11)
    qeq = q1s + reduced_lean_offset(a, b, c, u)
    dqeq = e * c1u / kst + m12 / m11  # dq1s/du + Phi'(u)
    return Q - qeq + h / (w * m11), -dqeq, w


@njit(cache=True, error_model="numpy", inline="always")
def capture_posture(a, b, c, d, e, Q, h):
    """u* with F(u*) = 0 within +-U_SOLVE_MAX, safeguarded: F at the ends of the range; without
    a sign change there (no capture posture in range) the end with the smaller |F|; else a
    Newton step from u = 0 (dF/du less the h-term's part) as the first trial point, then
    regula falsi with the Illinois halving on the bracket (CAPTURE_STEPS trials)."""
    lo, hi = -U_SOLVE_MAX, U_SOLVE_MAX
    f_lo, _, _ = capture_residual(a, b, c, d, e, Q, h, lo)
    f_hi, _, _ = capture_residual(a, b, c, d, e, Q, h, hi)
    if not (f_lo * f_hi < 0.0):
        if not (abs(f_lo) == abs(f_lo) and abs(f_hi) == abs(f_hi)):
            return 0.0  # a non-finite state
        return lo if abs(f_lo) < abs(f_hi) else hi
    f0, df0, _ = capture_residual(a, b, c, d, e, Q, h, 0.0)
    u = -f0 / df0 if df0 != 0.0 else 0.0
    side = 0
    for _ in range(CAPTURE_STEPS):
        if not (lo < u < hi):
            u = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        f, _, _ = capture_residual(a, b, c, d, e, Q, h, u)
        if f == 0.0:
            return u
        if (f < 0.0) == (f_lo < 0.0):
            lo, f_lo = u, f
            if side == -1:
                f_hi *= 0.5
            side = -1
        else:
            hi, f_hi = u, f
            if side == 1:
                f_lo *= 0.5
            side = 1
        u = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
    return u


@njit(cache=True, error_model="numpy", inline="always")
def stopping_speed(a, b, c, d, e, Q, q1, q2, qd1, qd2, beta, amax, taub, side, q2b, aim, dt):
    """The largest waist speed toward the limit side * q2b after one period from which the
    waist still stops before it: w^2 + 2 B dt w + B (v dt - 2 x) <= 0 for the distance x and
    speed v toward it, B = aim x the braking deceleration available now and at rest at the limit
    (Q kept), the smaller (gravity on the upper body grows toward the limit)."""
    x = q2b - side * q2
    v = side * qd2
    q1l = Q - reduced_lean_offset(a, b, c, side * q2b)
    beta_l, minv22_l = K.waist_bias(a, b, c, d, e, q1l, side * q2b, 0.0, 0.0)
    brake = aim * min(amax - side * beta, minv22_l * taub - side * beta_l)
    if brake < 1e-3 * amax:
        brake = 1e-3 * amax
    bdt = brake * dt
    rad = bdt * bdt + brake * (2.0 * x - v * dt)
    return -bdt + math.sqrt(rad) if rad >= 0.0 else -math.inf


@njit(cache=True, error_model="numpy", inline="always")
def stroke_size(cm, gains, target, w0, m11):
    """|target| less ``confidence`` standard deviations of it, as far as the estimator leaves the
    fall uncertain (cm's P_QQ, P_QH, P_HH; 0 without an estimator), never below 0: the size of
    the capture the stroke's weight reads, so that noise does not start a stroke while a real
    fall, whose target dwarfs its uncertainty, gets the full one. To first order the capture
    posture is u* = (Q + h / (omega M11)) / Q_eq'(0) (capture_residual), so its std is that of
    Q + h / (omega M11) over |Q_eq'(0)|, times (1 + r) on the target."""
    pqq, pqh, phh = cm[K.CM_P_QQ], cm[K.CM_P_QH], cm[K.CM_P_HH]
    size = abs(target)
    if not (pqq > 0.0 or phh > 0.0):
        return size
    a, b, c, d, e = cm[K.CM_A], cm[K.CM_B], cm[K.CM_C], cm[K.CM_D], cm[K.CM_E]
    _, df0, _ = capture_residual(a, b, c, d, e, 0.0, 0.0, 0.0)
    s = 1.0 / (w0 * m11)
    var = pqq + 2.0 * s * pqh + s * s * phh
    sd = math.sqrt(var if var > 0.0 else 0.0) / abs(df0) * (1.0 + gains[G_RATE])
    size -= gains[G_CONFIDENCE] * sd
    return size if size > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def limit_aware_command(cm, gains, cs, dt, q1, q2, qd1, qd2, out):
    """Fill the waist command and the internals (u: commanded q2_ddot, phase: the capture
    posture u*) into out."""
    a, b, c, d, e = cm[K.CM_A], cm[K.CM_B], cm[K.CM_C], cm[K.CM_D], cm[K.CM_E]
    q2b, q2db, taub = gains[G_Q2B], gains[G_Q2DB], gains[G_TAUB]
    aim, rate, bw = gains[G_AIM], gains[G_RATE], gains[G_BW]
    K.transformed_state(cm, q1, q2, qd1, qd2, out)  # D, h, g, g_dot, b4 for the record
    m11, m12, _ = inertia_terms(a, b, c, math.cos(q2))
    h = m11 * qd1 + m12 * qd2  # eq. 5
    Q = q1 + reduced_lean_offset(a, b, c, q2)
    us = capture_posture(a, b, c, d, e, Q, h)
    lim = aim * q2b
    target = _clip((1.0 + rate) * us, lim if lim < math.pi else math.pi)
    # approach bandwidth by urgency (URGENCY)
    room = lim - abs(target)
    _, _, w0 = capture_residual(a, b, c, d, e, 0.0, 0.0, 0.0)
    need = URGENCY * w0 * abs(target) / room if room > 0.0 else math.inf
    bw = min(max(need, gains[G_BW_GENTLE]), bw)
    # what the waist can do: q2_ddot in beta -+ amax
    beta, minv22 = K.waist_bias(a, b, c, d, e, q1, q2, qd1, qd2)
    amax = minv22 * taub
    err = target - q2
    s = 1.0 if err >= 0.0 else -1.0
    es = s * err
    v = s * qd2
    vlim = aim * q2db
    a_lo, a_hi = s * beta - amax, s * beta + amax
    # critically damped approach of bandwidth bw, at most vlim
    v_lin = 0.5 * bw * es
    if v_lin > vlim:
        v_lin = vlim
    a_s = 2.0 * bw * (v_lin - v)
    if a_s > a_hi:
        a_s = a_hi
    elif a_s < a_lo:
        a_s = a_lo
    acc = s * a_s
    # never past the limits: toward each limit, at most the speed from which the waist still
    # stops before it with the braking available (zero-order-hold braking curve), and vlim
    acc_hi = (vlim - qd2) / dt if vlim < math.inf else math.inf
    acc_lo = (-vlim - qd2) / dt if vlim < math.inf else -math.inf
    if amax < math.inf and q2b < math.pi:
        for side in (1.0, -1.0):
            w_max = stopping_speed(a, b, c, d, e, Q, q1, q2, qd1, qd2, beta, amax, taub, side, q2b, aim, dt)
            if side > 0.0:
                acc_hi = min(acc_hi, (w_max - qd2) / dt)
            else:
                acc_lo = max(acc_lo, (-w_max - qd2) / dt)
    if acc > acc_hi:
        acc = acc_hi
    if acc < acc_lo:
        acc = acc_lo
    # what the torque can do wins over the limits' wishes (the run ends either way)
    if acc > beta + amax:
        acc = beta + amax
    elif acc < beta - amax:
        acc = beta - amax
    tau = (acc - beta) / minv22  # eq. 8
    # near upright the note's sliding-mode law through its PD interface (eqs. 26-28) takes
    # over: weight w of the capture stroke, 0 below handover x the range, 1 above twice that
    w = 1.0
    if lim < math.inf:
        x = (stroke_size(cm, gains, target, w0, m11) / lim - gains[G_HANDOVER]) / max(gains[G_HANDOVER], 1e-9)
        w = 0.0 if x <= 0.0 else (1.0 if x >= 1.0 else x)
    q_plan = _clip(q2 + 0.5 * dt * qd2 + 0.125 * dt * dt * acc, min(q2b, math.pi))
    qd_plan = _clip(qd2 + 0.5 * dt * acc, q2db)
    if w >= 1.0:  # the stroke alone; the stabiliser's set-point integrator follows the waist
        q_ref, qd_ref = q_plan, qd_plan
        cs[CS_Q2_CMD], cs[CS_Q2D_CMD] = q2, qd2
    else:
        u = sliding_mode_u(cm, gains, q1, q2, qd1, qd2, out)
        qdc = _clip(cs[CS_Q2D_CMD] + u * dt, q2db)  # eq. 27
        qc = _clip(cs[CS_Q2_CMD] + qdc * dt, min(q2b, math.pi))  # eq. 28
        if math.isfinite(qdc) and math.isfinite(qc):
            cs[CS_Q2D_CMD], cs[CS_Q2_CMD] = qdc, qc
        q_ref = w * q_plan + (1.0 - w) * cs[CS_Q2_CMD]
        qd_ref = w * qd_plan + (1.0 - w) * cs[CS_Q2D_CMD]
        tau = w * tau
        acc = w * acc + (1.0 - w) * u
    if math.isfinite(tau) and math.isfinite(q_ref) and math.isfinite(qd_ref):
        out[K.OUT_TAU_FF] = tau
        out[K.OUT_Q2_REF] = q_ref
        out[K.OUT_Q2D_REF] = qd_ref
        out[K.OUT_KP] = gains[G_KP]
        out[K.OUT_KV] = gains[G_KV]
    else:  # a non-finite measurement: no torque, damping only
        out[K.OUT_TAU_FF] = 0.0
        out[K.OUT_Q2_REF] = 0.0
        out[K.OUT_Q2D_REF] = 0.0
        out[K.OUT_KP] = 0.0
        out[K.OUT_KV] = gains[G_KV]
    out[K.OUT_U] = acc
    out[K.OUT_PHASE] = us


@K.law(K.STEP_SIG)
def limit_aware_step(cm_p, gains_p, cs_p, t, dt, q1, q2, qd1, qd2, out_p):
    cm, gains, cs = K.arrays(cm_p, gains_p, cs_p)
    limit_aware_command(cm, gains, cs, dt, q1, q2, qd1, qd2, K.out_array(out_p))


@K.law(K.RESET_SIG)
def limit_aware_reset(cm_p, gains_p, cs_p, t0, q1, q2, qd1, qd2):
    _, _, cs = K.arrays(cm_p, gains_p, cs_p)
    cs[CS_Q2_CMD] = q2  # the stabiliser's set-point integrator starts at the waist (eqs. 27-28)
    cs[CS_Q2D_CMD] = qd2


class LimitAware(KernelController):
    """The waist to the capture posture as fast as its limits allow (module docstring). Stateful:
    the stabiliser's set-point integrator (eqs. 27-28) starts from the measured waist at reset."""

    name = "limit-aware"
    law = K.KernelLaw.of(limit_aware_step, limit_aware_reset)
    gain_layout = GAIN_LAYOUT
    stateful = True

    def __init__(self, params, gains: LimitAwareGains | None = None, gravity=None):
        super().__init__(params, gains or LimitAwareGains(**model_defaults(params)), gravity)

    def kernel_gains(self):
        g = {n: float(getattr(self.gains, n)) for n in GAIN_LAYOUT if hasattr(self.gains, n)}
        g.update(use_sgn=0.0, u_max=math.inf, v_max=math.inf)
        return g
