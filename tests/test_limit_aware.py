"""The limit-aware controller (docs/limit-aware.md): the mathematics of its reduction first (the
reduced lean Q and its exact dynamics, the capture posture against its linear closed form), then
the promises over all states (finite commands, set-points inside the limits), then behaviour
(the targets of issue 10 on the note's example and the Atlas v5 acrobot, never beyond the
physical limit, gentle on small leans, one answer in every execution path)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

import atlas_balance as ab
from atlas_balance import AcrobotParams, SimulationOptions, simulate
from atlas_balance.analysis.capture import capture_constants
from atlas_balance.controllers import LimitAware, make_controller, waist_limits
from atlas_balance.controllers import limit_aware as LA
from atlas_balance.model.dynamics import forward_dynamics, inertia_terms
from atlas_balance.simulation.batch import simulate_batch

SEED = AcrobotParams.seed_example()
#: the note's example with |q2| <= 0.6 rad; torque and rate get the optimiser's caps (issue 10's rules)
EX_LIMITS = {"q2_max": 0.6, "tau_max": 1962.0, "q2d_max": 100.0}
#: the converged optimised limit of docs/physical-limit.md for these bounds
EX_PHYSICAL = 0.03779
V5_LIMITS = {"q2_max": 0.523599, "tau_max": 300.0, "q2d_max": 12.0}
V5_PHYSICAL = 0.01966


def _run(params, lim, lean, name="limit-aware", duration=8.0, **gains):
    ctrl = make_controller(name, params, limits=lim, **gains)
    return simulate(params, ctrl, (lean, 0.0, 0.0, 0.0), duration, tau_max=lim["tau_max"],
                    q2_limit=lim["q2_max"], q2d_limit=lim["q2d_max"])


@pytest.fixture(scope="module")
def v5_params(atlas_robot):
    from atlas_balance.identification import identify

    return identify(atlas_robot, "right", "zero").params


# ------------------------------------------------------------------ mathematics


@given(st.floats(-2.5, 2.5))
@settings(max_examples=60, deadline=None)
def test_reduced_lean_offset_is_the_integral_of_m12_over_m11(q2):
    a, b, c = SEED.a, SEED.b, SEED.c
    num, _ = quad(lambda s: (b + c * math.cos(s)) / (a + b + 2 * c * math.cos(s)), 0.0, q2, epsabs=1e-13)
    assert LA.reduced_lean_offset(a, b, c, q2) == pytest.approx(num, abs=1e-12)


@given(st.floats(-0.3, 0.3), st.floats(-1.2, 1.2), st.floats(-2, 2), st.floats(-5, 5), st.floats(-50, 50))
@settings(max_examples=80, deadline=None)
def test_reduced_dynamics_are_exact(q1, q2, qd1, qd2, tau):
    """dQ/dt = h/M11 and dh/dt = -G1 for any state and any waist torque (the reduction the
    controller rests on), against the package's forward dynamics."""
    p = SEED
    a, b, c, d, e = p.constants
    m11, m12, _ = inertia_terms(a, b, c, math.cos(q2))
    h = m11 * qd1 + m12 * qd2
    Qdot = qd1 + m12 / m11 * qd2  # chain rule through Phi' = M12/M11
    assert Qdot == pytest.approx(h / m11, rel=1e-12, abs=1e-12)
    qdd = forward_dynamics(p, np.array([q1, q2]), np.array([qd1, qd2]), tau)
    # dh/dt = M11 q1dd + M12 q2dd + dM11/dt q1d + dM12/dt q2d, dM11/dt = -2c sin q2 q2d, dM12/dt = -c sin q2 q2d
    s2 = math.sin(q2)
    hdot = m11 * qdd[0] + m12 * qdd[1] - 2 * c * s2 * qd2 * qd1 - c * s2 * qd2 * qd2
    G1 = d * math.sin(q1) + e * math.sin(q1 + q2)
    assert hdot == pytest.approx(-G1, rel=1e-9, abs=1e-9)


