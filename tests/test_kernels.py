"""Every compiled scalar kernel against the plain broadcasting reference of model/dynamics.py."""

from __future__ import annotations


import numpy as np
import pytest

from atlas_balance import AcrobotParams, computed_torque, fit_gravity_model, forward_dynamics, make_controller
from atlas_balance.controllers import kernels as CK
from atlas_balance.controllers import sliding_mode as SM
from atlas_balance.controllers.base import controller_model
from atlas_balance.model import kernels as MK
from atlas_balance.model.state_space import input_gain, transformed_state


def random_cases(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (n, 2)), rng.uniform(-5, 5, (n, 2)), rng.uniform(-30, 30, n)


PARAMS = [
    AcrobotParams.seed_example(),
    AcrobotParams(m1=60.0, m2=45.0, L1=0.9, Lc1=0.55, Lc2=0.35, Ic1=4.0, Ic2=2.5),
]


@pytest.mark.parametrize("params", PARAMS)
def test_accel_matches_forward_dynamics(params):
    plant = MK.plant_vector(params)
    q, qd, tau = random_cases(200)
    ref = forward_dynamics(params, q, qd, tau)
    got = np.array([MK.accel(plant, *q[i], *qd[i], tau[i]) for i in range(200)])
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_accel_without_coriolis_and_with_friction(seed_params):
    q, qd, tau = random_cases(50, seed=1)
    p0 = MK.plant_vector(seed_params, coriolis=False)
    ref0 = forward_dynamics(seed_params, q, np.zeros_like(qd), tau)  # Coriolis terms dropped
    got0 = np.array([MK.accel(p0, *q[i], *qd[i], tau[i]) for i in range(50)])
    np.testing.assert_allclose(got0, ref0, rtol=1e-12, atol=1e-12)
    pf = MK.plant_vector(seed_params, viscous=0.7, coulomb=1.5, coulomb_eps=0.01)
    tau_eff = tau - 0.7 * qd[:, 1] - 1.5 * np.tanh(qd[:, 1] / 0.01)
    ref = forward_dynamics(seed_params, q, qd, tau_eff)
    got = np.array([MK.accel(pf, *q[i], *qd[i], tau[i]) for i in range(50)])
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_servo_torque_law_and_saturation(seed_params):
    plant = MK.plant_vector(seed_params, tau_max=10.0)
    cmd = MK.command_vector(1.0, 0.2, -0.1, 50.0, 3.0)
    tau = 1.0 + 50.0 * (0.2 - 0.1) + 3.0 * (-0.1 - 0.5)
    assert MK.servo_torque(plant, cmd, 0.1, 0.5) == pytest.approx(tau)
    assert MK.servo_torque(plant, cmd, -5.0, 0.0) == 10.0
    assert MK.servo_torque(plant, cmd, 5.0, 0.0) == -10.0
    assert MK.servo_torque(MK.plant_vector(seed_params), cmd, -5.0, 0.0) == pytest.approx(1.0 + 50 * 5.2 - 0.3)


def _rk4_reference(params, cmd, tau_max, s, dt):
    """Textbook RK4 on y = (q, qd) with the servo torque evaluated at every stage."""

    def f(y):
        tau = np.clip(cmd[0] + cmd[3] * (cmd[1] - y[1]) + cmd[4] * (cmd[2] - y[3]), -tau_max, tau_max)
        a = forward_dynamics(params, y[:2], y[2:], tau)
        return np.array([y[2], y[3], a[0], a[1]])

    k1 = f(s)
    k2 = f(s + 0.5 * dt * k1)
    k3 = f(s + 0.5 * dt * k2)
    k4 = f(s + dt * k3)
    return s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@pytest.mark.parametrize("params", PARAMS)
def test_rk4_step_matches_a_textbook_rk4(params):
    rng = np.random.default_rng(2)
    plant = MK.plant_vector(params, tau_max=25.0)
    for _ in range(50):
        s = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-3, 3, 2)])
        cmd = MK.command_vector(rng.uniform(-10, 10), rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0, 300), rng.uniform(0, 30))
        ref = _rk4_reference(params, cmd, 25.0, s.copy(), 2.5e-4)
        got = s.copy()
        tau0 = MK.rk4_step(plant, cmd, got, 2.5e-4)
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-13)
        assert tau0 == pytest.approx(MK.servo_torque(plant, cmd, s[1], s[3]))


def test_advance_is_n_rk4_steps(seed_params):
    plant = MK.plant_vector(seed_params)
    cmd = MK.command_vector(2.0, 0.1, 0.0, 100.0, 5.0)
    s0 = np.array([0.05, 0.0, 0.1, -0.2])
    a = s0.copy()
    MK.advance(plant, cmd, a, 1e-4, 7)
    b = s0.copy()
    for _ in range(7):
        MK.rk4_step(plant, cmd, b, 1e-4)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("params", PARAMS)
def test_control_computed_torque_matches_dynamics(params):
    cm, _ = controller_model(params)
    q, qd, _ = random_cases(200, seed=3)
    u = np.random.default_rng(4).uniform(-100, 100, 200)
    ref = computed_torque(params, q, qd, u)
    got = np.array([CK.computed_torque(cm, *q[i], *qd[i], u[i]) for i in range(200)])
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-10)


