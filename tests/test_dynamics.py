"""The broadcasting dynamics of eqs. 1-11 checked by identities that can fail for real:
M symmetric positive definite, c = C qd, g = grad V, the equation of motion, computed torque,
dh/dt = -g(1) (eq. 6), dD/dt (eq. 11) and energy conservation with zero torque."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from atlas_balance import (
    AcrobotParams,
    angular_momentum,
    computed_torque,
    coriolis_vector,
    displacement,
    displacement_rate,
    forward_dynamics,
    gravity_load,
    gravity_vector,
    make_controller,
    mass_matrix,
    simulate,
    total_energy,
)
from atlas_balance.model import dynamics as dyn
from atlas_balance.model.kernels import command_vector, plant_vector, rk4_step

RNG_SEED = 20240611


def random_states(n, seed=RNG_SEED, qspan=np.pi, wspan=4.0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-qspan, qspan, (n, 2))
    qd = rng.uniform(-wspan, wspan, (n, 2))
    tau = rng.uniform(-20.0, 20.0, n)
    return q, qd, tau


def random_params(n, seed=7):
    """Physically possible acrobots with widely varied mass properties."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        L1 = rng.uniform(0.2, 2.0)
        out.append(
            AcrobotParams(
                m1=rng.uniform(0.1, 50), m2=rng.uniform(0.1, 50), L1=L1, Lc1=rng.uniform(-0.5, 1.0) * L1,
                Lc2=rng.uniform(-0.5, 1.5), Ic1=rng.uniform(0, 5), Ic2=rng.uniform(0, 5),
            )
        )
    return out


@pytest.mark.parametrize("params", [AcrobotParams.seed_example(), *random_params(5)])
def test_mass_matrix_symmetric_positive_definite(params):
    q, _, _ = random_states(500)
    M = mass_matrix(params, q)
    assert M.shape == (500, 2, 2)
    np.testing.assert_array_equal(M, np.swapaxes(M, -1, -2))
    eig = np.linalg.eigvalsh(M)
    assert np.all(eig > 0)
    # det M = a b - c^2 cos^2 q2 >= a b - c^2 > 0 for any physical acrobot (Ic >= 0)
    assert np.all(np.linalg.det(M) >= params.a * params.b - params.c**2 - 1e-12)


def test_mass_matrix_entries_and_seed_values(seed_params):
    M0 = mass_matrix(seed_params, [0.0, 0.0])
    np.testing.assert_allclose(M0, [[8 / 3, 5 / 6], [5 / 6, 1 / 3]], rtol=1e-14)
    m11, m12, m22 = dyn.mass_matrix_entries(seed_params, 0.7)
    np.testing.assert_allclose(mass_matrix(seed_params, [0.3, 0.7]), [[m11, m12], [m12, m22]])


def test_coriolis_vector_is_C_times_qd(seed_params):
    q, qd, _ = random_states(200)
    C = dyn.coriolis_matrix(seed_params, q, qd)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", C, qd), coriolis_vector(seed_params, q, qd), atol=1e-12)


def test_coriolis_matrix_makes_Mdot_minus_2C_skew(seed_params):
    """The passivity property: xT (Mdot - 2C) x = 0, a check of C independent of c."""
    q, qd, _ = random_states(200)
    p = seed_params
    m12dot = -p.c * np.sin(q[:, 1]) * qd[:, 1]
    Mdot = np.zeros((200, 2, 2))
    Mdot[:, 0, 0] = 2 * m12dot
    Mdot[:, 0, 1] = Mdot[:, 1, 0] = m12dot
    N = Mdot - 2 * dyn.coriolis_matrix(p, q, qd)
    np.testing.assert_allclose(N + np.swapaxes(N, -1, -2), 0.0, atol=1e-12)


def test_gravity_vector_is_gradient_of_potential(seed_params):
    q, _, _ = random_states(100)
    eps = 1e-6
    for j in range(2):
        dq = np.zeros(2)
        dq[j] = eps
        fd = (dyn.potential_energy(seed_params, q + dq) - dyn.potential_energy(seed_params, q - dq)) / (2 * eps)
        np.testing.assert_allclose(fd, gravity_vector(seed_params, q)[:, j], atol=1e-7)
    np.testing.assert_array_equal(gravity_load(seed_params, q), gravity_vector(seed_params, q)[:, 0])


