"""Issue 10, the yardstick: the graded grid of the physical-limit NLP, coarse to fine, the
closed-loop replay that certifies a limit, symmetry (mirror instead of solve) and workers."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st

from atlas_balance import AcrobotParams
from atlas_balance.analysis.limit import (
    LimitError, Limits, LimitSettings, limit_boundary_on_slice, max_recoverable_scale, physical_limit, replay,
)
from atlas_balance.analysis.limit.problem import regrid
from atlas_balance.analysis.limit.search import is_mirror_symmetric, mirror

# graded and small: 60 x 50 ms (RK4 5 ms), the first 0.1 s as 100 x 1 ms (one RK4 step each)
GRADED = LimitSettings(horizon=3.0, n_intervals=60, step=5e-3, replay_rate=200.0, fine_time=0.1, fine_interval=1e-3)
# tiny: 10 x 0.1 s over 1 s, the first 0.2 s as 10 x 20 ms
TINY_GRADED = LimitSettings(horizon=1.0, n_intervals=10, step=0.02, replay_rate=50.0, fine_time=0.2,
                            fine_interval=None)


def test_graded_grid_geometry():
    s = LimitSettings()  # the converged default: 200 x 0.5 ms (one RK4 step each), then 145 x 20 ms
    assert s.segments == ((200, 0.0005, 1), (145, 0.02, 10))
    assert s.n_total == 345 and s.finest_interval == 0.0005
    t = s.node_times
    assert t[0] == 0.0 and t[-1] == s.horizon and t.size == s.n_total + 1
    np.testing.assert_allclose(np.diff(t), s.interval_lengths, rtol=0, atol=1e-12)
    assert s.interval_lengths.sum() == pytest.approx(s.horizon, abs=1e-12)
    assert t[200] == pytest.approx(s.fine_time, abs=1e-12)
    u = s.coarse  # the fine part in coarse intervals, still at the fine RK4 step
    assert u.segments == ((5, 0.02, 10), (145, 0.02, 10)) and u.n_total == 150
    # the coarse grid's nodes are nodes of the graded grid: a coarse torque history is one of its histories
    assert np.all(np.min(np.abs(u.node_times[:, None] - t[None, :]), axis=1) < 1e-12)
    d = s.to_dict()
    assert d["n_total"] == 345 and d["segments"][0] == {"count": 200, "interval": 0.0005, "substeps": 1}


@pytest.mark.parametrize("kw, word", [
    ({"fine_time": 0.03}, "fine_time"),  # not a whole number of 20 ms intervals
    ({"fine_time": -0.1}, "fine_time"),
    ({"fine_time": 0.1, "fine_interval": 0.003}, "fine_interval"),  # not whole RK4 steps
    ({"fine_time": 0.1, "fine_interval": 0.0}, "fine_interval"),
    ({"fine_time": 3.2}, "fine_time"),
])
def test_graded_grid_validation(kw, word):
    with pytest.raises(LimitError, match=word):
        LimitSettings(**kw)


@hsettings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-2000, 2000), min_size=60, max_size=60), st.floats(-1, 1))
def test_regrid_onto_a_nested_grid_keeps_the_held_torques(taus, x_scale):
    """A coarse solution regridded onto the graded grid holds, on every fine interval, the
    coarse torque of the coarse interval containing it: the same torque history, exactly."""
    from atlas_balance.analysis.limit.problem import LimitSolution

    coarse = GRADED.coarse
    t = coarse.node_times
    x = np.outer(np.cos(t), [x_scale, 0.5, -0.2, 1.0])
    sol = LimitSolution(scale=1.0, x0=x[0], t=t, x=x, tau=np.array(taus), success=True, return_status="",
                        iterations=0, bounds={}, settings=coarse.to_dict(), terminal_error=0.0)
    xg, tg = regrid(sol, GRADED)
    tn = GRADED.node_times
    assert xg.shape == (tn.size, 4) and tg.shape == (tn.size - 1,)
    owner = np.searchsorted(t, 0.5 * (tn[1:] + tn[:-1]), side="right") - 1
    np.testing.assert_array_equal(tg, np.array(taus)[owner])
    # nodes shared by both grids keep their states
    shared = np.isin(np.round(tn, 9), np.round(t, 9))
    np.testing.assert_allclose(xg[shared], x, rtol=0, atol=1e-12)
    same = regrid(sol, coarse)  # the same grid: the arrays themselves
    assert same[0] is sol.x and same[1] is sol.tau


def test_model_symmetry_is_checked_not_assumed(seed_params, monkeypatch):
    pytest.importorskip("casadi")
    assert is_mirror_symmetric(seed_params)
    assert is_mirror_symmetric(AcrobotParams.seed_example())
    from atlas_balance.analysis.limit import problem

    real = problem.casadi_dynamics

    def offset_gravity(params):  # a posture offset: gravity about q1 = 0.05 rad, not upright
        import casadi as ca

        f = real(params)
        x, tau = ca.SX.sym("x", 4), ca.SX.sym("tau")
        return ca.Function("f", [x, tau], [f(x + ca.vertcat(0.05, 0, 0, 0), tau)])

    monkeypatch.setattr(problem, "casadi_dynamics", offset_gravity)
    assert not is_mirror_symmetric(seed_params)


@pytest.fixture(scope="module")
def graded_limit():
    pytest.importorskip("casadi", reason="casadi extra not installed (atlas-balance[optimize])")
    p = AcrobotParams.seed_example()
    return p, physical_limit(p, Limits(q2_max=0.6), GRADED), physical_limit(p, Limits(q2_max=0.6), GRADED,
                                                                              symmetry=False)


def test_mirrored_direction_equals_a_real_solve(graded_limit):
    """On the symmetric model the negative lean's mirror image of the positive solution is what
    the real search toward -q1 finds: the same lean, the same torque history mirrored."""
    _, mirrored, solved = graded_limit
    assert mirrored.mirrored and not solved.mirrored
    assert mirrored.solutions["negative"].extra.get("mirrored") and not solved.solutions["negative"].extra.get("mirrored")
    assert mirrored.max_lean_negative == pytest.approx(solved.max_lean_negative, rel=1e-6)
    assert mirrored.max_lean_negative == -mirrored.max_lean_positive
    a, b = mirrored.solutions["negative"], solved.solutions["negative"]
    np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=1e-3 * np.max(np.abs(b.tau)))
    # the nodes agree to 2 % of their range: the optimum's late, slack part is not unique
    for j in range(4):
        np.testing.assert_allclose(a.x[:, j], b.x[:, j], rtol=0, atol=0.02 * float(np.max(np.abs(b.x[:, j]))))
    for res in (mirrored, solved):
        assert all(rp.ok for rp in res.replays.values())


def test_graded_grid_lifts_the_coarse_limit_and_replays(graded_limit):
    """Coarse to fine: the graded grid contains every coarse torque history, so its optimum is
    at least the coarse one; the replay (closed loop round the NLP's trajectory, in the
    simulator's kernel) certifies it with corrections far below the torques."""
    p, res, _ = graded_limit
    sol = res.solutions["positive"]
    coarse = sol.extra["coarse_scale"]
    assert coarse is not None and sol.scale >= coarse * (1 - 1e-9)
    # and the coarse search alone gives the coarse number
    alone = max_recoverable_scale(p, (1.0, 0, 0, 0), Limits(q2_max=0.6), GRADED.coarse)
    assert alone.scale == pytest.approx(coarse, rel=1e-6)
    for key in ("positive", "negative"):
        rp = res.replays[key]
        assert rp.ok and rp.feedback and rp.final_error < 1e-4, rp.to_json()
        assert rp.max_abs_correction < 1e-3 * rp.max_abs_tau2
        assert rp.max_abs_q2 <= 0.6 * (1 + 1e-3)
    # the open-loop replay of the same torques is a different, weaker check: it may drift, but a
    # torque history 10 % short fails either way
    bad = replace(sol, tau=sol.tau * 0.9)
    assert not replay(p, bad, Limits(q2_max=0.6), feedback=False).ok


@pytest.mark.slow
def test_converged_default_settings_certify_by_replay():
    """The default (converged) discretisation for |q2| <= 0.6 on the note's example: the
    limit of docs/physical-limit.md, certified by the replay in both directions."""
    pytest.importorskip("casadi")
    p = AcrobotParams.seed_example()
    res = physical_limit(p, Limits(q2_max=0.6))
    assert res.max_lean_positive == pytest.approx(0.0378, abs=2e-4)
    assert res.max_lean_negative == -res.max_lean_positive
    for rp in res.replays.values():
        assert rp.ok and rp.final_error < 1e-4 and rp.max_abs_correction < 1e-2


@pytest.mark.slow  # spawns worker processes (the project's convention: those tests are slow-marked)
def test_workers_give_the_answer_of_one_process(seed_params):
    """Rays are independent NLPs: on 2 worker processes the boundary is the one of 1 process,
    bit for bit; with symmetry half the rays are mirror images of the other half."""
    pytest.importorskip("casadi")
    kw = dict(limits=Limits(q2_max=0.6), n_rays=4, settings=TINY_GRADED, box=((-0.1, 0.1), (-0.5, 0.5)))
    one = limit_boundary_on_slice(seed_params, workers=1, **kw)
    two = limit_boundary_on_slice(seed_params, workers=2, **kw)
    np.testing.assert_array_equal(one.radius, two.radius)
    np.testing.assert_array_equal(one.points, two.points)
    assert one.mirrored.tolist() == [False, False, True, True]
    np.testing.assert_array_equal(one.points[2:], -one.points[:2])
    full = limit_boundary_on_slice(seed_params, workers=1, symmetry=False, **kw)
    assert not full.mirrored.any()
    np.testing.assert_allclose(full.radius, one.radius, rtol=1e-6)


def test_mirror_is_an_involution():
    from atlas_balance.analysis.limit.problem import LimitSolution

    sol = LimitSolution(scale=0.03, x0=np.array([0.03, 0, 0, 0]), t=np.arange(3.0), x=np.ones((3, 4)),
                        tau=np.array([1.0, -2.0]), success=True, return_status="", iterations=1, bounds={},
                        settings={}, terminal_error=0.0)
    m = mirror(sol)
    assert m.scale == sol.scale and m.extra["mirrored"]
    np.testing.assert_array_equal(m.x0, -sol.x0)
    np.testing.assert_array_equal(mirror(m).tau, sol.tau)
    assert math.isfinite(m.scale)
