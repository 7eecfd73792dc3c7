"""Each claim of the design note, measured (regression numbers come last in this suite: the
mathematics is pinned in test_dynamics / test_state_space / test_conventions)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from atlas_balance import AcrobotParams
from atlas_balance.analysis import experiments as ex
from atlas_balance.analysis.reproduce import reproduce


@pytest.fixture(scope="module")
def claims():
    return {c.key: c for c in reproduce()}


def test_every_claim_passes(claims):
    failed = [f"{c.key}: measured {c.measured} ({c.rule})" for c in claims.values() if not c.passed]
    assert not failed, failed
    assert len(claims) == 17


@pytest.mark.parametrize(
    "key, lo, hi",
    [
        ("ratio_q2_0", 0.3124, 0.3126),  # (1/3 + 1/2) / (4/3 + 1/3 + 1) = 0.3125 exactly
        ("ratio_q2_1.5", 0.20, 0.22),
        ("fit_Kg1", -20.0 * 1.05, -20.0 * 0.95),
        ("fit_Kg2", -4.8 * 1.05, -4.8 * 0.95),
        ("oscillation_slope", -0.30, -0.26),
        ("sliding_reach", 0.15, 0.45),
        ("sliding_converge", 2.5, 4.5),
    ],
)
def test_claim_values(claims, key, lo, hi):
    assert lo <= claims[key].measured <= hi


def test_ratio_closed_form(claims):
    assert claims["ratio_q2_0"].measured == pytest.approx((1 / 3 + 0.5) / (8 / 3), rel=1e-12)


def test_oscillation_slope_lies_in_the_inertia_ratio_range():
    """The fast-move slope is -M12/M11 evaluated over the swing (note, Figs 6-7)."""
    p = AcrobotParams.seed_example()
    e = ex.oscillation_experiment(p, coriolis=False)
    assert e.reversals >= 12
    lo, hi = e.ratio_range
    assert lo - 0.03 <= e.slope <= hi + 0.03


def test_pd_and_torque_laws_nearly_identical():
    p = AcrobotParams.seed_example()
    torque, pd = ex.sliding_mode_runs(p)
    d = ex.max_trajectory_difference(torque, pd)
    assert torque.status == pd.status == "balanced"
    assert d["max_abs_dq1"] < 0.005 and d["max_abs_dq2"] < 0.02


def test_switching_phases_in_order_and_lean_into_fall():
    p = AcrobotParams.seed_example()
    for sign in (1.0, -1.0):
        r = ex.switching_run(p, x0=(sign * 0.05, 0, 0, 0))
        assert r.status == "balanced"
        phases = [s["phase"] for s in ex.phase_states(r)]
        assert phases == ["lean", "freeze", "reverse", "freeze-2", "straighten", "catch"]
        states = {s["phase"]: s for s in ex.phase_states(r)}
        # first lean into the fall, then the opposite side (mirror symmetric)
        assert np.sign(states["freeze"]["q2"]) == sign
        assert np.sign(states["freeze-2"]["q2"]) == -sign


def test_claims_fail_for_a_different_robot():
    """The claims are measured, not restated: a heavier upper body breaks the 0.31 ratio."""
    p = AcrobotParams.seed_example().scaled(m2=2.0)
    c = {c.key: c for c in reproduce(p)}
    assert not c["ratio_q2_0"].passed
    assert math.isfinite(c["ratio_q2_0"].measured)
