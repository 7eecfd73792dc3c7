"""simulate(): integrator order against the scipy reference, statuses, limits, input checks and
the batch kernel against the single run."""

from __future__ import annotations

import math

import numpy as np
import pytest
from recorder import Recorder

from atlas_balance import SimulationOptions, make_controller, simulate
from atlas_balance.simulation import STATUS_NAMES, SimulationError
from atlas_balance.simulation.status import R_MAX_Q2, R_MAX_TAU, R_STATUS
from atlas_balance.simulation import kernels as SK

X0 = [0.05, 0.0, 0.0, 0.0]


def _state(r):
    return np.column_stack([r.q, r.qd])


@pytest.mark.parametrize(
    "name, x0, rate",
    [("none", [0.3, 0.2, 0.5, -1.0], 50.0), ("sliding-torque", X0, 100.0)],
)
def test_rk4_is_fourth_order_against_the_scipy_reference(seed_params, name, x0, rate):
    c = make_controller(name, seed_params)
    ref = simulate(seed_params, c, x0, 0.5, control_rate=rate, integrator="scipy")
    errs = []
    for n in (1, 2, 4):
        r = simulate(seed_params, c, x0, 0.5, control_rate=rate, physics_dt=1.0 / rate / n)
        assert r.t.shape == ref.t.shape
        errs.append(np.max(np.abs(_state(r) - _state(ref))))
    for coarse, fine in zip(errs, errs[1:]):
        assert 12 < coarse / fine < 20, errs  # ~16: halving the step divides the error by 2^4


@pytest.mark.parametrize("name, tol", [("sliding-torque", 1e-8), ("sliding-pd", 1e-4), ("none", 1e-8)])
def test_scipy_integrator_agrees_with_rk4(seed_params, name, tol):
    c = make_controller(name, seed_params)
    ref = simulate(seed_params, c, X0, 0.6, integrator="scipy")
    r = simulate(seed_params, c, X0, 0.6)
    assert r.status == ref.status
    np.testing.assert_allclose(_state(r), _state(ref), atol=tol)
    np.testing.assert_allclose(r.tau2, ref.tau2, atol=1e3 * tol)


def test_passive_robot_falls_toward_its_lean(seed_params):
    r = simulate(seed_params, make_controller("none", seed_params), X0, 5.0)
    assert r.status == "fell"
    assert r.q[-1, 0] >= math.pi / 2 and np.all(np.diff(r.q[:, 0]) >= 0)
    assert r.t[-1] < 5.0  # the run stops at the fall
    assert math.isnan(r.settle_time)


@pytest.mark.parametrize("name", ["sliding-torque", "sliding-pd"])
def test_sliding_mode_balances_from_the_note_initial_state(seed_params, name):
    r = simulate(seed_params, make_controller(name, seed_params), X0, 5.0)
    assert r.status == "balanced", r.message
    assert 0 < r.settle_time < 4.5
    assert 0 < r.reach_time < 1.0
    assert np.max(np.abs(r.final_state)) < 0.01
    assert r.t[-1] == pytest.approx(5.0)


def test_pd_and_torque_sliding_mode_trajectories_agree(seed_params):
    """Note: 'virtually indistinguishable' (Figs 14-16 vs 9-12)."""
    a = simulate(seed_params, make_controller("sliding-torque", seed_params), X0, 5.0)
    b = simulate(seed_params, make_controller("sliding-pd", seed_params), X0, 5.0)
    assert np.max(np.abs(a.q - b.q)) < 0.01  # rad, "a few mrad"
    assert np.max(np.abs(a.q[:, 0] - b.q[:, 0])) < 0.005


def test_small_waist_limit_ends_the_run_as_joint_limit(seed_params):
    r = simulate(seed_params, make_controller("sliding-torque", seed_params), X0, 3.0, q2_limit=0.3)
    assert r.status == "joint_limit"
    assert abs(r.q[-1, 1]) > 0.3 and np.all(np.abs(r.q[:-1, 1]) <= 0.3)
    r = simulate(seed_params, make_controller("sliding-torque", seed_params), X0, 3.0, q2d_limit=1.0)
    assert r.status == "joint_limit"


