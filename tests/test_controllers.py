"""Controllers: the one interface, gain validation, the PD set-point integrator (eqs. 27-28),
the sliding reaching condition sigma * sigma_dot < 0 (eqs. 23-26) on the TRUE dynamics, LQR's
u = -K x."""

from __future__ import annotations

import math

import numpy as np
import pytest

from atlas_balance import computed_torque, fit_gravity_model, forward_dynamics, make_controller
from atlas_balance.controllers import (
    Command,
    JointCommand,
    names,
    specs,
    GainError,
    LQRGains,
    SlidingModeGains,
    SlidingModeTorque,
    SwitchingGains,
    UnknownControllerError,
    linearize_upright,
    lqr_gain,
)
from atlas_balance.errors import InputError
from atlas_balance.model.state_space import transformed_state

NAMES = list(names(balance=None))


@pytest.mark.parametrize("spec", specs(), ids=lambda s: s.name)
def test_registry_entry_is_consistent(seed_params, spec):
    """Each registered controller builds from its entry; its gains dataclass documents every
    user gain (unit and help, which the command line turns into flags); its kernel's gain
    layout names module index constants G_<NAME> equal to their position."""
    import importlib

    c = spec.make(seed_params)
    assert type(c) is spec.cls
    for f in spec.gain_fields():
        assert f.metadata.get("unit") and f.metadata.get("help"), f"{spec.name}: gain {f.name} lacks unit/help"
    mod = importlib.import_module(spec.cls.__module__)
    for i, n in enumerate(spec.gain_layout):
        const = getattr(mod, "G_" + n.upper(), None)
        if const is not None:
            assert const == i, f"{spec.name}: G_{n.upper()} = {const}, layout position {i}"
    named = c.kernel_gains() if spec.compiled else {}
    assert list(c.gain_vector[: len(spec.gain_layout)]) == [named[n] for n in spec.gain_layout]


@pytest.mark.parametrize("name", NAMES)
def test_one_interface(seed_params, name):
    c = make_controller(name, seed_params)
    c.reset(0.0, [0.05, 0.0], [0.0, 0.0], 1e-3)
    cmd = c(0.0, np.array([0.05, 0.0]), np.array([0.0, 0.0]))
    assert isinstance(cmd, Command) and cmd.ankle == JointCommand()
    assert all(math.isfinite(v) for v in cmd.waist)
    assert set(c.internals) == {"sigma", "D", "h", "g", "g_dot", "u", "phase", "b4"}
    d = c.describe()
    assert d["controller"] == name and d["model_params"] == seed_params.to_dict()
    # reset restarts a run: after any history, reset and the same measurements give the same
    # commands as a fresh controller's; a controller declared stateless ignores its history
    fresh = make_controller(name, seed_params)
    fresh.reset(0.0, [0.05, 0.0], [0.0, 0.0], 1e-3)
    first = fresh(0.0, np.array([0.05, 0.0]), np.array([0.0, 0.0]))
    rng = np.random.default_rng(7)
    for k in range(1, 300):
        c(k * 1e-3, rng.uniform(-0.3, 0.3, 2), rng.uniform(-2.0, 2.0, 2))
    q, qd = np.array([0.04, 0.1]), np.array([0.2, -0.1])
    if not c.stateful:
        assert c(0.3, q, qd) == make_controller(name, seed_params)(0.3, q, qd), name
    c.reset(0.0, [0.05, 0.0], [0.0, 0.0], 1e-3)
    assert c(0.0, np.array([0.05, 0.0]), np.array([0.0, 0.0])) == first, name


def test_passive_commands_nothing(seed_params):
    c = make_controller("none", seed_params)
    c.reset(0.0, [0.3, 0.2], [1.0, -1.0], 1e-3)
    assert tuple(c(0.0, [0.3, 0.2], [1.0, -1.0]).waist) == (0.0, 0.0, 0.0, 0.0, 0.0)


def test_command_torque_law_and_saturation():
    cmd = Command(1.0, 0.5, 0.1, 100.0, 10.0)
    assert cmd.torque(0.4, 0.0) == pytest.approx(1.0 + 10.0 + 1.0)
    assert cmd.torque(-10.0, 0.0, tau_max=20.0) == 20.0
    assert cmd.torque(10.0, 0.0, tau_max=20.0) == -20.0


def test_unknown_controller_and_gains(seed_params):
    with pytest.raises(UnknownControllerError, match="'pid'"):
        make_controller("pid", seed_params)
    with pytest.raises(GainError, match="kq"):
        make_controller("sliding-pd", seed_params, kq=3.0)
    with pytest.raises(GainError, match="none"):
        make_controller("none", seed_params, lam=3.0)
    assert issubclass(GainError, InputError) and issubclass(UnknownControllerError, InputError)


