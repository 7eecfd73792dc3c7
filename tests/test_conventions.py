"""One test per convention of docs/conventions.md (angles, zero pose, positive directions,
units, state order, and the sign each of the note's symbols has in the code; errata 1, 2, 8)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from atlas_balance import (
    angular_momentum,
    computed_torque,
    mass_matrix,
    displacement,
    fit_gravity_model,
    forward_dynamics,
    gravity_load,
    gravity_vector,
    linearized_gravity_model,
    make_controller,
    simulate,
)
from atlas_balance.controllers import linearize_upright
from atlas_balance.model.dynamics import displacement_rate_correction, inertia_ratio, link_points, potential_energy
from atlas_balance.model.gravity import equilibrium_q1
from atlas_balance.model.state_space import input_gain

REST = np.zeros(2)


# --- angles and zero pose ------------------------------------------------------------------
def test_zero_pose_is_upright(seed_params):
    pts = link_points(seed_params, [0.0, 0.0])
    np.testing.assert_allclose(pts["waist"], [0.0, seed_params.L1], atol=1e-15)
    np.testing.assert_allclose(pts["com2"], [0.0, seed_params.L1 + seed_params.Lc2], atol=1e-15)
    assert gravity_load(seed_params, [0.0, 0.0]) == 0.0
    np.testing.assert_array_equal(forward_dynamics(seed_params, [0.0, 0.0], REST, 0.0), [0.0, 0.0])
    # the potential energy is at its maximum there: upright is an unstable equilibrium
    q = np.random.default_rng(0).uniform(-0.5, 0.5, (200, 2))
    assert np.all(potential_energy(seed_params, q) < potential_energy(seed_params, [0.0, 0.0]))


def test_q1_absolute_leans_left_positive(seed_params):
    """q1 is link 1's absolute angle; positive puts the waist at lateral y = L1 sin q1 > 0, left."""
    for q1 in (0.1, 0.4):
        pts = link_points(seed_params, [q1, 0.0])
        np.testing.assert_allclose(pts["waist"], [seed_params.L1 * math.sin(q1), seed_params.L1 * math.cos(q1)])
        assert pts["waist"][0] > 0 and pts["com"][0] > 0


def test_q2_is_relative_to_link1(seed_params):
    q1, q2 = 0.2, -0.5
    pts = link_points(seed_params, [q1, q2])
    direction = (pts["com2"] - pts["waist"]) / seed_params.Lc2
    np.testing.assert_allclose(direction, [math.sin(q1 + q2), math.cos(q1 + q2)], atol=1e-15)
    # M, and so h and D's coefficients, depend on the relative angle q2 only
    assert angular_momentum(seed_params, [0.3, 0.4], [1.0, 0.0]) == angular_momentum(seed_params, [-0.9, 0.4], [1.0, 0.0])


# --- positive directions ----------------------------------------------------------------------
def test_leaning_left_gravity_accelerates_q1_positive(seed_params):
    """'Lean left and it falls left': at rest, no torque, q1 > 0 gives q1_ddot > 0."""
    for q1 in (0.02, 0.05, 0.3):
        assert forward_dynamics(seed_params, [q1, 0.0], REST, 0.0)[0] > 0
        assert forward_dynamics(seed_params, [-q1, 0.0], REST, 0.0)[0] < 0


def test_positive_waist_torque_accelerates_q2_positive_and_q1_negative(seed_params):
    qdd = forward_dynamics(seed_params, [0.0, 0.0], REST, 1.0)
    assert qdd[1] > 0 and qdd[0] < 0
    # the reaction ratio of a fast move is -M12/M11 (note, after eq. 9)
    assert qdd[0] / qdd[1] == pytest.approx(-inertia_ratio(seed_params, 0.0))