@pytest.mark.parametrize("name, tau_max", [("sliding-torque", 20.0), ("sliding-pd", 30.0), ("lqr", 5.0)])
def test_torque_limit_is_honoured(seed_params, name, tau_max):
    r = simulate(seed_params, make_controller(name, seed_params), X0, 2.0, tau_max=tau_max)
    assert np.max(np.abs(r.tau2)) <= tau_max
    assert r.max_abs_tau2 <= tau_max
    assert np.max(np.abs(r.tau2)) == pytest.approx(tau_max)  # the limit was active


def test_recorded_torque_is_the_servo_torque(seed_params):
    r = simulate(seed_params, make_controller("sliding-pd", seed_params), X0, 0.5)
    sp = r.setpoints
    tau = sp["tau_ff"] + sp["kp"] * (sp["q2_ref"] - r.q[:, 1]) + sp["kv"] * (sp["q2d_ref"] - r.qd[:, 1])
    np.testing.assert_allclose(r.tau2, tau, rtol=1e-12, atol=1e-12)
    assert r.max_abs_tau2 >= np.max(np.abs(r.tau2[:-1])) * (1 - 1e-12)


def test_result_shapes_and_summary(seed_params):
    r = simulate(seed_params, make_controller("sliding-pd", seed_params), X0, 0.2)
    n = 201
    assert r.t.shape == (n,) and r.q.shape == (n, 2) and r.qd.shape == (n, 2) and r.tau2.shape == (n,)
    assert set(r.internals) == {"sigma", "D", "h", "g", "g_dot", "u", "phase", "b4"}
    assert set(r.setpoints) == {"tau_ff", "q2_ref", "q2d_ref", "kp", "kv"}
    np.testing.assert_allclose(r.t, np.arange(n) * 1e-3, atol=1e-12)
    np.testing.assert_array_equal(r.q[0], X0[:2])
    np.testing.assert_array_equal(r.final_state, np.concatenate([r.q[-1], r.qd[-1]]))
    s = r.summary()
    assert s["status"] in STATUS_NAMES and s["params"] == seed_params.to_dict()
    assert s["controller"] == "sliding-pd" and s["gains"]["lam"] == 4.0
    none = simulate(seed_params, make_controller("none", seed_params), X0, 0.2).summary()
    assert none["reach_time"] is None


def test_physics_and_control_steps_are_separate(seed_params):
    o = SimulationOptions(control_rate=500.0)
    assert o.control_dt == pytest.approx(2e-3) and o.n_sub == 4 and o.step == pytest.approx(5e-4)
    o = SimulationOptions(control_rate=500.0, physics_dt=1e-4)
    assert o.n_sub == 20
    r = simulate(seed_params, make_controller("sliding-torque", seed_params), X0, 0.1, o)
    assert r.t[1] == pytest.approx(2e-3) and r.options["physics_dt"] == pytest.approx(1e-4)


@pytest.mark.parametrize(
    "x0, match",
    [
        ([math.nan, 0, 0, 0], "q1"),
        ([0, math.inf, 0, 0], "q2"),
        ([0, 0, -math.inf, 0], "q1_dot"),
        ([0, 0, 0, math.nan], "q2_dot"),
        ([math.pi / 2, 0, 0, 0], "q1"),
        ([-2.0, 0, 0, 0], "q1"),
        ([0.0, 0.0, 0.0], "4 entries"),
    ],
)
def test_bad_initial_state_raises(seed_params, x0, match):
    with pytest.raises(SimulationError, match=match):
        simulate(seed_params, make_controller("none", seed_params), x0, 1.0)


