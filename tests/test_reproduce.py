"""Each claim of the design note, measured (regression numbers come last in this suite: the
mathematics is pinned in test_dynamics / test_state_space / test_conventions)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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


# the measured values the README states ("What the note's claims look like here"), to its
# rounding: much tighter than the claims' own acceptance rules (test_every_claim_passes), so a
# drift that still passes a rule fails here
README_VALUES = [
    ("ratio_q2_0", 0.3125, 1e-12),
    ("ratio_q2_1.5", 0.212, 5e-4),
    ("fit_Kg1", -19.3, 0.05),
    ("fit_Kg2", -4.72, 5e-3),
    ("oscillation_slope", -0.287, 5e-4),
    ("sliding_reach", 0.275, 1.5e-3),
    ("sliding_converge", 3.0, 0.05),
    ("pd_indistinguishable", 0.0054, 5e-5),
]


@pytest.mark.parametrize("key, value, tol", README_VALUES, ids=[k for k, _, _ in README_VALUES])
def test_claim_values_are_the_readmes(claims, key, value, tol):
    assert claims[key].measured == pytest.approx(value, abs=tol)


def test_claims_measure_what_they_name(claims):
    """Each measured value against its own independent computation: the inertia ratio from the
    mass matrix, the fit against the tangent slopes it must lie under (sin x < x on the fit box),
    the reach and settle times of the torque law's run, dh/dt = -g(1) to well under its rule."""
    from atlas_balance import mass_matrix

    p = AcrobotParams.seed_example()
    for key, q2 in (("ratio_q2_0", 0.0), ("ratio_q2_1.5", 1.5)):
        M = mass_matrix(p, [0.0, q2])
        assert claims[key].measured == pytest.approx(M[0, 1] / M[0, 0], rel=1e-12)
    assert p.d + p.e < claims["fit_Kg1"].measured < 0.95 * (p.d + p.e)
    assert p.e < claims["fit_Kg2"].measured < 0.9 * p.e
    torque, _ = ex.sliding_mode_runs(p)
    assert claims["sliding_reach"].measured == torque.reach_time
    assert claims["sliding_converge"].measured == torque.settle_time
    assert 0 < claims["dh_dt"].measured < 1e-4
    assert claims["lean_into_fall"].measured == 1.0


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


BANDS = st.sampled_from([(1e-3, 5e-3), (0.01, 0.05), (0.02, 0.02), (5e-4, 0.1)])


@settings(max_examples=12, deadline=None)
@given(q1=st.floats(-0.06, 0.06), q1d=st.floats(-0.1, 0.1), band=BANDS,
       name=st.sampled_from(["sliding-pd", "lqr"]), hold=st.sampled_from([0.5, 0.2]))
def test_time_into_band_is_the_status_rules_settle_time_for_that_band(q1, q1d, band, name, hold):
    """From a run in one band, the settle time in any other equals that of the same run
    simulated with the other band (the band moves no state: the trajectories are identical)."""
    import atlas_balance as ab

    p = AcrobotParams.seed_example()
    ctrl = ab.make_controller(name, p)
    x0 = (q1, 0.0, q1d, 0.0)
    run = ab.simulate(p, ctrl, x0, 3.0, settle_hold=hold)
    other = ab.simulate(p, ctrl, x0, 3.0, settle_hold=hold, settle_angle_tol=band[0], settle_rate_tol=band[1])
    np.testing.assert_array_equal(run.q, other.q)
    got = ex.time_into_band(run, *band)
    assert got == other.settle_time or (math.isnan(got) and math.isnan(other.settle_time))
    assert ex.time_into_band(run, run.options["settle_angle_tol"], run.options["settle_rate_tol"]) == run.settle_time \
        or math.isnan(run.settle_time)


def test_upright_1mrad_time_is_the_notes_convergence_band():
    p = AcrobotParams.seed_example()
    default_band = ex.sliding_mode_runs(p, options=ex.SimulationOptions())[1]
    note_band = ex.sliding_mode_runs(p)[1]
    assert ex.upright_1mrad_time(default_band) == note_band.settle_time > default_band.settle_time > 0
    decimated = ex.simulate(p, ex.make_controller("sliding-pd", p), ex.NOTE_X0, 6.0, record_every=10)
    with pytest.raises(ValueError, match="every control tick"):
        ex.upright_1mrad_time(decimated)
