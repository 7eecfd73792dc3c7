"""The acrobot's numbers measured by experiment on the 3D simulation (needs MuJoCo), the way the
note proposes for drcsim:

* static gravity torques (Figs 4-5): the robot standing on its foot with the stance ankle roll
  and back_bkx each held by a stiff servo at a grid of angles, keeping the poses whose centre
  of mass is over the foot; at rest, the ankle servo's torque
  is the gravity load, g = -g(1) = -tau_akx (q1 = akx - akx0 and the joint rotates the foot
  relative to the leg), fitted to g = Kg1 q1 + Kg2 q2 over the same box as the computed fit;
* fast back_bkx moves (Figs 6-7): a square-wave waist torque near the effort limit reversing
  every 0.1 s with the ankle free; q1 follows -M12/M11 times q2 plus a slow drift from gravity,
  so q1(t) is fitted to m q2(t) + a + b t + c t^2 and m is compared with -M12/M11.
"""

from __future__ import annotations

import math

import numpy as np

from ..identification.reduce import FIT_Q1, FIT_Q2


def static_gravity_grid(ab, n1: int = 7, n2: int = 7, settle: float = 1.0,
                        q1_range=FIT_Q1, q2_range=FIT_Q2, support_fraction: float | None = 0.6,
                        weld: bool = False) -> dict:
    """Measured gravity loads on an n1 x n2 grid of (q1, q2) about the balanced posture.

    Only poses whose centre of mass lies within ``support_fraction`` of the foot's half-width
    are used: a statically held pose with the COM beyond the sole tips over the foot edge. This
    is the band around the equilibrium line, as in the note's Fig 4. (``weld=True`` welds the
    foot to the ground instead; MuJoCo's soft weld then lets the foot creep under the corner
    loads, so it is off by default.) ``ab`` is an
    :class:`atlas_balance.atlas.AtlasBalance`. Returns the measured poses (actual angles after
    settling), the linear fit, and the computed loads (multibody and acrobot) fitted on the
    very same poses.
    """
    from ..model.dynamics import gravity_load
    from .model import import_mujoco, place, weld_foot

    mujoco = import_mujoco()
    am, m, ids = ab.am, ab.am.model, ab.am.ids
    wa, aa = ids["waist_act"], ids["ankle_act"]
    kp, kv = 2.0e4, 1.0e3
    saved = (m.actuator_gainprm[aa].copy(), m.actuator_biasprm[aa].copy(), m.actuator_biasprm[wa].copy(),
             m.actuator_forcerange[aa].copy(), m.actuator_forcerange[wa].copy())
    # a measuring servo, not the robot's: no effort limit (the box's corners need > 360 N m)
    m.actuator_forcerange[aa] = (-1e5, 1e5)
    m.actuator_forcerange[wa] = (-1e5, 1e5)
    m.actuator_gainprm[aa, 0] = kp
    m.actuator_biasprm[aa, 1:3] = (-kp, -kv)
    m.actuator_biasprm[wa, 1:3] = (-kp, -kv)
    rows = []
    pr = ab.ident.planar
    half = math.inf if support_fraction is None else support_fraction * min(abs(ab.ident.foot_y[0]), abs(ab.ident.foot_y[1]))
    try:
        for q1 in np.linspace(*q1_range, n1):
            for q2 in np.linspace(*q2_range, n2):
                if abs(float(pr.com_y(ab.theta0 + q1, q2))) > half:
                    continue
                d = am.new_data()
                ankle = ab.ankle_post + ab.theta0 + q1
                waist = ab.waist_post - q2
                place(am, d, ankle, waist)
                if weld:
                    weld_foot(am, d)
                d.ctrl[aa] = ankle
                d.ctrl[wa] = kp * waist
                n = int(round(settle / m.opt.timestep))
                acc = []
                for i in range(n):
                    mujoco.mj_step(m, d)
                    if i >= n // 2:  # average over the second half (the servos ring slightly)
                        mq = ab.measure(d)
                        acc.append((mq[0], mq[1], -float(d.actuator_force[aa]),
                                    -float(d.actuator_force[wa]), float(np.abs(d.qvel).max())))
                a = np.array(acc)
                rows.append((q1, q2, *a[:, :4].mean(0), a[:, 4].max()))
    finally:
        (m.actuator_gainprm[aa], m.actuator_biasprm[aa], m.actuator_biasprm[wa],
         m.actuator_forcerange[aa], m.actuator_forcerange[wa]) = saved
    r = np.array(rows)
    Q1, Q2, G, G2 = r[:, 2], r[:, 3], r[:, 4], r[:, 5]
    A = np.stack([Q1, Q2], 1)
    (k1, k2), *_ = np.linalg.lstsq(A, G, rcond=None)
    (c1, c2, c0), *_ = np.linalg.lstsq(np.stack([Q1, Q2, np.ones_like(Q1)], 1), G, rcond=None)
    Gc = pr.gravity_state(ab.theta0 + Q1, Q2)
    G2c = pr.waist_gravity(ab.theta0 + Q1, Q2)
    (m1, m2), *_ = np.linalg.lstsq(A, Gc, rcond=None)
    Ga = -gravity_load(ab.params, np.stack([Q1, Q2], -1))
    (a1, a2), *_ = np.linalg.lstsq(A, Ga, rcond=None)
    slope = k1 / k2
    return {
        "n_poses": int(len(Q1)), "support_half_width": half,
        "computed_multibody": {"Kg1": float(m1), "Kg2": float(m2)},
        "computed_acrobot": {"Kg1": float(a1), "Kg2": float(a2)},
        "q1": Q1.tolist(), "q2": Q2.tolist(), "g_measured": G.tolist(), "g_computed": Gc.tolist(),
        "g2_measured": G2.tolist(), "g2_computed": G2c.tolist(),
        "Kg1": float(k1), "Kg2": float(k2),
        "intercept_fit": {"Kg1": float(c1), "Kg2": float(c2), "g0": float(c0),
                          "lean_offset": float(-c0 / c1)},
        "max_abs_diff_g": float(np.max(np.abs(G - Gc))),
        "max_abs_diff_g2": float(np.max(np.abs(G2 - G2c))),
        "max_residual_speed": float(r[:, 6].max()),
        "equilibrium_line": {
            "form": "back_bkx = slope * (akx - akx0)  (g = 0; q1 = akx - akx0, q2 = -back_bkx)",
            "slope": float(slope), "akx0": float(ab.ankle_post + ab.theta0),
            "note": "the note's drcsim line q2 = 4(-q1 + 0.125) is, in the same joints, "
                    "back_bkx = 4 (ankle + 0.125) for its right-foot stance",
        },
    }


