"""The transformed state x = [D, h, g, g_dot] and its model x_dot = A x + d + B u (eqs. 12-17),
checked against a finite difference of x along the TRUE dynamics driven so that q2_ddot = u."""

from __future__ import annotations

import numpy as np
import pytest

from atlas_balance import computed_torque, fit_gravity_model, forward_dynamics, gravity_load, linearized_gravity_model
from atlas_balance.model.dynamics import angular_momentum, mass_matrix_entries
from atlas_balance.model.state_space import (
    input_gain,
    linear_system,
    nonlinear_terms,
    transformed_state,
    transformed_state_rate,
)


@pytest.fixture
def gravity(seed_params):
    return fit_gravity_model(seed_params).model


def small_states(n, seed=0, qmax=(0.1, 0.6), wmax=1.0):
    rng = np.random.default_rng(seed)
    q = np.stack([rng.uniform(-qmax[0], qmax[0], n), rng.uniform(-qmax[1], qmax[1], n)], axis=-1)
    qd = rng.uniform(-wmax, wmax, (n, 2))
    u = rng.uniform(-50, 50, n)
    return q, qd, u


def fd_rate(params, gravity, q, qd, u, eps=1e-6):
    """d/dt of transformed_state along the true dynamics under tau2 = computed_torque(u)."""
    tau = computed_torque(params, q, qd, u)
    qdd = forward_dynamics(params, q, qd, tau)
    np.testing.assert_allclose(qdd[..., 1], u, rtol=1e-9, atol=1e-9)
    xp = transformed_state(params, gravity, q + eps * qd, qd + eps * qdd)
    xm = transformed_state(params, gravity, q - eps * qd, qd - eps * qdd)
    return (xp - xm) / (2 * eps)


def test_transformed_state_components(seed_params, gravity):
    q, qd, _ = small_states(20)
    x = transformed_state(seed_params, gravity, q, qd)
    assert x.shape == (20, 4)
    m11, m12, _ = mass_matrix_entries(seed_params, q[:, 1])
    np.testing.assert_allclose(x[:, 0], m11 * q[:, 0] + m12 * q[:, 1])
    np.testing.assert_allclose(x[:, 1], m11 * qd[:, 0] + m12 * qd[:, 1])
    np.testing.assert_allclose(x[:, 2], gravity.Kg1 * q[:, 0] + gravity.Kg2 * q[:, 1])
    np.testing.assert_allclose(x[:, 3], gravity.Kg1 * qd[:, 0] + gravity.Kg2 * qd[:, 1])


def test_exact_rows_of_eq16_match_the_true_system(seed_params, gravity):
    """Rows D (dD/dt = h + d1) and g (dg/dt = g_dot) are identities: exact at any state."""
    q, qd, u = small_states(300, seed=1, qmax=(1.0, 1.5), wmax=3.0)
    fd = fd_rate(seed_params, gravity, q, qd, u)
    model = transformed_state_rate(seed_params, gravity, q, qd, u)
    np.testing.assert_allclose(model[:, 0], fd[:, 0], atol=1e-7)
    np.testing.assert_allclose(model[:, 2], fd[:, 2], atol=1e-7)


def test_model_rows_differ_from_truth_only_by_the_gravity_fit_error(seed_params, gravity):
    """Rows h and g_dot use the linear g in place of the true -g(1): the difference is exactly the
    fit error e = g_lin - (-g(1)) in the h row and (Kg1/M11) e in the g_dot row."""
    q, qd, u = small_states(300, seed=2, qmax=(1.0, 1.5), wmax=3.0)
    fd = fd_rate(seed_params, gravity, q, qd, u)
    model = transformed_state_rate(seed_params, gravity, q, qd, u)
    fit_err = gravity.load(q) + gravity_load(seed_params, q)
    m11, _, _ = mass_matrix_entries(seed_params, q[:, 1])
    np.testing.assert_allclose(model[:, 1] - fd[:, 1], fit_err, atol=1e-7)
    np.testing.assert_allclose(model[:, 3] - fd[:, 3], gravity.Kg1 / m11 * fit_err, atol=1e-6)


