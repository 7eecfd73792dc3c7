"""Every numeric claim of the design note beside the value this package measures.

Each :class:`Claim` states the note's words, the note's value, the measured value, the
acceptance rule and whether it passes. The acceptance rules are written next to each claim;
"about" is read as the tolerance given there.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..model.dynamics import inertia_ratio
from ..model.gravity import fit_gravity_model
from ..model.params import AcrobotParams
from . import experiments as ex


@dataclass
class Claim:
    key: str
    note: str  # what the note says
    expected: str  # the note's number
    measured: float | str
    rule: str  # acceptance rule
    passed: bool
    detail: str = ""
    unit: str = ""  # of ``measured`` ("-": a pure number)

    def to_dict(self) -> dict:
        d = asdict(self)
        if isinstance(d["measured"], (float, np.floating)):
            d["measured"] = float(d["measured"])
        d["passed"] = bool(d["passed"])
        return d


def _within(x, lo, hi) -> bool:
    return bool(np.isfinite(x) and lo <= x <= hi)


#: the unit of each claim's measured value
UNITS = {
    "ratio_q2_0": "-", "ratio_q2_1.5": "-", "fit_Kg1": "N m/rad", "fit_Kg2": "N m/rad", "fit_band": "N m",
    "oscillation_slope": "rad/rad", "oscillation_slope_coriolis": "rad/rad", "sliding_reach": "s",
    "sliding_converge": "s", "lean_into_fall": "sign", "sliding_balanced": "", "pd_indistinguishable": "rad",
    "dh_dt": "relative", "switching_recovers": "", "switching_state1": "rad", "switching_state2": "rad",
    "switching_state3": "rad",
}


def reproduce(params: AcrobotParams | None = None) -> list[Claim]:
    """Run the note's analyses and simulations on the note's example; return the claims."""
    p = params or AcrobotParams.seed_example()
    claims: list[Claim] = []

    r0 = float(inertia_ratio(p, 0.0))
    claims.append(Claim("ratio_q2_0", "M(1,2)/M(1,1) is 0.31 at q2 = 0", "0.31", r0,
                        "|measured - 0.31| <= 0.01", abs(r0 - 0.31) <= 0.01))
    r15 = float(inertia_ratio(p, 1.5))
    claims.append(Claim("ratio_q2_1.5", "near q2 = 1.5 rad the ratio is about 0.2", "0.2", r15,
                        "|measured - 0.2| <= 0.02", abs(r15 - 0.2) <= 0.02))

    fit = fit_gravity_model(p)
    k1, k2 = fit.g1_coefficients
    claims.append(Claim("fit_Kg1", "Fig 5 linear fit g(1) = -20 q1 - 4.8 q2: q1 coefficient", "-20", k1,
                        "within 5% of -20", abs(k1 / -20.0 - 1) <= 0.05,
                        f"least squares over q1 in {fit.q1_range}, q2 in {fit.q2_range} rad; "
                        f"rms error {fit.rms_error:.3g} N m"))
    claims.append(Claim("fit_Kg2", "Fig 5 linear fit: q2 coefficient", "-4.8", k2,
                        "within 5% of -4.8", abs(k2 / -4.8 - 1) <= 0.05))
    claims.append(Claim("fit_band", "the linear approximation is reasonable for |g(1)| up to about 5 N m",
                        "reasonable within +-5 N m", fit.band_max_error,
                        "largest fit error where |g(1)| <= 5 N m is below 1 N m (20% of the band)",
                        fit.band_max_error < 1.0, f"{fit.band_fraction:.0%} of the fit box has |g(1)| <= 5 N m"))

    osc = ex.oscillation_experiment(p, coriolis=False)
    claims.append(Claim("oscillation_slope", "through 12 velocity reversals q1 follows dq1 = m dq2, m about -0.28 (Fig 6)",
                        "-0.28", osc.slope, "|measured - (-0.28)| <= 0.02", abs(osc.slope + 0.28) <= 0.02,
                        f"{osc.reversals} reversals; -M12/M11 over the swing {osc.ratio_range[0]:.3f}..{osc.ratio_range[1]:.3f}"))
    osc_c = ex.oscillation_experiment(p, coriolis=True)
    claims.append(Claim("oscillation_slope_coriolis", "with Coriolis terms, fast q2 moves still induce proportional q1 moves (Fig 7)",
                        "about -0.3 (proportional)", osc_c.slope, "measured within -0.35..-0.25",
                        _within(osc_c.slope, -0.35, -0.25)))

    torque, pd = ex.sliding_mode_runs(p)
    claims.append(Claim("sliding_reach", "sigma(x) = 0 is nearly satisfied within about 0.3 s (Fig 13)", "0.3 s",
                        torque.reach_time, "0.15 s <= measured <= 0.45 s, where |sigma| first drops below 5% of |sigma(0)|",
                        _within(torque.reach_time, 0.15, 0.45)))
    claims.append(Claim("sliding_converge", "then about 3.5 s to converge on the upright pose (Figs 9-10)", "3.5 s",
                        torque.settle_time, "2.5 s <= measured <= 4.5 s, settled when |q| <= 1 mrad (2% of the "
                        "initial lean) and |qd| <= 5 mrad/s", _within(torque.settle_time, 2.5, 4.5)))
    sign = ex.first_waist_motion_sign(torque)
    claims.append(Claim("lean_into_fall", "link 2 first leans into the fall (same direction as the q1 offset)",
                        "+1 (q1(0) = +0.05)", sign, "sign of the first waist motion = sign of q1(0)", sign == 1.0))
    claims.append(Claim("sliding_balanced", "the states all converge to zero (Fig 9)", "balanced", torque.status,
                        "status == balanced", torque.status == "balanced"))
    diff = ex.max_trajectory_difference(torque, pd)
    claims.append(Claim("pd_indistinguishable", "the PD-interface response is virtually indistinguishable (Figs 14-16)",
                        "indistinguishable", diff["max_abs_dq2"],
                        "PD balanced and max |q difference| <= 0.02 rad", pd.status == "balanced"
                        and max(diff["max_abs_dq1"], diff["max_abs_dq2"]) <= 0.02,
                        f"max |dq1| {diff['max_abs_dq1']:.2e} rad, max |dq2| {diff['max_abs_dq2']:.2e} rad, "
                        f"max |dtau2| {diff['max_abs_dtau2']:.3g} N m of peak {diff['max_abs_tau2']:.3g} N m"))
    res_h = max(ex.momentum_balance_residual(p, torque), ex.momentum_balance_residual(p, pd))
    claims.append(Claim("dh_dt", "dh/dt = -g(1) exactly (eq. 6)", "0", res_h,
                        "max |dh/dt + g(1)| / max |g(1)| <= 1e-3 along both runs (central differences at 1 kHz)",
                        res_h <= 1e-3))

    sw = ex.switching_run(p)
    states = ex.phase_states(sw)
    by = {s["phase"]: s for s in states}
    claims.append(Claim("switching_recovers", "the switching strategy recovers from (q1, q2) = (0.05, 0) (Fig 8)",
                        "recovers", sw.status, "status == balanced", sw.status == "balanced",
                        "; ".join(f"{s['phase']} at ({s['q1']:.3f}, {s['q2']:.3f})" for s in states)))
    for phase, (q1n, q2n), label in (("freeze", (-0.32, 1.25), "state 1"), ("reverse", (-0.34, 1.25), "state 2"),
                                     ("freeze-2", (0.27, -0.8), "state 3")):
        s = by.get(phase)
        got = (s["q1"], s["q2"]) if s else (float("nan"), float("nan"))
        err = max(abs(got[0] - q1n), abs(got[1] - q2n))
        claims.append(Claim(f"switching_{label.replace(' ', '')}", f"Fig 8 {label} at about (q1, q2) = ({q1n}, {q2n})",
                            f"({q1n}, {q2n})", f"({got[0]:.3f}, {got[1]:.3f})", "both within 0.05 rad",
                            bool(err <= 0.05)))
    for c in claims:
        c.unit = UNITS.get(c.key, "")
    return claims


def claims_table(claims: list[Claim]) -> str:
    rows = [("claim", "note", "measured [unit]", "pass")]
    for c in claims:
        m = c.measured if isinstance(c.measured, str) else f"{c.measured:.4g}"
        if c.unit and c.unit != "-":
            m = f"{m} {c.unit}"
        rows.append((c.key, c.expected, m, "PASS" if c.passed else "FAIL"))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(r[i].ljust(widths[i]) for i in range(4)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