def test_fig2_raising_q2_from_an_equilibrium_makes_q1_fall_positive(seed_params):
    """Note, Fig 2: from a g(1) = 0 pose, a more positive (then frozen) q2 makes q1 accelerate
    positive: with joint 2 frozen, M11 q1_ddot = -g(1) (note, after eq. 6)."""
    for q2 in (-0.6, 0.0, 0.3, 1.0):
        q1 = float(equilibrium_q1(seed_params, q2))
        assert gravity_load(seed_params, [q1, q2]) == pytest.approx(0.0, abs=1e-12)
        q = np.array([q1, q2 + 0.01])
        frozen = computed_torque(seed_params, q, REST, 0.0)  # holds q2_ddot = 0
        qdd = forward_dynamics(seed_params, q, REST, frozen)
        assert qdd[1] == pytest.approx(0.0, abs=1e-12) and qdd[0] > 0
        m11 = mass_matrix(seed_params, q)[0, 0]
        assert m11 * qdd[0] == pytest.approx(-gravity_load(seed_params, q))
    # a waist bent left (q2 > 0) balances with the lower body leaning right (q1 < 0)
    assert equilibrium_q1(seed_params, 0.3) < 0


# --- units ---------------------------------------------------------------------------------
def test_si_units(seed_params):
    assert seed_params.g == 9.81  # m/s^2
    # d in N m: minus the weight moments (N times m) of both links about the ankle at unit lean
    assert seed_params.d == pytest.approx(-(1.0 * 9.81 * 0.5 + 1.0 * 9.81 * 1.0))
    assert gravity_load(seed_params, [math.pi / 2, 0.0]) == pytest.approx(seed_params.d + seed_params.e)


# --- state order -----------------------------------------------------------------------------
def test_state_order_q1_q2_q1dot_q2dot(seed_params):
    x0 = [0.01, 0.02, 0.03, 0.04]
    r = simulate(seed_params, make_controller("none", seed_params), x0, 0.01)
    np.testing.assert_array_equal(r.q[0], [0.01, 0.02])
    np.testing.assert_array_equal(r.qd[0], [0.03, 0.04])
    assert r.final_state.shape == (4,)
    A, _ = linearize_upright(seed_params)
    np.testing.assert_array_equal(A[:2, 2:], np.eye(2))  # d(q)/dt = (q1_dot, q2_dot)


# --- the note's symbols in the code ---------------------------------------------------------
def test_errata1_gravity_sign_upright_unstable(seed_params):
    p = seed_params
    assert p.d < 0 and p.e < 0
    q = np.array([0.3, -0.2])
    np.testing.assert_allclose(
        gravity_vector(p, q), [p.d * math.sin(0.3) + p.e * math.sin(0.1), p.e * math.sin(0.1)]
    )
    A, _ = linearize_upright(p)
    assert np.max(np.linalg.eigvals(A).real) > 0


def test_errata2_fig5_fit_and_positive_control_coefficients(seed_params):
    """Fig 5: g(1) ~ -20 q1 - 4.8 q2; the control state g = -g(1) has Kg1, Kg2 > 0."""
    fit = fit_gravity_model(seed_params)
    k1, k2 = fit.g1_coefficients
    assert k1 == pytest.approx(-20.0, rel=0.05) and k2 == pytest.approx(-4.8, rel=0.05)
    assert fit.model.Kg1 == -k1 > 0 and fit.model.Kg2 == -k2 > 0
    # "approximately +/- 5 N m" validity band
    assert fit.band == 5.0 and fit.band_max_error < 0.5
    c = make_controller("sliding-torque", seed_params)
    q = np.array([0.01, 0.02])
    c(0.0, q, REST)
    assert c.internals["g"] == pytest.approx(-gravity_load(seed_params, q), rel=0.05)