def fast_moves(ab, amplitude: float | None = None, half_period: float = 0.1, reversals: int = 12,
               kp_hold: float = 300.0) -> dict:
    """Square-wave waist torque with the ankle free; slope of q1 against q2 (Figs 6-7)."""
    amp = 0.8 * ab.am.waist_effort if amplitude is None else float(amplitude)
    duration = half_period * reversals
    r = ab.run("oscillation", lean=0.0, duration=duration,
               gains={"amplitude": amp, "half_period": half_period, "kp_hold": kp_hold, "kd_hold": 0.0})
    t, q1, q2 = r.t, r.q[:, 0], r.q[:, 1]
    A = np.stack([q2, np.ones_like(t), t, t * t], 1)
    coef, *_ = np.linalg.lstsq(A, q1, rcond=None)
    resid = q1 - A @ coef
    # the note's way: slope of each half-period's displacement pair
    k = np.floor(t / half_period + 1e-9).astype(int)
    seg = []
    for i in range(k.max() + 1):
        s = np.where(k == i)[0]
        if len(s) > 5 and abs(q2[s[-1]] - q2[s[0]]) > 1e-4:
            seg.append((q1[s[-1]] - q1[s[0]]) / (q2[s[-1]] - q2[s[0]]))
    return {
        "slope": float(coef[0]), "segment_slopes_median": float(np.median(seg)) if seg else math.nan,
        "expected": -ab.ident.M12_M11, "expected_exact": -ab.ident.M12_M11_exact,
        "rms_residual": float(np.sqrt(np.mean(resid**2))), "q2_span": float(q2.max() - q2.min()),
        "status": r.status, "duration": float(t[-1]), "amplitude": amp, "half_period": half_period,
        "t": t.tolist(), "q1": q1.tolist(), "q2": q2.tolist(),
    }


def compare(ident, static: dict, moves: dict) -> dict:
    """Computed vs measured, with absolute and relative differences."""
    def row(c, m_):
        return {"computed": c, "measured": m_, "diff": m_ - c,
                "rel_diff": (m_ - c) / abs(c) if c else math.nan}

    return {
        "Kg1": row(static["computed_acrobot"]["Kg1"], static["Kg1"]),
        "Kg2": row(static["computed_acrobot"]["Kg2"], static["Kg2"]),
        "Kg1_multibody": row(static["computed_multibody"]["Kg1"], static["Kg1"]),
        "Kg2_multibody": row(static["computed_multibody"]["Kg2"], static["Kg2"]),
        "fast_move_slope": row(-ident.M12_M11, moves["slope"]),
        "fast_move_slope_multibody": row(-ident.M12_M11_exact, moves["slope"]),
        "equilibrium_slope": row(static["computed_multibody"]["Kg1"] / static["computed_multibody"]["Kg2"],
                                 static["equilibrium_line"]["slope"]),
    }
