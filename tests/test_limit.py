"""Physical limit (trajectory optimisation) and the linear capture bound."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import replace

import numpy as np
import pytest
from cli_helpers import error_line, run_main

from atlas_balance import AcrobotParams, forward_dynamics, make_controller
from atlas_balance.analysis.capture import capture_constants, capture_lean_bound
from atlas_balance.analysis.compare import max_recoverable_lean
from atlas_balance.analysis.limit import (
    LimitError, Limits, LimitSettings, OptionalDependencyError, SliceBoundary, casadi_dynamics,
    effective_bounds, inside_boundary, max_recoverable_scale, replay,
)
from atlas_balance.controllers import names
from atlas_balance.errors import InputError
from atlas_balance.simulation import SimulationOptions

# a coarse discretisation that keeps each solve to a few seconds: 3 s horizon, 60 intervals of
# 50 ms, RK4 step 5 ms (the replay runs the simulator's kernel at the same step)
FAST = LimitSettings(horizon=3.0, n_intervals=60, step=5e-3, replay_rate=200.0, fine_time=0.0)


@pytest.fixture(scope="module")
def limit_06():
    """The optimised lean at rest (positive direction) with |q2| <= 0.6 rad, with the fields of
    physical_limit's answer as a dict (the negative direction is checked through the CLI test)."""
    pytest.importorskip("casadi", reason="casadi extra not installed (atlas-balance[optimize])")
    p = AcrobotParams.seed_example()
    lim = Limits(q2_max=0.6)
    sol = max_recoverable_scale(p, (1.0, 0.0, 0.0, 0.0), lim, FAST)
    return {"max_lean_positive": sol.scale if sol.success else None, "solutions": {"positive": sol},
            "capture_bound": capture_lean_bound(p, 0.6), "bounds": effective_bounds(lim, FAST, p),
            "horizon": FAST.horizon, "terminal_tol": FAST.terminal_tol}


def test_casadi_dynamics_match_forward_dynamics(seed_params):
    pytest.importorskip("casadi")
    f = casadi_dynamics(seed_params)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = rng.uniform([-1, -2, -3, -5], [1, 2, 3, 5])
        tau = rng.uniform(-50, 50)
        got = np.asarray(f(x, tau)).ravel()
        want = forward_dynamics(seed_params, x[:2], x[2:], tau)
        np.testing.assert_allclose(got[:2], x[2:], rtol=0, atol=0)
        np.testing.assert_allclose(got[2:], want, rtol=1e-12, atol=1e-12)


def test_capture_bound_numbers_of_the_docs(seed_params):
    """docs/capture-bound.md's table for the note's example, fitted and tangent gravity models."""
    from atlas_balance import linearized_gravity_model

    for gravity, row in ((None, (19.307, 4.720, 2.691, -1.313, 0.0408)),
                         (linearized_gravity_model(seed_params), (19.62, 4.905, 2.712, -1.226, 0.0375))):
        k = capture_constants(seed_params, gravity)
        kg1, kg2, omega, b4, bound = row
        assert k.Kg1 == pytest.approx(kg1, abs=5e-3) and k.Kg2 == pytest.approx(kg2, abs=5e-3)
        assert k.omega == pytest.approx(omega, abs=5e-4) and k.b4 == pytest.approx(b4, abs=5e-4)
        assert k.M11 == pytest.approx(8 / 3) and k.M12 == pytest.approx(5 / 6)
        assert capture_lean_bound(seed_params, 0.6, gravity) == pytest.approx(bound, abs=5e-4)
        # linear in the waist range
        assert capture_lean_bound(seed_params, 0.3, gravity) == pytest.approx(capture_lean_bound(seed_params, 0.6, gravity) / 2)
    assert math.isinf(capture_lean_bound(seed_params, math.inf))


@pytest.mark.parametrize("q2max", [0.3, 0.6])
def test_capture_bound_separates_leans_the_linearised_robot_recovers(seed_params, q2max):
    """The bound against the plant itself, not its formula: the linearised acrobot (A, B of
    linearize_upright, checked against finite differences in test_controllers) with a stiff
    waist servo that moves the waist at once to -sgn(b4 q1) q2max (into the fall) and holds it.
    From a lean at rest just inside the bound (tangent gravity model, the linearisation's) the
    body is carried back through upright; just outside it keeps falling the way it leaned."""
    from scipy.linalg import expm

    from atlas_balance import linearized_gravity_model
    from atlas_balance.controllers import linearize_upright

    p = seed_params
    bound = capture_lean_bound(p, q2max, linearized_gravity_model(p))
    b4 = capture_constants(p, linearized_gravity_model(p)).b4
    A, B = linearize_upright(p)
    wn = 300.0  # rad/s, the servo: ~100 times the unstable mode's rate
    kp, kv = p.b * wn**2, 2 * p.b * wn
    T = 3.0
    for sign in (1.0, -1.0):
        q2c = -np.sign(b4 * sign) * q2max
        # x' = A x + B (kp (q2c - q2) - kv q2_dot), exactly (matrix exponential, input as a state)
        Z = np.zeros((5, 5))
        Z[:4, :4] = A - B @ np.array([[0.0, kp, 0.0, kv]])
        Z[:4, 4] = B[:, 0] * kp * q2c
        for factor, recovers in ((0.95, True), (1.03, False)):  # the servo's lag costs ~1.5 %
            x = expm(Z * T) @ np.array([factor * bound * sign, 0.0, 0.0, 0.0, 1.0])
            q1_end = x[0] * sign  # > 0: still leaning the first way
            if recovers:
                assert q1_end < 0, (sign, factor, x)
            else:
                assert q1_end > factor * bound, (sign, factor, x)