@pytest.mark.parametrize(
    "cls, kwargs, name",
    [
        (SlidingModeGains, {"lam": 0.0}, "lam"),
        (SlidingModeGains, {"lam": -1.0}, "lam"),
        (SlidingModeGains, {"lam": math.nan}, "lam"),
        (SlidingModeGains, {"uhat": -1.0}, "uhat"),
        (SlidingModeGains, {"sigma_lin": 0.0}, "sigma_lin"),
        (SlidingModeGains, {"sigma_lin": math.inf}, "sigma_lin"),
        (SlidingModeGains, {"u_max": -1.0}, "u_max"),
        (SlidingModeGains, {"v_max": math.nan}, "v_max"),
        (SlidingModeGains, {"kp": -5.0}, "kp"),
        (SlidingModeGains, {"kv": math.inf}, "kv"),
        (LQRGains, {"Q": (1.0, 2.0, 3.0)}, "Q"),
        (LQRGains, {"Q": (1.0, -2.0, 3.0, 4.0)}, "Q"),
        (LQRGains, {"R": 0.0}, "R"),
        (LQRGains, {"R": math.nan}, "R"),
        (SwitchingGains, {"q2a": 0.0}, "q2a"),
        (SwitchingGains, {"wn": -25.0}, "wn"),
        (SwitchingGains, {"catch_R": -1.0}, "R"),
    ],
)
def test_bad_gains_raise_gain_error_naming_the_gain(cls, kwargs, name):
    with pytest.raises(GainError, match=name):
        cls(**kwargs)


def test_sliding_torque_is_stateless(seed_params):
    c = make_controller("sliding-torque", seed_params)
    assert not c.stateful and make_controller("sliding-pd", seed_params).stateful
    c.reset(0.0, [0.05, 0.0], [0.0, 0.0], 1e-3)
    q, qd = np.array([0.04, 0.1]), np.array([0.2, -0.1])
    a = c(0.0, q, qd)
    c(0.001, [0.3, -0.2], [1.0, 1.0])
    assert c(0.002, q, qd) == a


def test_pd_setpoint_integrator_eqs_27_28(seed_params):
    """q2d_cmd starts at the measured q2_dot and integrates u; q2_cmd starts at the measured q2
    and integrates q2d_cmd (semi-implicit Euler at the control period, as in the note's listing)."""
    dt = 2e-3
    pd = make_controller("sliding-pd", seed_params)
    tq = make_controller("sliding-torque", seed_params)
    q0, qd0 = np.array([0.05, 0.1]), np.array([0.0, -0.3])
    pd.reset(0.0, q0, qd0, dt)
    rng = np.random.default_rng(0)
    q2d_cmd, q2_cmd = qd0[1], q0[1]
    for k in range(20):
        q = q0 + rng.normal(0, 0.01, 2)
        qd = qd0 + rng.normal(0, 0.1, 2)
        cmd = pd(k * dt, q, qd)
        u = pd.internals["u"]
        tq(k * dt, q, qd)
        assert u == pytest.approx(tq.internals["u"], rel=1e-12)  # the same eq. 26 law
        q2d_cmd += u * dt
        q2_cmd += q2d_cmd * dt
        assert cmd.q2d_ref == pytest.approx(q2d_cmd, rel=1e-12, abs=1e-12)
        assert cmd.q2_ref == pytest.approx(q2_cmd, rel=1e-12, abs=1e-12)
        assert cmd.tau_ff == 0.0
        assert (cmd.kp, cmd.kv) == (pd.gains.kp, pd.gains.kv)
    # reset restarts the integrator from the new measurement
    pd.reset(1.0, [0.0, -0.2], [0.0, 0.4], dt)
    cmd = pd(1.0, np.array([0.0, -0.2]), np.array([0.0, 0.4]))
    u = pd.internals["u"]
    assert cmd.q2d_ref == pytest.approx(0.4 + u * dt)
    assert cmd.q2_ref == pytest.approx(-0.2 + (0.4 + u * dt) * dt)


def test_pd_v_max_clamps_the_velocity_setpoint(seed_params):
    pd = make_controller("sliding-pd", seed_params, v_max=0.01)
    pd.reset(0.0, [0.05, 0.0], [0.0, 0.0], 1e-3)
    for k in range(50):
        cmd = pd(k * 1e-3, np.array([0.05, 0.0]), np.array([0.0, 0.0]))
        assert abs(cmd.q2d_ref) <= 0.01


def _sigma_weights(lam):
    return np.array([lam**3, 3 * lam**2, 3 * lam, 1.0])  # eq. 19