@given(st.floats(-0.2, 0.2), st.floats(-0.3, 0.3), st.floats(-0.5, 0.5), st.floats(-1, 1))
@settings(max_examples=60, deadline=None)
def test_capture_posture_solves_its_equation(q1, q2, qd1, qd2):
    a, b, c, d, e = SEED.constants
    m11, m12, _ = inertia_terms(a, b, c, math.cos(q2))
    Q = q1 + LA.reduced_lean_offset(a, b, c, q2)
    h = m11 * qd1 + m12 * qd2
    u = LA.capture_posture(a, b, c, d, e, Q, h)
    if abs(u) < LA.U_SOLVE_MAX - 1e-9:
        f, _, _ = LA.capture_residual(a, b, c, d, e, Q, h, u)
        assert abs(f) < 1e-6


def test_capture_posture_is_the_linear_capture_law_to_first_order():
    """u* = -omega^2 z+ / b4 with z+ = D + h/omega (docs/capture-bound.md, tangent gravity model)."""
    a, b, c, d, e = SEED.constants
    k = capture_constants(SEED)
    m11, m12 = a + b + 2 * c, b + c
    Kg1, Kg2 = -(d + e), -e
    w = math.sqrt(Kg1 / m11)
    b4 = Kg2 - Kg1 * m12 / m11
    for x in ((1e-4, 0, 0, 0), (0, 0, 1e-4, 0), (-2e-4, 1e-4, 0, 3e-4)):
        q1, q2, qd1, qd2 = x
        Q = q1 + LA.reduced_lean_offset(a, b, c, q2)
        h = (a + b + 2 * c * math.cos(q2)) * qd1 + (b + c * math.cos(q2)) * qd2
        z = m11 * q1 + m12 * q2 + h / w
        assert LA.capture_posture(a, b, c, d, e, Q, h) == pytest.approx(-w * w * z / b4, rel=2e-3)
    assert k.M11 == pytest.approx(m11)


# ------------------------------------------------------------------ promises over all states


def test_commands_are_finite_and_inside_the_limits_for_1e5_states():
    rng = np.random.default_rng(7)
    for params, lim in ((SEED, EX_LIMITS), (SEED, {"q2_max": 0.3, "tau_max": 5.0, "q2d_max": 2.0})):
        ctrl = make_controller("limit-aware", params, limits=lim)
        ctrl.reset(0.0, (0.0, 0.0), (0.0, 0.0), 1e-3)
        X = rng.uniform([-1.5, -1.2 * lim["q2_max"], -20, -3 * lim["q2d_max"]],
                        [1.5, 1.2 * lim["q2_max"], 20, 3 * lim["q2d_max"]], size=(50_000, 4))
        out = np.empty((len(X), 5))
        for i, (q1, q2, qd1, qd2) in enumerate(X):
            out[i] = ctrl.step_into(0.0, q1, q2, qd1, qd2)[:5]
        assert np.all(np.isfinite(out))
        assert np.all(np.abs(out[:, 1]) <= lim["q2_max"]) and np.all(np.abs(out[:, 2]) <= lim["q2d_max"])


@given(st.sampled_from([math.nan, math.inf, -math.inf]), st.integers(0, 3))
@settings(max_examples=12, deadline=None)
def test_a_non_finite_measurement_commands_damping_only(bad, which):
    ctrl = make_controller("limit-aware", SEED, limits=EX_LIMITS)
    ctrl.reset(0.0, (0.0, 0.0), (0.0, 0.0), 1e-3)
    x = [0.01, 0.0, 0.0, 0.0]
    x[which] = bad
    cmd = ctrl(0.0, x[:2], x[2:])
    assert (cmd.tau_ff, cmd.q2_ref, cmd.q2d_ref, cmd.kp) == (0.0, 0.0, 0.0, 0.0) and math.isfinite(cmd.kv)