@pytest.mark.parametrize("q2max", [0.3, 0.6])
def test_capture_bound_brackets_fast_waist_controller(seed_params, q2max):
    """The sliding-mode torque controller moves the waist quickly: its largest recoverable lean
    lies below the capture bound, and within a factor of a few of it."""
    ctrl = make_controller("sliding-torque", seed_params)
    opts = SimulationOptions(q2_limit=q2max)
    lean = max_recoverable_lean(seed_params, ctrl, 1.0, opts, duration=8.0)
    bound = capture_lean_bound(seed_params, q2max)
    assert 0.3 * bound < lean < bound


def test_limits_validation():
    for kw in ({"q2_max": -1.0}, {"q2_max": 0.0}, {"tau_max": float("nan")}, {"q1_max": 2.0}):
        with pytest.raises(LimitError) as e:
            Limits(**kw)
        assert str(next(iter(kw))) in str(e.value)
    with pytest.raises(LimitError, match="step"):
        LimitSettings(step=0.7e-3)
    assert issubclass(LimitError, InputError)


def test_missing_casadi_names_the_extra(monkeypatch, seed_params):
    monkeypatch.setitem(sys.modules, "casadi", None)
    with pytest.raises(OptionalDependencyError, match=r"atlas-balance\[optimize\]"):
        casadi_dynamics(seed_params)


def test_optimised_limit_is_feasible_on_replay(seed_params, limit_06):
    r = limit_06
    lp = r["max_lean_positive"]
    assert lp is not None
    # the optimised (nonlinear, finite-rate) limit lies below the linear bound, and near it
    assert 0.7 * r["capture_bound"] < lp < r["capture_bound"]
    lim = Limits(q2_max=0.6)
    for key in ("positive",):
        sol = r["solutions"][key]
        rp = replay(seed_params, sol, lim)
        assert rp.ok, rp.to_json()
        assert rp.final_error < 1e-3
        assert rp.max_abs_q2 <= 0.6 * (1 + 1e-3)
        assert rp.max_abs_q1 < math.pi / 2
        assert abs(rp.x[0, 0]) == pytest.approx(abs(sol.scale))
    assert r["horizon"] == 3.0 and r["terminal_tol"] == 0.0


def test_replay_detects_a_wrong_torque_history(seed_params, limit_06):
    sol = limit_06["solutions"]["positive"]
    bad = type(sol)(**{**sol.__dict__, "tau": sol.tau * 0.9})
    assert not replay(seed_params, bad, Limits(q2_max=0.6)).ok


def test_no_controller_beats_the_physical_limit(seed_params, limit_06):
    b = limit_06["bounds"]
    opts = SimulationOptions(q2_limit=0.6, tau_max=b["tau_max"], q2d_limit=b["q2d_max"])
    best = limit_06["max_lean_positive"]
    leans = {}
    for name in names():  # every registered balance controller, present and future
        ctrl = make_controller(name, seed_params)
        leans[name] = max_recoverable_lean(seed_params, ctrl, 1.0, opts, duration=8.0, resolution=1e-3)
        assert leans[name] <= best, name
    assert max(leans.values()) > 0.4 * best, leans  # not vacuous: the best come within reach of it


# a tiny problem (10 intervals of 0.1 s, RK4 step 20 ms): built in well under a second
TINY = LimitSettings(horizon=1.0, n_intervals=10, step=0.02, replay_rate=50.0, fine_time=0.0)