def _sigma_rate(params, gravity, lam, q, qd, tau, eps=1e-6):
    """sigma_dot along the TRUE dynamics under waist torque tau (chain rule by finite difference)."""
    qdd = forward_dynamics(params, q, qd, tau)
    w = _sigma_weights(lam)
    sp = w @ transformed_state(params, gravity, q + eps * qd, qd + eps * qdd)
    sm = w @ transformed_state(params, gravity, q - eps * qd, qd - eps * qdd)
    return (sp - sm) / (2 * eps)


@pytest.mark.parametrize("gains", [SlidingModeGains(), SlidingModeGains(lam=3.0, uhat=60.0, sigma_lin=5.0)])
def test_reaching_condition_outside_boundary_layer(seed_params, gains):
    """sigma * sigma_dot < 0 wherever |sigma| > sigma_lin, within the gravity fit's range."""
    c = SlidingModeTorque(seed_params, gains)
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(1500):
        q = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.6, 0.6)])
        qd = rng.uniform(-1.0, 1.0, 2)
        cmd = c(0.0, q, qd)
        sigma = c.internals["sigma"]
        if abs(sigma) <= gains.sigma_lin:
            continue
        checked += 1
        sdot = _sigma_rate(seed_params, c.gravity, gains.lam, q, qd, cmd.tau_ff)
        assert sigma * sdot < 0, (q, qd, sigma, sdot)
        # and the rate is near the ideal -uhat |b4| sgn(sigma) of eq. 25 (with the b4 of eq. 23)
        ideal = -gains.uhat * abs(c.internals["b4"]) * np.sign(sigma)
        assert 0.8 < sdot / ideal < 1.2
    assert checked > 500


def test_inside_boundary_layer_sigma_decays_linearly(seed_params):
    gains = SlidingModeGains()
    c = SlidingModeTorque(seed_params, gains)
    rng = np.random.default_rng(2)
    checked = 0
    for _ in range(3000):
        q = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.1, 0.1)])
        qd = rng.uniform(-0.2, 0.2, 2)
        cmd = c(0.0, q, qd)
        sigma = c.internals["sigma"]
        if not 1.0 < abs(sigma) < gains.sigma_lin:
            continue
        checked += 1
        sdot = _sigma_rate(seed_params, c.gravity, gains.lam, q, qd, cmd.tau_ff)
        ideal = -gains.uhat * abs(c.internals["b4"]) * sigma / gains.sigma_lin
        assert sigma * sdot < 0
        assert sdot == pytest.approx(ideal, rel=0.2, abs=0.5)
    assert checked > 100


def test_sliding_torque_achieves_the_commanded_u_on_the_true_plant(seed_params):
    """The torque law's output, applied to the plant it models, gives exactly q2_ddot = u."""
    c = make_controller("sliding-torque", seed_params)
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.uniform(-0.2, 0.2, 2)
        qd = rng.uniform(-1, 1, 2)
        cmd = c(0.0, q, qd)
        assert forward_dynamics(seed_params, q, qd, cmd.tau_ff)[1] == pytest.approx(c.internals["u"], rel=1e-9, abs=1e-9)
        assert cmd.tau_ff == pytest.approx(computed_torque(seed_params, q, qd, c.internals["u"]), rel=1e-10)


def test_controller_uses_the_fitted_gravity_model_by_default(seed_params):
    c = make_controller("sliding-torque", seed_params)
    fit = fit_gravity_model(seed_params).model
    assert (c.gravity.Kg1, c.gravity.Kg2) == (fit.Kg1, fit.Kg2)
    # then the estimator's uncertainty of the fall: none (a perfectly known state) until one runs
    np.testing.assert_array_equal(c.model_vector, [*seed_params.constants, fit.Kg1, fit.Kg2, 0.0, 0.0, 0.0])


def test_lqr_gain_and_sign_convention(seed_params):
    """u = -K x with x = (q1, q2, q1_dot, q2_dot); A - B K is Hurwitz; K solves the Riccati eq."""
    c = make_controller("lqr", seed_params)
    A, B = linearize_upright(seed_params)
    K = np.array(c.gains.K)
    P = c.riccati
    Q, R = np.diag(c.gains.Q), np.array([[c.gains.R]])
    np.testing.assert_allclose(A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q, 0.0, atol=1e-9 * np.abs(P).max() ** 2)
    assert np.all(np.linalg.eigvals(A - B @ K[None, :]).real < 0)
    assert np.all(np.linalg.eigvals(A).real.max() > 0)  # upright is unstable open loop
    x = np.array([0.01, -0.02, 0.03, 0.04])
    cmd = c(0.0, x[:2], x[2:])
    assert cmd.tau_ff == pytest.approx(-K @ x, rel=1e-12)
    K2, _ = lqr_gain(A, B, Q, R)
    np.testing.assert_allclose(K2.ravel(), K)