@pytest.mark.parametrize("params", [AcrobotParams.seed_example(), *random_params(3, seed=11)])
def test_forward_dynamics_solves_the_equation_of_motion(params):
    """M qdd + c + g = (0, tau2), eq. 7, on random states and torques."""
    q, qd, tau = random_states(300)
    qdd = forward_dynamics(params, q, qd, tau)
    lhs = np.einsum("nij,nj->ni", mass_matrix(params, q), qdd) + coriolis_vector(params, q, qd) + gravity_vector(params, q)
    scale = 1.0 + np.abs(tau) + np.abs(params.d) + params.c * 16
    np.testing.assert_allclose(lhs[:, 0] / scale, 0.0, atol=1e-12)
    np.testing.assert_allclose((lhs[:, 1] - tau) / scale, 0.0, atol=1e-12)


def test_forward_dynamics_broadcasts_over_batch_dims(seed_params):
    rng = np.random.default_rng(3)
    q = rng.uniform(-1, 1, (5, 7, 2))
    qd = rng.uniform(-1, 1, (5, 7, 2))
    tau = rng.uniform(-5, 5, (5, 7))
    out = forward_dynamics(seed_params, q, qd, tau)
    assert out.shape == (5, 7, 2)
    for i in (0, 4):
        for j in (0, 3, 6):
            np.testing.assert_allclose(out[i, j], forward_dynamics(seed_params, q[i, j], qd[i, j], tau[i, j]), rtol=1e-14)
    # a scalar torque broadcasts over the batch, a (N, 1, 2) state over (1, M, 2) rates
    np.testing.assert_allclose(forward_dynamics(seed_params, q, qd, 2.0), forward_dynamics(seed_params, q, qd, np.full((5, 7), 2.0)))
    out2 = forward_dynamics(seed_params, q[:, :1, :], qd[:1, :, :], tau)
    assert out2.shape == (5, 7, 2)
    np.testing.assert_allclose(out2[2, 5], forward_dynamics(seed_params, q[2, 0], qd[0, 5], tau[2, 5]), rtol=1e-14)
    assert angular_momentum(seed_params, q, qd).shape == (5, 7)
    assert displacement(seed_params, q).shape == (5, 7)
    assert mass_matrix(seed_params, q).shape == (5, 7, 2, 2)


def test_computed_torque_achieves_the_asked_q2_ddot(seed_params):
    q, qd, _ = random_states(400)
    want = np.random.default_rng(5).uniform(-200, 200, 400)
    tau = computed_torque(seed_params, q, qd, want)
    got = forward_dynamics(seed_params, q, qd, tau)[:, 1]
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-9)
    beta, minv22 = dyn.acceleration_bias(seed_params, q, qd)
    np.testing.assert_allclose(forward_dynamics(seed_params, q, qd, 0.0)[:, 1], beta, atol=1e-11)
    np.testing.assert_allclose(np.linalg.inv(mass_matrix(seed_params, q))[:, 1, 1], minv22, rtol=1e-12)


def test_momentum_and_displacement_definitions(seed_params):
    q, qd, _ = random_states(50)
    M = mass_matrix(seed_params, q)
    np.testing.assert_allclose(angular_momentum(seed_params, q, qd), M[:, 0, 0] * qd[:, 0] + M[:, 0, 1] * qd[:, 1])
    np.testing.assert_allclose(displacement(seed_params, q), M[:, 0, 0] * q[:, 0] + M[:, 0, 1] * q[:, 1])
    d1 = dyn.displacement_rate_correction(seed_params, q, qd)
    np.testing.assert_allclose(d1, -seed_params.c * np.sin(q[:, 1]) * (2 * q[:, 0] + q[:, 1]) * qd[:, 1])