def test_b4_negative_at_upright_and_vanishes_near_1p23(seed_params):
    """Errata 2 and 8: b4 = Kg2 - Kg1 M12/M11 < 0 at upright; zero where M12/M11 = Kg2/Kg1.

    q2 = 1.231 rad is the root for the tangent gravity model (Kg2/Kg1 = e/(d+e) = 1/4); the
    least-squares fit used by the controllers (Kg2/Kg1 = 0.244) moves it to about 1.28 rad."""
    for grav, where, tol in ((linearized_gravity_model(seed_params), 1.23, 0.005),
                             (fit_gravity_model(seed_params).model, 1.28, 0.01)):
        a43, b4 = input_gain(seed_params, grav, 0.0)
        assert a43 > 0 and b4 < 0
        root = brentq(lambda x: input_gain(seed_params, grav, x)[1], 0.5, 1.5)
        assert root == pytest.approx(where, abs=tol)
        assert inertia_ratio(seed_params, root) == pytest.approx(grav.Kg2 / grav.Kg1)
        assert input_gain(seed_params, grav, 1.5)[1] > 0


def test_inertia_ratio_values_of_the_note(seed_params):
    """'The maximum ratio is 0.31 at q2 = 0 ... near 1.5 rad, the ratio is about 0.2.'"""
    assert inertia_ratio(seed_params, 0.0) == pytest.approx(0.3125, rel=1e-12)
    assert inertia_ratio(seed_params, 1.5) == pytest.approx(0.21, abs=0.005)
    q2 = np.linspace(-np.pi, np.pi, 101)
    assert np.max(inertia_ratio(seed_params, q2)) == pytest.approx(0.3125)


def test_h_D_and_d1_definitions(seed_params):
    p = seed_params
    m11, m12 = p.a + p.b + 2 * p.c * math.cos(0.4), p.b + p.c * math.cos(0.4)
    q, qd = np.array([0.1, 0.4]), np.array([0.5, -0.7])
    assert angular_momentum(p, q, qd) == pytest.approx(m11 * 0.5 + m12 * -0.7)  # eq. 5
    assert displacement(p, q) == pytest.approx(m11 * 0.1 + m12 * 0.4)  # eq. 10
    assert displacement_rate_correction(p, q, qd) == pytest.approx(-p.c * math.sin(0.4) * (2 * 0.1 + 0.4) * -0.7)
    # D(0) = M11 q1(0) > 0 for the note's initial state (Fig 8, state 0)
    assert displacement(p, [0.05, 0.0]) == pytest.approx((p.a + p.b + 2 * p.c) * 0.05)


def test_u_is_the_commanded_q2_ddot(seed_params):
    c = make_controller("sliding-torque", seed_params)
    q, qd = np.array([0.05, 0.1]), np.array([0.1, -0.2])
    cmd = c(0.0, q, qd)
    assert forward_dynamics(seed_params, q, qd, cmd.tau_ff)[1] == pytest.approx(c.internals["u"], rel=1e-9)


def test_lqr_is_u_equals_minus_K_x(seed_params):
    c = make_controller("lqr", seed_params)
    K = np.array(c.gains.K)
    x = np.array([0.02, 0.0, 0.0, 0.0])
    assert c(0.0, x[:2], x[2:]).tau_ff == pytest.approx(-K @ x)
    assert K[0] < 0  # leaning left (q1 > 0) commands a positive waist torque: lean into the fall


@pytest.mark.parametrize("name", ["sliding-torque", "sliding-pd"])
def test_sliding_mode_first_waist_motion_leans_into_the_fall(seed_params, name):
    """Note: 'The system begins by having link 2 rapidly lean into the fall' from q1 = 0.05."""
    r = simulate(seed_params, make_controller(name, seed_params), [0.05, 0.0, 0.0, 0.0], 0.3)
    assert r.internals["u"][0] > 0
    assert np.all(r.q[1:50, 1] > 0) and np.all(r.qd[1:50, 1] > 0)
    # q1 moves the opposite way while D stays positive and the gravity load reverses sign
    assert np.min(r.qd[1:50, 0]) < 0
    assert np.all(r.internals["D"][:50] > 0)
    assert np.min(gravity_load(seed_params, r.q)) < 0 < np.max(-gravity_load(seed_params, r.q))
    # and it mirrors for a lean to the right
    m = simulate(seed_params, make_controller(name, seed_params), [-0.05, 0.0, 0.0, 0.0], 0.3)
    np.testing.assert_allclose(m.q, -r.q, atol=1e-12)