@pytest.mark.parametrize("duration", [0.0, -1.0, math.nan, math.inf, "long", 1e-5])
def test_bad_duration_raises(seed_params, duration):
    with pytest.raises(SimulationError, match="duration"):
        simulate(seed_params, make_controller("none", seed_params), X0, duration)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"control_rate": 0.0}, "control_rate"),
        ({"control_rate": -5.0}, "control_rate"),
        ({"control_rate": math.inf}, "control_rate"),
        ({"control_rate": math.nan}, "control_rate"),
        ({"physics_dt": 0.0}, "physics_dt"),
        ({"physics_dt": 3e-4}, "physics_dt"),  # does not divide 1 ms
        ({"physics_dt": 2e-3}, "physics_dt"),  # longer than the control period
        ({"integrator": "euler"}, "integrator"),
        ({"tau_max": -1.0}, "tau_max"),
        ({"tau_max": math.nan}, "tau_max"),
        ({"q2_limit": -0.1}, "q2_limit"),
        ({"q2d_limit": math.nan}, "q2d_limit"),
        ({"fall_bound": 0.0}, "fall_bound"),
        ({"fall_bound": 2.0}, "fall_bound"),
        ({"settle_angle_tol": 0.0}, "settle_angle_tol"),
        ({"settle_rate_tol": math.nan}, "settle_rate_tol"),
        ({"reach_fraction": -0.1}, "reach_fraction"),
        ({"settle_hold": -1.0}, "settle_hold"),
        ({"viscous": -1.0}, "viscous"),
        ({"coulomb": math.inf}, "coulomb"),
        ({"angle_noise": -1e-3}, "angle_noise"),
        ({"rate_noise": math.nan}, "rate_noise"),
        ({"delay": -0.001}, "delay"),
        ({"delay": 1.0}, "delay"),  # more than 63 control periods
        ({"delay": 0.0635}, "delay"),  # 63.5 periods: rounds to 64
        ({"lean_bias": math.nan}, "lean_bias"),
        ({"lean_bias": -math.inf}, "lean_bias"),
        ({"lean_bias": 2.0}, "lean_bias"),  # beyond the default fall bound pi/2
        ({"lean_bias": 0.3, "fall_bound": 0.3}, "lean_bias"),  # the run's own fall bound
        ({"lean_bias": "0.01"}, "lean_bias"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_options_raise_naming_the_option(kwargs, name):
    with pytest.raises(SimulationError, match=name):
        SimulationOptions(**kwargs)


def test_option_overrides_go_through_validation(seed_params):
    with pytest.raises(SimulationError, match="tau_max"):
        simulate(seed_params, make_controller("none", seed_params), X0, 1.0, SimulationOptions(), tau_max=-1.0)


def test_scipy_reference_runs_the_same_tick_with_noise_and_delay(seed_params):
    """The adaptive reference is the Python loop with another integrator: the same measurement
    (same noise stream, same delay) and status rule, so it tracks the RK4 run to the RK4 error."""
    c = make_controller("sliding-pd", seed_params)
    kw = dict(angle_noise=1e-4, rate_noise=1e-3, delay=0.002, seed=5, tau_max=80.0)
    x0 = [0.02, 0.0, 0.0, 0.0]
    a = simulate(seed_params, c, x0, 1.0, **kw)
    b = simulate(seed_params, c, x0, 1.0, integrator="scipy", **kw)
    assert a.status == b.status and a.t.shape == b.t.shape
    np.testing.assert_allclose(b.q, a.q, atol=1e-6)
    assert np.abs(b.q - a.q).max() > 0  # a different integrator, not the same code path


def test_noise_is_reproducible_by_seed(seed_params):
    c = make_controller("sliding-torque", seed_params)
    kw = dict(angle_noise=1e-4, rate_noise=1e-3)
    a = simulate(seed_params, c, X0, 0.5, seed=3, **kw)
    b = simulate(seed_params, c, X0, 0.5, seed=3, **kw)
    d = simulate(seed_params, c, X0, 0.5, seed=4, **kw)
    np.testing.assert_array_equal(a.q, b.q)
    assert not np.array_equal(a.q, d.q)


def test_delay_shifts_the_measurement(seed_params):
    """With a delay of k periods the controller's first k+1 calls all see the initial state."""
    c = make_controller("sliding-torque", seed_params)
    r = simulate(seed_params, c, X0, 0.05, delay=0.003)
    np.testing.assert_allclose(r.setpoints["tau_ff"][:4], r.setpoints["tau_ff"][0])
    assert r.setpoints["tau_ff"][4] != r.setpoints["tau_ff"][0]




@pytest.mark.parametrize("bias", [0.0125, -0.0125])
def test_lean_bias_shifts_the_measured_lean_by_plus_the_bias(seed_params, bias):
    """docs/conventions.md: measured q1 = true q1 + lean_bias, at every tick; q2 and the rates
    are the true ones. With a delay the bias is added to the delayed state."""
    rec = Recorder()
    r = simulate(seed_params, rec, X0, 0.2, lean_bias=bias)
    seen = np.array(rec.seen)
    assert len(seen) == len(r.t) > 100
    np.testing.assert_array_equal(seen[:, 0], r.q[:, 0] + bias)
    assert seen[0, 0] == X0[0] + bias and np.all(np.sign(seen[:, 0] - r.q[:, 0]) == np.sign(bias))
    np.testing.assert_array_equal(seen[:, 1:], _state(r)[:, 1:])
    rec = Recorder()
    r = simulate(seed_params, rec, X0, 0.2, lean_bias=bias, delay=0.003)
    seen = np.array(rec.seen)
    np.testing.assert_array_equal(seen[3:, 0], r.q[:-3, 0] + bias)
    np.testing.assert_array_equal(seen[:4, 0], r.q[0, 0] + bias)


def test_lean_bias_in_the_compiled_loop_is_a_lean_measured_plus_the_bias(seed_params):
    """The compiled run_one measures true q1 + bias: LQR's first command from q1 = 0.25 with a
    bias of 0.125 is its command from q1 = 0.375 (both exact in binary), not from 0.125."""
    c = make_controller("lqr", seed_params)

    def first(q1, bias):
        return simulate(seed_params, c, (q1, 0, 0, 0), 0.01, lean_bias=bias).setpoints["tau_ff"][0]

    assert first(0.25, 0.125) == first(0.375, 0.0)
    assert first(0.25, -0.125) == first(0.125, 0.0)
    assert first(0.25, 0.125) != first(0.25, 0.0)


def test_batch_kernel_matches_single_runs(seed_params):
    c = make_controller("sliding-pd", seed_params)
    o = SimulationOptions()
    x0 = np.array([[0.05, 0.0, 0.0, 0.0], [-0.03, 0.1, 0.0, 0.2], [0.2, 0.0, 0.5, 0.0], [0.0, 0.0, 0.0, 0.0]])
    n_steps = 1500
    final = np.zeros((4, 4))
    res = np.zeros((4, SK.N_RES))
    law, cm, gains = c.kernel
    SK.run_batch_serial(*law.functions, cm, gains, o.plant(seed_params), o.option_vector(),
                 o.sensor_vector(), x0.copy(), n_steps, 0, final, res)
    for i in range(4):
        r = simulate(seed_params, c, x0[i], n_steps * o.control_dt, o)
        assert STATUS_NAMES[int(res[i, R_STATUS])] == r.status
        np.testing.assert_allclose(final[i], r.final_state, rtol=0, atol=1e-12)
        assert res[i, R_MAX_Q2] == pytest.approx(r.max_abs_q2, rel=1e-12, nan_ok=True)
        assert res[i, R_MAX_TAU] == pytest.approx(r.max_abs_tau2, rel=1e-12, nan_ok=True)


@pytest.mark.parametrize("every", [1, 7, 10])
def test_decimated_recording_keeps_every_nth_tick_and_the_last(seed_params, every):
    """record_every N: rows are ticks 0, N, 2N, ... and the final tick; the status and every
    metric come from all ticks, so they equal the full recording's — in the compiled loop and in
    the Python loop (a run that ends early, by falling, and one that runs to the end)."""
    from atlas_balance.controllers import Command

    class Mine:
        def reset(self, *a):
            pass

        def __call__(self, t, q, qd):
            return Command(-60 * q[0] - 20 * qd[0], 0.0, 0.0, 0.0, 0.0)

    for ctrl in (make_controller("sliding-pd", seed_params), Mine()):
        for x0, dur in ((X0, 1.003), ((0.3, 0, 0, 0), 3.0)):
            full = simulate(seed_params, ctrl, x0, dur, tau_max=80.0)
            dec = simulate(seed_params, ctrl, x0, dur, tau_max=80.0, record_every=every)
            rows = list(range(0, len(full.t), every))
            if rows[-1] != len(full.t) - 1:
                rows.append(len(full.t) - 1)
            np.testing.assert_array_equal(dec.t, full.t[rows])
            np.testing.assert_array_equal(dec.q, full.q[rows])
            np.testing.assert_array_equal(dec.internals["sigma"], full.internals["sigma"][rows])
            assert dec.status == full.status
            for key in ("settle_time", "max_abs_q2", "max_abs_tau2"):
                assert getattr(dec, key) == pytest.approx(getattr(full, key), nan_ok=True)
    with pytest.raises(SimulationError, match="record_every"):
        simulate(seed_params, make_controller("none", seed_params), X0, 0.1, record_every=0)