def _rhs(params, tau_of_t):
    def f(t, y):
        a = forward_dynamics(params, y[:2], y[2:], tau_of_t(t, y))
        return [y[2], y[3], a[0], a[1]]

    return f


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dh_dt_is_minus_g1_and_eq11_along_trajectories(seed_params, seed):
    """Along a trajectory under an arbitrary (here: random sinusoidal) waist torque, the
    numerical derivative of h matches -g(1) (eq. 6) and that of D matches eq. 11."""
    rng = np.random.default_rng(seed)
    amp, w, ph = rng.uniform(2, 10), rng.uniform(3, 20), rng.uniform(0, 6)
    x0 = np.concatenate([rng.uniform(-0.3, 0.3, 2), rng.uniform(-1, 1, 2)])
    sol = solve_ivp(_rhs(seed_params, lambda t, y: amp * np.sin(w * t + ph) - 5 * y[1]), (0, 1.0), x0,
                    method="DOP853", rtol=1e-13, atol=1e-13, dense_output=True)
    t = np.linspace(0.05, 0.95, 91)
    eps = 2e-5
    xp, xm, x = sol.sol(t + eps).T, sol.sol(t - eps).T, sol.sol(t).T
    h = lambda X: angular_momentum(seed_params, X[:, :2], X[:, 2:])
    D = lambda X: displacement(seed_params, X[:, :2])
    dh = (h(xp) - h(xm)) / (2 * eps)
    dD = (D(xp) - D(xm)) / (2 * eps)
    # (central difference of the dense output: ~1e-6 error; a wrong sign or a missing term is O(1))
    np.testing.assert_allclose(dh, -gravity_load(seed_params, x[:, :2]), atol=2e-5)
    np.testing.assert_allclose(dD, displacement_rate(seed_params, x[:, :2], x[:, 2:]), atol=2e-5)
    # dD/dt differs from h where the waist moves (the d1 term of eq. 11 is not negligible here)
    assert np.max(np.abs(dD - h(x))) > 100 * 2e-5
    # and the torque really did something: h is not simply conserved
    assert np.ptp(h(x)) > 0.05


def test_dh_dt_is_minus_g1_along_a_closed_loop_simulation(seed_params):
    """Same identity on the recorded run of simulate() (sliding-mode PD servo torques)."""
    r = simulate(seed_params, make_controller("sliding-pd", seed_params), [0.05, 0, 0, 0], 1.0)
    h = angular_momentum(seed_params, r.q, r.qd)
    dt = r.t[1] - r.t[0]
    dh = (h[2:] - h[:-2]) / (2 * dt)
    g1 = gravity_load(seed_params, r.q[1:-1])
    # central difference of a 1 kHz record: error ~ dt^2 h''' / 6
    np.testing.assert_allclose(dh, -g1, atol=5e-3 * np.max(np.abs(g1)))
    # the controller's recorded h is the same quantity
    np.testing.assert_allclose(r.internals["h"], h, rtol=1e-12, atol=1e-12)


def _rk4_energy_drift(params, x0, T, dt):
    plant = plant_vector(params)
    cmd = command_vector()
    s = np.array(x0, dtype=float)
    e0 = total_energy(params, s[:2], s[2:])
    for _ in range(int(round(T / dt))):
        rk4_step(plant, cmd, s, dt)
    return abs(total_energy(params, s[:2], s[2:]) - e0)


def test_energy_conserved_with_zero_torque_drift_at_rk4_order(seed_params):
    x0 = [2.5, -1.0, 1.0, -2.0]  # a large, energetic swing
    errs = [_rk4_energy_drift(seed_params, x0, 2.0, dt) for dt in (0.02, 0.01, 0.005)]
    assert errs[-1] < 1e-6
    # at least fourth order: halving the step divides the drift by >= ~16 (2^3.5 allowed for
    # noise; for this chaotic swing the energy drift in fact falls ~32x, a cancellation of RK4's
    # leading energy-error term). A first-order (Euler) slip would give ~2x.
    for coarse, fine in zip(errs, errs[1:]):
        assert coarse / fine > 2**3.5, errs


def test_energy_conserved_by_passive_simulation(seed_params):
    r = simulate(seed_params, make_controller("none", seed_params), [0.05, 0.2, 0.0, -0.3], 1.0)
    E = total_energy(seed_params, r.q, r.qd)
    assert np.ptp(E) < 1e-9 * (1 + abs(E[0]))
    assert np.all(r.tau2 == 0.0)