def test_sliding_kernel_internals_match_the_state_space_module(seed_params):
    grav = fit_gravity_model(seed_params).model
    cm, _ = controller_model(seed_params, grav)
    lam, uhat, slin = 4.0, 100.0, 10.0
    gains = make_controller("sliding-torque", seed_params, lam=lam, uhat=uhat, sigma_lin=slin).gain_vector
    rng = np.random.default_rng(5)
    out = np.zeros(CK.N_OUT)
    for _ in range(100):
        q = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.6, 0.6)])
        qd = rng.uniform(-1, 1, 2)
        u = SM.sliding_mode_u(cm, gains, *q, *qd, out)
        x = transformed_state(seed_params, grav, q, qd)
        np.testing.assert_allclose(out[[CK.OUT_D, CK.OUT_H, CK.OUT_G, CK.OUT_G_DOT]], x, rtol=1e-12, atol=1e-12)
        sigma = np.dot([lam**3, 3 * lam**2, 3 * lam, 1.0], x)  # eq. 20
        assert out[CK.OUT_SIGMA] == pytest.approx(sigma, rel=1e-12, abs=1e-12)
        a43, b4 = input_gain(seed_params, grav, q[1])
        assert out[CK.OUT_B4] == pytest.approx(b4, rel=1e-12)
        assert out[CK.OUT_U] == u
        # eq. 26 written out from the note
        c = seed_params.c
        m11 = seed_params.a + seed_params.b + 2 * c * np.cos(q[1])
        d1 = -c * np.sin(q[1]) * (2 * q[0] + q[1]) * qd[1]
        c1 = -c * np.sin(q[1]) * (2 * qd[0] * qd[1] + qd[1] ** 2)
        d4 = -(grav.Kg1 / m11) * c1
        D, h, g, gd = x
        unom = -lam**3 * (h + d1) / b4 - (a43 + 3 * lam**2) * g / b4 - 3 * lam * gd / b4 - d4 / b4
        want = unom - uhat * np.clip(sigma / slin, -1, 1) * np.sign(b4)
        assert u == pytest.approx(want, rel=1e-10, abs=1e-9)


def test_sliding_torque_step_outputs_computed_torque(seed_params):
    ctrl = make_controller("sliding-torque", seed_params)
    law, cm, gains = ctrl.kernel
    cs = np.zeros(CK.N_CSTATE)
    out = np.zeros(CK.N_OUT)
    q, qd = np.array([0.05, 0.1]), np.array([0.2, -0.3])
    CK.kernel_step(law.functions[0], cm, gains, cs, 0.0, 1e-3, *q, *qd, out)
    assert out[CK.OUT_TAU_FF] == pytest.approx(computed_torque(seed_params, q, qd, out[CK.OUT_U]), rel=1e-12)
    np.testing.assert_array_equal(out[CK.OUT_Q2_REF:MK.N_CMD], 0.0)  # no PD set-point, no ankle command
    # and that torque, applied to the true plant, produces q2_ddot = u
    assert forward_dynamics(seed_params, q, qd, out[CK.OUT_TAU_FF])[1] == pytest.approx(out[CK.OUT_U], rel=1e-10)


def test_sliding_u_max_saturates(seed_params):
    cm, _ = controller_model(seed_params)
    gains = make_controller("sliding-torque", seed_params, u_max=3.0).gain_vector
    out = np.zeros(CK.N_OUT)
    u = SM.sliding_mode_u(cm, gains, 0.1, 0.0, 0.0, 0.0, out)
    assert abs(u) == 3.0


def test_waist_friction_only_dissipates_energy(seed_params):
    """With zero commanded torque, viscous and Coulomb waist friction never add energy."""
    from atlas_balance import total_energy

    plant = MK.plant_vector(seed_params, viscous=0.5, coulomb=0.3, coulomb_eps=0.01)
    cmd = MK.command_vector()
    s = np.array([2.5, -1.0, 1.0, -2.0])
    E = [total_energy(seed_params, s[:2], s[2:])]
    for _ in range(2000):
        MK.rk4_step(plant, cmd, s, 1e-3)
        E.append(total_energy(seed_params, s[:2], s[2:]))
    dE = np.diff(E)
    assert np.all(dE <= 1e-9) and E[-1] < E[0] - 0.1


def test_data_pointer_is_the_arrays_own_memory():
    """The laws get their arrays through data_pointer (no reference taken): the pointer must be
    the array's first element, writes through it land in the array, and an array it cannot
    describe (not float64, not C-contiguous) is refused at compile time, not misread."""
    import numba
    from numba import carray

    @numba.njit
    def write_through(a, i, v):
        carray(CK.data_pointer(a), a.shape)[i] = v
        return carray(CK.data_pointer(a), a.shape)[0]

    a = np.arange(5.0)
    assert write_through(a, 3, -7.5) == 0.0
    np.testing.assert_array_equal(a, [0.0, 1.0, 2.0, -7.5, 4.0])
    with pytest.raises(numba.TypingError):
        write_through(np.arange(5), 0, 1.0)  # int64
    with pytest.raises(numba.TypingError):
        write_through(np.zeros(10)[::2], 0, 1.0)  # strided