def test_linear_model_matches_true_system_at_small_angles(seed_params, gravity):
    """Within the fit box the whole eq. 16/17 model matches the true x_dot to the fit accuracy."""
    q, qd, u = small_states(300, seed=3, qmax=(0.1, 0.6), wmax=1.0)
    fd = fd_rate(seed_params, gravity, q, qd, u)
    model = transformed_state_rate(seed_params, gravity, q, qd, u)
    fit = fit_gravity_model(seed_params)
    m11_min = mass_matrix_entries(seed_params, 0.6)[0]
    np.testing.assert_allclose(model[:, 1], fd[:, 1], atol=fit.max_error * 1.01)
    np.testing.assert_allclose(model[:, 3], fd[:, 3], atol=gravity.Kg1 / m11_min * fit.max_error * 1.01)
    # the fit error is small against the size of the terms: the model is informative
    assert fit.max_error < 0.05 * np.max(np.abs(fd[:, 1]))


def test_h_row_is_exact_with_the_true_gravity(seed_params):
    """dh/dt = -g(1) exactly (eq. 6), whatever the waist does."""
    q, qd, u = small_states(300, seed=4, qmax=(1.2, 2.0), wmax=4.0)
    tau = computed_torque(seed_params, q, qd, u)
    qdd = forward_dynamics(seed_params, q, qd, tau)
    eps = 1e-6
    hp = angular_momentum(seed_params, q + eps * qd, qd + eps * qdd)
    hm = angular_momentum(seed_params, q - eps * qd, qd - eps * qdd)
    np.testing.assert_allclose((hp - hm) / (2 * eps), -gravity_load(seed_params, q), atol=1e-7)


def test_eq16_with_the_tangent_gravity_model_is_exact_to_first_order(seed_params):
    """With the upright tangent model (Kg = -dg(1)/dq at 0) the h-row error is the remainder
    sin x - x, cubic in the angles: halving the angles divides it by ~8."""
    grav = linearized_gravity_model(seed_params)
    errs = []
    for scale in (0.2, 0.1, 0.05):
        q, qd, u = small_states(100, seed=5, qmax=(scale, scale), wmax=scale)
        d = transformed_state_rate(seed_params, grav, q, qd, u) - fd_rate(seed_params, grav, q, qd, u)
        errs.append(np.max(np.abs(d[:, 1])))
    assert errs[0] / errs[1] > 6 and errs[1] / errs[2] > 6, errs


def test_linear_system_structure_errata4(seed_params, gravity):
    A, B = linear_system(seed_params, gravity)
    a43, b4 = input_gain(seed_params, gravity, 0.0)
    expect = np.zeros((4, 4))
    expect[0, 1] = expect[1, 2] = expect[2, 3] = 1.0
    expect[3, 2] = a43
    np.testing.assert_array_equal(A, expect)
    np.testing.assert_array_equal(B, [0, 0, 0, b4])
    m11, m12, _ = mass_matrix_entries(seed_params, 0.0)
    assert a43 == pytest.approx(gravity.Kg1 / m11)
    assert b4 == pytest.approx(gravity.Kg2 - gravity.Kg1 * m12 / m11)
    # controllable at upright (b4 != 0): rank 4 controllability matrix
    C = np.column_stack([np.linalg.matrix_power(A, k) @ B for k in range(4)])
    assert np.linalg.matrix_rank(C) == 4


def test_nonlinear_terms_vanish_at_rest_and_match_eq16(seed_params, gravity):
    q, qd, _ = small_states(50, seed=6)
    d1, d4 = nonlinear_terms(seed_params, gravity, q, np.zeros_like(qd))
    np.testing.assert_array_equal(d1, 0.0)
    np.testing.assert_array_equal(d4, 0.0)
    d1, d4 = nonlinear_terms(seed_params, gravity, q, qd)
    m11, _, _ = mass_matrix_entries(seed_params, q[:, 1])
    s2 = np.sin(q[:, 1])
    c = seed_params.c
    np.testing.assert_allclose(d1, -c * s2 * (2 * q[:, 0] + q[:, 1]) * qd[:, 1])
    # d4 = (Kg1/M11) m2 L1 Lc2 sin q2 (2 qd1 qd2 + qd2^2)  (note, after eq. 16)
    np.testing.assert_allclose(d4, gravity.Kg1 / m11 * c * s2 * (2 * qd[:, 0] * qd[:, 1] + qd[:, 1] ** 2))