def test_linearize_upright_matches_finite_difference(seed_params):
    A, B = linearize_upright(seed_params)
    eps = 1e-6
    J = np.zeros((4, 5))
    for j in range(5):
        z = np.zeros(5)
        z[j] = eps

        def f(z):
            a = forward_dynamics(seed_params, z[:2], z[2:4], z[4])
            return np.array([z[2], z[3], a[0], a[1]])

        J[:, j] = (f(z) - f(-z)) / (2 * eps)
    np.testing.assert_allclose(J[:, :4], A, atol=1e-7)
    np.testing.assert_allclose(J[:, 4], B[:, 0], atol=1e-7)


def test_switching_starts_by_leaning_into_the_fall(seed_params):
    for q1, sign in ((0.05, 1.0), (-0.05, -1.0)):
        c = make_controller("switching", seed_params)
        c.reset(0.0, [q1, 0.0], [0.0, 0.0], 1e-3)
        assert c.phase == "lean"
        cmd = c(0.0, np.array([q1, 0.0]), np.array([0.0, 0.0]))
        assert np.sign(cmd.tau_ff) == sign
        assert np.sign(c.internals["u"]) == sign


def test_sliding_defaults_scale_with_the_robot():
    """for_model reproduces the example's defaults and keeps what docs/gains.md says stays:
    lam and uhat; sigma_lin per unit of M11 (sigma is an inertia times rad/s^3); the PD servo's
    natural frequency sqrt(kp/b) ~ 77.5 rad/s and damping ratio kv/(2 sqrt(kp b)) ~ 1.16 on the
    link-2 inertia b, for a robot 60 times heavier as for the note's example."""
    from atlas_balance import AcrobotParams
    from atlas_balance.controllers import make_controller
    from atlas_balance.controllers.sliding_mode import SlidingModeGains

    ex = AcrobotParams.seed_example()
    assert SlidingModeGains.for_model(ex) == SlidingModeGains()
    big = AcrobotParams(m1=46.4, m2=125.5, L1=1.08, Lc1=0.612, Lc2=0.249, Ic1=4.82, Ic2=10.9)

    def invariants(p, g):
        m11 = p.a + p.b + 2 * p.c
        return (g.lam, g.uhat, g.sigma_lin / m11, math.sqrt(g.kp / p.b), g.kv / (2 * math.sqrt(g.kp * p.b)))

    small, large = invariants(ex, SlidingModeGains()), invariants(big, make_controller("sliding-pd", big).gains)
    assert large == pytest.approx(small, rel=1e-12)
    assert small[3] == pytest.approx(77.5, abs=0.1) and small[4] == pytest.approx(1.16, abs=0.005)
    assert make_controller("sliding-pd", big).gains.kp > 50 * SlidingModeGains().kp  # really rescaled
    assert make_controller("sliding-pd", big, kp=5.0).gains.kp == 5.0  # explicit gains win


def test_explicit_gains_far_from_the_robots_defaults_warn(seed_params):
    """The trap of the old README example: the 1 kg example's gains on an identified 170 kg
    robot fall over from 0.01 rad; building them is a GainScaleWarning, the registry's defaults
    are not."""
    import warnings

    from atlas_balance.controllers import SlidingModePD
    from atlas_balance.controllers.sliding_mode import GainScaleWarning

    atlas_like = seed_params.__class__(m1=46.4, m2=125.5, L1=1.08, Lc1=0.62, Lc2=0.30, Ic1=4.4, Ic2=14.1, robot="atlas")
    with pytest.warns(GainScaleWarning, match="sigma_lin=10"):
        SlidingModePD(atlas_like, SlidingModeGains(lam=4.0, uhat=100.0, sigma_lin=10.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error", GainScaleWarning)
        make_controller("sliding-pd", atlas_like)
        make_controller("sliding-pd", seed_params, sigma_lin=12.0)
        SlidingModePD(seed_params, SlidingModeGains())


def test_only_zero_control_does_not_drive_the_waist():
    """ControllerSpec.drives_waist: True by default (every built-in but "none"); drives_waist()
    reads it for a name or an object of a registered class, True for any other object."""
    from atlas_balance.controllers import ControllerSpec, Passive, drives_waist, get, names

    assert ControllerSpec("x", Passive, None, "").drives_waist
    assert [n for n in names(balance=None) if not get(n).drives_waist] == ["none"]
    assert all(drives_waist(n) == (n != "none") for n in names(balance=None))

    class Mine:
        def reset(self, t0, q, qd, dt):
            pass

        def __call__(self, t, q, qd):
            return None

    assert drives_waist(Mine())
