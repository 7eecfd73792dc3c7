"""Controller gains scaled to the identified robot (docs/atlas.md, "Gains").

The package defaults (lambda = 4, u_hat = 100, sigma_lin = 10, kp = 2000, kv = 60) were tuned
for the note's 1 kg acrobot. For a robot of ~170 kg they are rescaled by physics, then checked
on the acrobot model with the robot's torque and waist limits:

* lambda [1/s] sets the closed-loop time constant relative to the fall time constant
  sqrt(M11/Kg1), which is nearly the same for the example (0.37 s) and for Atlas v5 (0.37 s),
  so lambda = 4 is kept.
* sigma_lin has the units of sigma = lambda^3 D + ... (an inertia times rad/s^3), so it scales
  with the inertia M11: the example has sigma_lin = 10 = 3.75 M11; for Atlas sigma_lin = 10 M11
  (at q2 = 0). The smaller slope u_hat / sigma_lin keeps the loop's effective rate gain
  (~800 N m s/rad) low enough for the 3D robot, whose high-frequency waist inertia (flexing
  servos, foot contact) is far below the acrobot's: with sigma_lin = M11 the 3D robot chattered
  at the torque limit and hit the waist limit from every lean.
* u_hat [rad/s^2] is an acceleration and is kept at 100 rad/s^2.
* On the acrobot with 300 N m and +-0.52 rad, a sweep of lambda 1-4, u_hat 2-100,
  sigma_lin 0.1-100 M11 recovered leans of at most 0.0164 rad; these gains give 0.0156 rad.
  The waist range is the binding limit (the waist must swing ~30x the lean).
* kp, kv of the waist servo: a critically damped servo of bandwidth 35 rad/s on the effective
  waist inertia b_eff = det(M)/M11 (kp = b_eff w^2, kv = 2 b_eff w; ~1.2e4 N m/rad and
  ~670 N m s/rad for v5), nine times faster than the sliding surface and stable at 1 kHz.
* LQR: Q = diag(1/0.05^2, 1/0.5^2, 1/0.5^2, 1/2^2) (Bryson's rule for the states) and
  R = 0.1 /(N m)^2: for R >= 1e-3 K is the minimum-energy stabilising gain (the unstable pole
  dominates), K ~ (-2.5e4, -4.7e3, -9.3e3, -2.1e3) for v5; Bryson's R = 1/effort^2 gives a
  3.3x larger K that chattered at the torque limit in 3D.
"""

from __future__ import annotations


from ..model.params import AcrobotParams

SERVO_BANDWIDTH = 35.0  # rad/s


def effective_waist_inertia(p: AcrobotParams) -> float:
    m11 = p.a + p.b + 2 * p.c
    m12 = p.b + p.c
    return (m11 * p.b - m12 * m12) / m11


def atlas_gains(name: str, params: AcrobotParams, effort: float = 300.0) -> dict:
    """Default gains of controller ``name`` for the identified robot."""
    if name in ("sliding-pd", "sliding-torque"):
        m11 = params.a + params.b + 2 * params.c
        g = {"lam": 4.0, "uhat": 100.0, "sigma_lin": 10.0 * m11}
        if name == "sliding-pd":
            be = effective_waist_inertia(params)
            g["kp"] = be * SERVO_BANDWIDTH**2
            g["kv"] = 2.0 * be * SERVO_BANDWIDTH
        return g
    if name == "lqr":
        return {"Q": (1 / 0.05**2, 1 / 0.5**2, 1 / 0.5**2, 1 / 2.0**2), "R": 0.1}
    if name == "oscillation":
        return {"amplitude": 0.8 * effort, "half_period": 0.1, "kp_hold": 300.0, "kd_hold": 0.0}
    return {}