def test_the_runs_limits_are_its_planning_limits_unless_given():
    ctrl = make_controller("limit-aware", SEED, limits=SimulationOptions(q2_limit=0.6, tau_max=80.0))
    assert (ctrl.gains.q2_bound, ctrl.gains.tau_bound, ctrl.gains.q2d_bound) == (0.6, 80.0, math.inf)
    with pytest.warns(DeprecationWarning, match="q2_max"):  # SimulationOptions' spelling in a mapping
        old = make_controller("limit-aware", SEED, limits={"q2_limit": 0.6, "tau_max": 80.0})
    assert old.gains == ctrl.gains
    ctrl = make_controller("limit-aware", SEED, limits=EX_LIMITS, q2_bound=0.4)
    assert ctrl.gains.q2_bound == 0.4 and ctrl.gains.tau_bound == EX_LIMITS["tau_max"]
    with pytest.warns(DeprecationWarning, match="WaistLimits.of"):
        assert waist_limits({"q2d_max": 12}) == {"tau_max": math.inf, "q2_max": math.inf, "q2d_max": 12.0}
    # controllers without planning limits ignore them
    assert make_controller("lqr", SEED, limits=EX_LIMITS).gains == make_controller("lqr", SEED).gains


# ------------------------------------------------------------------ behaviour


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_note_example_recovers_95_percent_of_the_physical_limit(sign):
    assert _run(SEED, EX_LIMITS, sign * 0.95 * EX_PHYSICAL).status == "balanced"


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_never_beats_the_physical_limit(sign, v5_params):
    assert _run(SEED, EX_LIMITS, sign * 1.05 * EX_PHYSICAL).status != "balanced"
    assert _run(v5_params, V5_LIMITS, sign * 1.05 * V5_PHYSICAL).status != "balanced"


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_atlas_v5_acrobot_recovers_95_percent_of_the_physical_limit(sign, v5_params):
    r = _run(v5_params, V5_LIMITS, sign * 0.95 * V5_PHYSICAL)
    assert r.status == "balanced" and r.max_abs_q2 < V5_LIMITS["q2_max"]


def test_small_leans_get_small_corrections():
    """From 2 mrad the waist moves no more than 1.2 x what sliding-pd moves it, with no more
    torque: no swing to the limit when a gentle correction does."""
    la = _run(SEED, EX_LIMITS, 0.002)
    sm = _run(SEED, EX_LIMITS, 0.002, name="sliding-pd")
    assert la.status == sm.status == "balanced"
    assert la.max_abs_q2 <= 1.2 * sm.max_abs_q2 and la.max_abs_tau2 <= sm.max_abs_tau2


def test_the_compiled_and_python_paths_and_the_batch_agree():
    ctrl = make_controller("limit-aware", SEED, limits=EX_LIMITS)
    x0 = np.array([[0.03, 0, 0, 0], [-0.02, 0.1, 0.2, 0], [0.01, 0, -0.3, 1.0]])
    opts = dict(tau_max=2000.0, q2_limit=0.6, q2d_limit=100.0)
    from atlas_balance.simulation import SimulationOptions

    b = simulate_batch(SEED, ctrl, x0, 2.0, SimulationOptions(**opts))

    class Wrapped:  # a plain object: runs in the Python loop
        def __init__(self, inner):
            self.inner = inner

        def reset(self, t0, q, qd, dt):
            self.inner.reset(t0, q, qd, dt)

        def __call__(self, t, q, qd):
            return self.inner(t, q, qd)

    for i, x in enumerate(x0):
        one = simulate(SEED, ctrl, x, 2.0, **opts)
        py = simulate(SEED, Wrapped(make_controller("limit-aware", SEED, limits=EX_LIMITS)), x, 2.0, **opts)
        assert one.status == py.status == b.status[i]
        np.testing.assert_allclose(np.hstack([py.q, py.qd]), np.hstack([one.q, one.qd]), atol=1e-12, rtol=0)
        np.testing.assert_array_equal(one.final_state, b.final_state[i])