def test_nlp_is_built_once_per_problem(seed_params):
    """Solves with different iteration limits (a search's feasibility and maximisation solves)
    and different limits share one symbolic problem and its derivatives, with one solver per
    iteration limit; the shared solver gives the numbers of one built on its own; the cache
    is bounded."""
    pytest.importorskip("casadi")
    from atlas_balance.analysis.limit import problem

    problem._CACHE.clear()
    b0 = dict(problem._BUILDS)
    x0, lim = np.array([0.01, 0.0, 0.0, 0.0]), Limits(q2_max=0.6)
    problem._solve(seed_params, np.zeros(4), x0, lim, replace(TINY, max_iter=300), False)
    shared = problem._solve(seed_params, np.zeros(4), x0, lim, TINY, False)
    sol = max_recoverable_scale(seed_params, (1.0, 0.0, 0.0, 0.0), Limits(q2_max=0.5, q2d_max=12.0), TINY)
    assert sol.success and shared.success
    # the model is a parameter of the NLP: another robot's solve shares the problem too
    other = problem._solve(seed_params.scaled(m2=1.2), np.zeros(4), x0, lim, TINY, False)
    assert other.success and not np.allclose(other.x, shared.x)
    assert problem._BUILDS["problems"] - b0["problems"] == 1
    # max_iter 300 (feasibility) and 3000, and the warm-started maximisation (problem.WARM_START)
    assert problem._BUILDS["solvers"] - b0["solvers"] == 3
    problem._CACHE.clear()
    fresh = problem._solve(seed_params, np.zeros(4), x0, lim, TINY, False)
    assert fresh.iterations == shared.iterations
    np.testing.assert_array_equal(fresh.x, shared.x)
    np.testing.assert_array_equal(fresh.tau, shared.tau)
    for k in range(problem._MAX_PROBLEMS + 1):  # the effort weight is a constant of the problem
        problem._builder(replace(TINY, effort_weight=(k + 2) * 1e-7))
    assert len(problem._CACHE) == problem._MAX_PROBLEMS
    assert problem._problem_key(TINY) not in problem._CACHE  # least recently used
    for k in range(problem._MAX_SOLVERS + 1):
        problem._builder(replace(TINY, max_iter=100 + k))
    assert len(problem._CACHE[problem._problem_key(TINY)].solvers) == problem._MAX_SOLVERS


def test_inside_boundary_star_polygon():
    # a diamond of radius 1 in scaled units
    b = SliceBoundary(axes=("q1", "q1d"), fixed={}, scales=(0.1, 0.5), angles=np.array([0, 0.5, 1, 1.5]) * np.pi,
                      points=np.array([[0.1, 0], [0, 0.5], [-0.1, 0], [0, -0.5]]), radius=np.ones(4),
                      success=np.ones(4, dtype=bool), clipped=np.zeros(4, dtype=bool))
    assert inside_boundary(b, 0.0, 0.0)
    assert inside_boundary(b, 0.04, 0.2)
    assert not inside_boundary(b, 0.06, 0.3)
    assert not inside_boundary(b, 0.11, 0.0)


@pytest.mark.parametrize("args, word", [
    (["--q2-limit", "-1"], "-1"),
    (["--q2-limit", "0"], "--q2-limit"),
    (["--tau-max", "abc"], "abc"),
    (["--q2d-limit", "0"], "--q2d-limit"),
    (["--horizon", "-3"], "--horizon"),
    (["--intervals", "x"], "--intervals"),
    (["--step", "0.007"], "--step"),
    (["--x0", "0.1,0"], "--x0"),
    (["--params", "nope.yaml"], "nope.yaml"),
])
def test_limit_cli_bad_input(args, word):
    error_line(run_main("limit", *args), word)


def test_limit_cli_json():
    pytest.importorskip("casadi")
    r = run_main("limit", "--q2-limit", "0.6", "--intervals", "30", "--step", "0.01", "--fine-interval", "0.01", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("max_lean_positive", "max_lean_negative", "capture_bound", "horizon", "bounds", "replay"):
        assert key in out
    assert 0.02 < out["max_lean_positive"] < out["capture_bound"]
    # symmetric acrobot: the two directions agree
    assert out["max_lean_negative"] == pytest.approx(-out["max_lean_positive"], rel=1e-3)
    assert out["replay"]["positive"]["ok"] and out["replay"]["negative"]["ok"]


@pytest.mark.slow  # ~3 min with the NLP in casadi's virtual machine (the tests' setting)
def test_a_tight_limit_set_is_found_where_the_maximisation_stops_below_its_start(tmp_path):
    """The Atlas v5 acrobot (zero posture, lift 0, as `identify --lift 0` writes it) with |q2| <= 0.3 rad,
    300 N m, 12 rad/s: the maximisation from the feasible start ended below it (a worse local
    optimum) and the search reported no lean; the feasibility bisection finds one, below the
    linear capture bound, and its torques replay within the limits."""
    from atlas_balance.analysis.limit import physical_limit
    from atlas_balance.analysis.limit.problem import Limits

    p = AcrobotParams(L1=1.0798, m1=46.390, Lc1=0.6123, Ic1=4.821, m2=125.508, Lc2=0.3033, Ic2=14.098)
    res = physical_limit(p, Limits(q2_max=0.3, tau_max=300.0, q2d_max=12.0))
    assert res.status == "found"
    assert 0.011 < res.max_lean_positive < res.capture_bound
    assert res.replays["positive"].within_limits and res.replays["positive"].ok
