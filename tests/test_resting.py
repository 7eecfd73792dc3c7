"""The least waist motion at rest behind a noisy lean (estimation.resting): the loop's exact
covariance against a simulation of it, the bound's scaling with the noise, that no LQR weights
and no other filter beat it, the share of settle windows never above what one instant allows,
and bad input named."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import atlas_balance as ab
from atlas_balance.errors import InputError
from atlas_balance.estimation import rest_bound
from atlas_balance.estimation import resting as RB

P = ab.AcrobotParams.seed_example()
DT = 1e-3


def _loop(noise=(1e-3, 1e-2), accel_sd=0.0, weights=(RB.EPS, RB.EPS, RB.EPS, 1.0), r=RB.EPS):
    Ad, Bd = RB.discrete_model(P, DT)
    W, R = RB.noise_covariances(*noise, accel_sd, DT)
    L, _ = RB.filter_gain(Ad, W, R)
    K = RB.lqr_gain(Ad, Bd, weights, r)
    return Ad, Bd, K, L, W, R


def test_the_discrete_model_is_the_linearised_acrobot_with_acceleration_input():
    """Ad, Bd against a fine Euler integration of M0 q_ddot + dG/dq q = [0, 1] tau with the waist
    acceleration prescribed (tau eliminated): the lean row of linearize_upright's model."""
    Ad, Bd = RB.discrete_model(P, DT)
    a, b, c, d, e = P.constants
    M0 = np.array([[a + b + 2 * c, b + c], [b + c, b]])
    x, u, n = np.array([0.01, -0.02, 0.03, 0.05]), 0.7, 20000
    y = x.copy()
    for _ in range(n):
        q1dd = -((d + e) * y[0] + e * y[1] + M0[0, 1] * u) / M0[0, 0]
        y = y + DT / n * np.array([y[2], y[3], q1dd, u])
    np.testing.assert_allclose(Ad @ x + Bd[:, 0] * u, y, rtol=1e-5, atol=1e-9)


def test_loop_covariance_equals_a_simulation_of_the_loop():
    Ad, Bd, K, L, W, R = _loop(weights=(1.0, 1.0, 1.0, 1.0), r=1e-2)
    Z = RB.loop_covariance(Ad, Bd, K, L, W, R)
    x = RB.simulate_loop(Ad, Bd, K, L, W, R, steps=400, runs=3000, seed=1, z0=Z)
    sd_sim = x[:, -1, :].std(axis=0)
    np.testing.assert_allclose(sd_sim, np.sqrt(np.diag(Z)[:4]), rtol=0.06)


def test_the_bound_scales_with_the_noise():
    """A linear loop driven by noise alone: twice the noise, twice the motion (the encoder's
    floor is far below both)."""
    one = rest_bound(P, 1e-3, 1e-2, search=False)
    two = rest_bound(P, 2e-3, 2e-2, search=False)
    assert two.waist_rate_sd == pytest.approx(2 * one.waist_rate_sd, rel=1e-3)
    assert two.estimate_sd[0] == pytest.approx(2 * one.estimate_sd[0], rel=1e-3)
    assert two.instant_share == pytest.approx(math.erf(0.05 / (math.sqrt(2) * two.waist_rate_sd)))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-4.0, 4.0), min_size=4, max_size=4), st.floats(-6.0, 1.0))
def test_no_lqr_stabiliser_behind_the_filter_moves_the_waist_less(logw, logr):
    bound = rest_bound(P, 1e-3, 1e-2, search=False).waist_rate_sd
    Ad, Bd, K, L, W, R = _loop(weights=tuple(10.0 ** np.array(logw)), r=10.0**logr)
    Z = RB.loop_covariance(Ad, Bd, K, L, W, R)
    assert math.sqrt(Z[3, 3]) >= bound * (1 - 1e-3)


@pytest.mark.parametrize("accel_sd", [1e-3, 1e-1])
def test_no_other_filter_moves_the_waist_less(accel_sd):
    """The least-variance controller behind a filter tuned for a different (wrong) process noise."""
    bound = rest_bound(P, 1e-3, 1e-2, search=False).waist_rate_sd
    Ad, Bd, K, _, W, R = _loop()
    L_other, _ = RB.filter_gain(Ad, RB.noise_covariances(1e-3, 1e-2, accel_sd, DT)[0], R)
    Z = RB.loop_covariance(Ad, Bd, K, L_other, W, R)
    assert math.sqrt(Z[3, 3]) > bound


def test_a_settle_window_is_never_likelier_than_one_instant():
    """The searched share of whole windows inside the band stays below the erf bound on one
    instant's waist rate (Monte Carlo error allowed), and falls as the noise grows."""
    low = rest_bound(P, 1e-3, 1e-2, windows=200)
    high = rest_bound(P, 6e-3, 6e-2, windows=200)
    for r in (low, high):
        se = math.sqrt(max(r.instant_share * (1 - r.instant_share), 1e-4) / r.windows)
        assert r.window_share <= r.instant_share + 3 * se
    assert high.window_share < low.window_share
    assert high.instant_share < 0.9 < low.window_share


def test_process_noise_only_raises_the_bound():
    assert rest_bound(P, 1e-3, 1e-2, accel_sd=1e-2, search=False).waist_rate_sd > \
        rest_bound(P, 1e-3, 1e-2, search=False).waist_rate_sd


@pytest.mark.parametrize("kw, name", [({"lean_noise": 0.0}, "lean_noise"), ({"lean_noise": math.nan}, "lean_noise"),
                                      ({"lean_rate_noise": -1.0}, "lean_rate_noise"),
                                      ({"control_dt": 0.0}, "control_dt"), ({"windows": 0}, "windows"),
                                      ({"rate_tol": math.inf}, "rate_tol")])
def test_bad_input_is_named(kw, name):
    args = {"lean_noise": 1e-3, "lean_rate_noise": 1e-2, **kw}
    with pytest.raises(InputError, match=name):
        rest_bound(P, **args)


@pytest.mark.slow
def test_atlas_cannot_rest_reliably_under_two_mrad_of_lean_noise(atlas_robot):
    """The claim docs/estimation.md makes of the estimator issue's noise target: on the Atlas v5
    acrobot, 2 mrad / 20 mrad/s of IMU noise leave no linear stabiliser the 90 % of settle windows
    the target asks (the waist rate is inside the band at one instant at most ~92 % of the time),
    while 1 mrad / 10 mrad/s leave room for it."""
    from atlas_balance.identification import identify

    p = identify(atlas_robot).params
    two = rest_bound(p, 2e-3, 2e-2, windows=600)
    assert two.instant_share < 0.95 and two.window_share < 0.75
    one = rest_bound(p, 1e-3, 1e-2, windows=600)
    assert one.window_share > 0.95


def test_the_result_is_strict_json():
    import json

    d = rest_bound(P, 1e-3, 1e-2, search=False).to_json()
    assert d["window_share"] is None and d["band"] == [0.01, 0.05, 0.05, 0.05]
    json.loads(json.dumps(d, allow_nan=False))