@pytest.mark.slow  # a Dask cluster
def test_dask_path_equals_the_single_path():
    distributed = pytest.importorskip("distributed", reason="Dask extra not installed")
    from atlas_balance.simulation import SimulationOptions

    ctrl = make_controller("limit-aware", SEED, limits=EX_LIMITS)
    x0 = np.array([[0.03, 0, 0, 0], [-0.035, 0, 0, 0], [0.01, 0, -0.3, 1.0]])
    opts = SimulationOptions(tau_max=2000.0, q2_limit=0.6, q2d_limit=100.0)
    a = simulate_batch(SEED, ctrl, x0, 2.0, opts)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cl:
        d = simulate_batch(SEED, ctrl, x0, 2.0, opts, dask_scheduler=cl.scheduler_address, chunk_size=1)
    assert d.backend == "dask"
    np.testing.assert_array_equal(a.final_state, d.final_state)
    assert list(a.status) == list(d.status)


def test_is_a_registered_servo_controller_with_a_compiled_kernel():
    from atlas_balance.controllers import get

    spec = get("limit-aware")
    assert spec.compiled and spec.servo and spec.balance and spec.tunable
    assert isinstance(make_controller("limit-aware", SEED), LimitAware)


# ------------------------------------------------------------------ the confidence gate


def _gate_vectors(pqq, pqh, phh, kappa):
    from atlas_balance.controllers import kernels as K

    c = ab.make_controller("limit-aware", ab.AcrobotParams.seed_example(), limits=dict(q2_max=0.6, tau_max=2000.0),
                           confidence=kappa)
    cm = c.model_vector.copy()
    cm[K.CM_P_QQ], cm[K.CM_P_QH], cm[K.CM_P_HH] = pqq, pqh, phh
    return cm, c.gain_vector


@settings(max_examples=80, deadline=None)
@given(st.floats(0.0, 0.6), st.floats(0.0, 1e-4), st.floats(-1e-5, 1e-5), st.floats(0.0, 1e-3), st.floats(0.0, 5.0),
       st.floats(1.0, 4.0))
def test_the_stroke_reads_the_capture_less_its_uncertainty(target, pqq, pqh, phh, kappa, scale):
    """stroke_size is |target| with a perfectly known state, never more, never below 0, and
    shrinks as the estimate's covariance grows (a positive semi-definite one) or kappa grows."""
    m11, w0 = 2.3, 3.0
    if pqh * pqh > pqq * phh:  # keep the covariance positive semi-definite
        pqh = 0.0
    cm0, g = _gate_vectors(0.0, 0.0, 0.0, kappa)
    assert LA.stroke_size(cm0, g, target, w0, m11) == abs(target)
    cm, g = _gate_vectors(pqq, pqh, phh, kappa)
    s1 = LA.stroke_size(cm, g, target, w0, m11)
    assert 0.0 <= s1 <= abs(target)
    cm2, _ = _gate_vectors(scale * pqq, scale * pqh, scale * phh, kappa)
    assert LA.stroke_size(cm2, g, target, w0, m11) <= s1 + 1e-15
    _, g2 = _gate_vectors(pqq, pqh, phh, kappa + 1.0)
    assert LA.stroke_size(cm, g2, target, w0, m11) <= s1 + 1e-15


def test_the_gate_subtracts_kappa_standard_deviations_of_the_capture_posture():
    """The closed form: std of Q + h / (omega M11) over |Q_eq'(0)|, times (1 + r)."""
    p = ab.AcrobotParams.seed_example()
    pqq, phh = 4e-6, 1e-4
    m11, w0, kappa = 2.5, 3.1, 2.0
    cm, g = _gate_vectors(pqq, 0.0, phh, kappa)
    _, df0, _ = LA.capture_residual(*p.constants, 0.0, 0.0, 0.0)
    sd = math.sqrt(pqq + phh / (w0 * m11) ** 2) / abs(df0) * (1.0 + g[LA.G_RATE])
    assert LA.stroke_size(cm, g, 0.3, w0, m11) == pytest.approx(0.3 - kappa * sd, rel=1e-12)
