"""The 3D physical limit by CMA-ES (atlas.limit3d; docs/limit-aware.md, "The 3D physical limit").

The stroke's mathematics (set-points within the range, finite, continuous, its rate the
derivative of its position, monotone between its end points) and the controller's hand-over
need no simulator; the 3D cases (no stroke = limit-aware's own run, a tiny search on an easy
lean) skip without MuJoCo, cma or the Atlas URDF."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atlas_balance.atlas import limit3d as L
from atlas_balance.controllers.base import Command
from atlas_balance.model.limits import WaistLimits

any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
params = st.lists(any_float, min_size=6, max_size=6)
Q2_MAX = 0.5226


@settings(max_examples=300, deadline=None)
@given(params, st.sampled_from([1.0, -1.0]), st.floats(-2.0, 2.0) | any_float,
       st.lists(st.floats(0.0, 3.0), min_size=1, max_size=20))
def test_setpoints_stay_in_range_and_finite_for_any_parameters(x, side, q2_start, ts):
    s = L.Stroke.from_vector(x)
    for name in L.PARAM_NAMES:
        v = getattr(s, name)
        lo, hi = L.AMP_BOUNDS if name.startswith("a") else L.DURATION_BOUNDS
        assert lo <= v <= hi
    for t in ts:
        q, qd = s.setpoint(t, side, Q2_MAX, q2_start)
        if t < s.handover_time:
            assert math.isfinite(q) and math.isfinite(qd)
            assert -Q2_MAX <= q <= Q2_MAX
        else:
            assert math.isnan(q) and math.isnan(qd)  # after the stroke: none (the hand-over)
    assert s.setpoint(-1.0, side, Q2_MAX, q2_start) == s.setpoint(0.0, side, Q2_MAX, q2_start)
    # and as commands of the controller, whatever it measures, until the hand-over
    rec = _Recorder()
    c = L.StrokeController(s, side, Q2_MAX, 1000.0, 50.0, rec)
    c.reset(0.0, (0.01, q2_start), (math.nan, 0.0), 0.001)
    for t in sorted(ts):
        cmd = c(t, (math.nan, q2_start), (math.inf, -math.inf))
        if t < s.handover_time - 0.0005:
            assert all(math.isfinite(v) for v in cmd[:5]) and abs(cmd.q2_ref) <= Q2_MAX
            assert (cmd.tau_ff, cmd.kp, cmd.kv) == (0.0, 1000.0, 50.0)
        else:
            assert cmd.tau_ff == 1.0 and len(rec.resets) == 1  # handed over, once


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), st.lists(st.floats(0.05, 0.8), min_size=3, max_size=3),
       st.sampled_from([1.0, -1.0]), st.floats(-0.3, 0.3))
def test_setpoint_is_a_continuous_bang_bang_move_through_its_targets(amps, durs, side, q2_start):
    """Each move goes from the previous target to side * a_i * q2_max, continuous in position
    (also across segments), its rate the derivative of its position (central differences),
    zero rate at both ends, monotone between its end points with peak acceleration
    4 delta / t_i^2."""
    s = L.Stroke(amps[0], durs[0], amps[1], durs[1], amps[2], durs[2])
    t = np.linspace(0.0, s.handover_time - 1e-9, 2001)
    qs = np.array([s.setpoint(ti, side, Q2_MAX, q2_start) for ti in t])
    q, qd = qs[:, 0], qs[:, 1]
    h = t[1] - t[0]
    # continuity: no jump larger than the peak rate times the step
    assert np.max(np.abs(np.diff(q))) <= np.max(np.abs(qd)) * h * 1.01 + 1e-12
    # rate = derivative of position
    fd = (q[2:] - q[:-2]) / (2 * h)
    peak_acc = max(4 * abs(side * a * Q2_MAX - p) / d ** 2 for a, d, p in
                   zip(amps, durs, [q2_start] + [side * a * Q2_MAX for a in amps[:2]]))
    assert np.max(np.abs(fd - qd[1:-1])) <= peak_acc * h * 1.01 + 1e-9
    # at each segment's end the target, at rest
    edge, start = 0.0, q2_start
    for a, d in zip(amps, durs):
        target = side * a * Q2_MAX
        mid = s.setpoint(edge + 0.5 * d, side, Q2_MAX, q2_start)[0]
        assert mid == pytest.approx(0.5 * (start + target), abs=1e-12)  # symmetric bang-bang
        edge += d
        if edge < s.handover_time - 1e-9:
            q_end, qd_end = s.setpoint(edge, side, Q2_MAX, q2_start)
            assert q_end == pytest.approx(target, abs=1e-12) and qd_end == pytest.approx(0.0, abs=1e-9)
        seg = (t >= edge - d) & (t < edge)
        dq = np.diff(q[seg])
        assert np.all(dq * np.sign(target - start) >= -1e-12)  # monotone toward the target
        start = target


def test_the_stroke_points_toward_the_fall_on_each_side():
    s = L.Stroke(a1=0.5, t1=0.4)
    assert s.setpoint(0.399, 1.0, Q2_MAX)[0] > 0.0 > s.setpoint(0.399, -1.0, Q2_MAX)[0]
    assert s.setpoint(0.1, 1.0, Q2_MAX)[1] > 0.0  # the waist bends toward the lean's side (+ = left)


class _Recorder:
    """A stand-in hand-over controller that records its reset and calls."""

    def __init__(self):
        self.resets, self.calls = [], []

    def reset(self, t0, q, qd, dt):
        self.resets.append((t0, tuple(q), tuple(qd), dt))

    def __call__(self, t, q, qd):
        self.calls.append(t)
        return Command(1.0, 0.0, 0.0, 0.0, 0.0)


def test_controller_hands_over_at_the_end_of_the_stroke_with_the_measured_state():
    rec = _Recorder()
    s = L.Stroke(a1=0.5, t1=0.01, a2=0.5, t2=0.005)
    c = L.StrokeController(s, -1.0, Q2_MAX, 1000.0, 50.0, rec)
    dt = 0.001
    c.reset(0.0, (0.01, 0.0), (0.0, 0.0), dt)
    assert not rec.resets
    cmds = [c(k * dt, (0.01, 0.001 * k), (0.0, 0.1), ) for k in range(20)]
    assert c.handed_over_at == pytest.approx(0.015)
    assert rec.resets == [(c.handed_over_at, (0.01, 0.015), (0.0, 0.1), dt)]
    for k, cmd in enumerate(cmds):
        if k * dt < 0.015 - 1e-9:
            assert (cmd.tau_ff, cmd.kp, cmd.kv) == (0.0, 1000.0, 50.0) and cmd.q2_ref <= 0.0
        else:
            assert cmd.tau_ff == 1.0  # the hand-over controller's command
    c2 = L.StrokeController(L.NO_STROKE, 1.0, Q2_MAX, 1000.0, 50.0, _Recorder())
    c2.reset(0.0, (0.02, 0.0), (0.0, 0.0), dt)
    assert c2.handed_over_at == 0.0 and c2.handover.resets[0][1] == (0.02, 0.0)
    with pytest.raises(L.Limit3DError):
        L.StrokeController(s, 0.5, Q2_MAX, 1.0, 1.0, rec)


def _fake(status, t_end, settle=math.nan, q_last=(0.0, 0.0), qd_last=(0.0, 0.0)):
    t = np.linspace(0.0, t_end, 101)
    q = np.tile(q_last, (101, 1))
    qd = np.tile(qd_last, (101, 1))
    return SimpleNamespace(status=status, t=t, q=q, qd=qd, settle_time=settle)


def test_objective_orders_the_outcomes_and_is_monotone_in_the_fall_time():
    T = 3.5
    bal = L.objective(_fake("balanced", T, settle=2.0), T)
    uns = L.objective(_fake("unsettled", T, q_last=(0.02, 0.0)), T)
    uns_worse = L.objective(_fake("unsettled", T, q_last=(0.05, 0.0)), T)
    late = L.objective(_fake("fell", 3.0), T)
    early = L.objective(_fake("joint_limit", 0.2), T)
    assert -1.0 <= bal < 0.0 <= uns < uns_worse < 1.0 <= late < early <= 2.0
    assert bal == pytest.approx(2.0 / T - 1.0)
    assert uns == pytest.approx(2.0 / 3.0)  # e = 0.02 / 0.01 = 2 -> e / (1 + e)
    assert late == pytest.approx(2.0 - 3.0 / T)


# ---- the 3D runs ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ab(atlas_urdf, atlas_robot, mujoco):
    pytest.importorskip("cma", reason="cma not installed (pip install atlas-balance[mujoco])")
    from atlas_balance.atlas.sim import AtlasBalance

    return AtlasBalance(atlas_urdf, robot=atlas_robot)


@pytest.mark.parametrize("lean", [0.012, -0.0145])
def test_no_stroke_is_limit_aware_own_run(ab, lean):
    """All durations zero: the hand-over at t = 0 with the measured state, so the Python loop
    runs limit-aware's compiled law on the same states: the same run, tick for tick."""
    own = ab.run("limit-aware", lean=lean, duration=2.5)
    ctrl = L.stroke_controller(ab, L.NO_STROKE, math.copysign(1.0, lean))
    via = ab.run(ctrl, lean=lean, duration=2.5)
    assert ctrl.handed_over_at == 0.0
    assert via.status == own.status
    assert via.t.shape == own.t.shape
    np.testing.assert_array_equal(via.q, own.q)
    np.testing.assert_array_equal(via.back_torque, own.back_torque)


def test_stroke_runs_through_the_loop_and_hands_over_on_time(ab):
    s = L.Stroke(a1=0.3, t1=0.2, a2=0.3, t2=0.05)
    res, t_h = L.replay(ab, s, 0.004, duration=0.6)
    assert t_h == pytest.approx(0.25, abs=ab.control_dt)
    k = np.searchsorted(res.t, 0.2)  # end of the first move: the waist near its target (servo lag)
    assert res.q[k, 1] == pytest.approx(0.3 * ab.limits.q2_max, abs=0.05)
    assert res.extra["held_commands"] == 0


@pytest.mark.slow
def test_tiny_search_finds_an_easy_lean_feasible(ab):
    """From 5 mrad, CMA-ES itself (without the no-stroke candidate) finds a balancing stroke
    within a small budget, and the result serialises as strict JSON."""
    s = L.search_lean(ab, 0.005, evaluations=60, restarts=1, duration=3.5, extra_candidates=(), quiet=True)
    assert s.feasible and s.best_status == "balanced" and s.evaluations <= 60
    assert s.best_stroke.handover_time > 0.0
    json.dumps(s.to_json(), allow_nan=False)
    res, _ = L.replay(ab, s.best_stroke, 0.005, duration=3.5)
    assert res.status == "balanced"  # the search's verdict replays (deterministic simulation)


@pytest.mark.slow
def test_bisection_keeps_the_bracket(ab):
    r = L.physical_limit_3d(ab, "right", 0.004, 0.006, iterations=1, evaluations=4, restarts=0, quiet=True)
    assert r.lower_bound <= r.estimate < r.ceiling
    assert r.resolution == pytest.approx(0.001)
    assert len(r.leans) == 1 and r.leans[0].lean == pytest.approx(-0.005)
    json.dumps(r.to_json(), allow_nan=False)


def test_bad_arguments(ab):
    with pytest.raises(L.Limit3DError):
        L.physical_limit_3d(ab, "up", 0.01)
    with pytest.raises(L.Limit3DError):
        L.physical_limit_3d(ab, "left", 0.03, 0.02)
    with pytest.raises(L.Limit3DError):
        L.search_lean(ab, 0.0)


# ---- the script's input checks (before any run) --------------------------------------------

def _script():
    import importlib.util
    from pathlib import Path

    p = Path(__file__).resolve().parents[1] / "scripts" / "limit3d.py"
    spec = importlib.util.spec_from_file_location("limit3d_script", p)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("extra, word", [
    (["--sides", "up"], "'up'"),
    (["--evaluations", "0"], "--evaluations 0"),
    (["--duration", "nan"], "--duration nan"),
    (["--ceiling", "0.5"], "--ceiling 0.5"),
    (["--refine-from", "/nonexistent.json"], "--refine-from"),
])
def test_script_refuses_bad_input_in_one_line(tmp_path, capsys, extra, word):
    urdf = tmp_path / "robot.urdf"
    urdf.write_text("<robot name='x'/>")
    out = tmp_path / "r.json"
    rc = _script().main(["--urdf", str(urdf), "--out", str(out), *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and word in err[0]
    assert not out.exists() and not list(tmp_path.glob("*.png"))


# ---- the search on a plant whose limit is known ----------------------------------------------

class _KnownLimit:
    """A stand-in for AtlasBalance whose run balances iff |lean| <= 0.012 + 0.004 a1 min(t1 / 0.1, 1)
    (so the limit over all strokes is 0.016 rad, reached only with a1 = 1, t1 >= 0.1 s), and
    otherwise falls the sooner the further the lean is beyond what the stroke allows."""

    limits = WaistLimits(q2_max=Q2_MAX)
    control_dt = 0.001

    def __init__(self):
        self.runs = 0

    def controller(self, name):
        return _Recorder(), {"kp": 1000.0, "kv": 50.0}

    def run(self, ctrl, lean, duration):
        self.runs += 1
        s = ctrl.stroke
        margin = 0.012 + 0.004 * s.a1 * min(s.t1 / 0.1, 1.0) - abs(lean)
        if margin >= 0:
            return _fake("balanced", duration, settle=1.0)
        return _fake("fell", duration * math.exp(-300.0 * -margin))


def test_search_finds_the_known_limit_and_spends_the_budget_only_where_infeasible():
    fake = _KnownLimit()
    r = L.physical_limit_3d(fake, "left", 0.012, 0.0195, iterations=3, evaluations=120, restarts=3, quiet=True)
    # mids: 0.01575 (needs a1 min(t1/0.1, 1) >= 0.9375: found), 0.017625 and 0.0166875 (beyond 0.016)
    assert [round(s.lean, 7) for s in r.leans] == [0.01575, 0.017625, 0.0166875]
    assert [s.feasible for s in r.leans] == [True, False, False]
    assert r.estimate == pytest.approx(0.01575) and r.resolution == pytest.approx(0.0075 / 8)
    for s in r.leans[1:]:  # infeasible: the whole budget (and the no-stroke candidate), 1 + 3 runs
        assert s.evaluations == 121 and len(s.restart_best) == 4 and sum(s.restart_evaluations) == 120
        assert all(np.all(np.diff(h) <= 0) for h in s.restart_history)  # best-so-far never rises
    best = r.best_stroke
    assert best.a1 * min(best.t1 / 0.1, 1.0) >= 0.9375  # the stroke that balances 0.01575
    assert fake.runs == r.evaluations
    json.dumps(r.to_json(), allow_nan=False)


def test_refine_starts_from_the_best_stroke_at_the_first_unrecovered_lean():
    fake = _KnownLimit()
    r = L.physical_limit_3d(fake, "right", 0.012, 0.0195, iterations=2, evaluations=30, restarts=0, quiet=True)
    out = L.refine(fake, r.to_json(), evaluations=200, restarts=1, quiet=True)
    assert out["lean"] == pytest.approx(-0.017625) and not out["search"]["feasible"]
    assert out["estimate"] == out["estimate_before"] == pytest.approx(r.estimate)


def test_a_vanishing_segment_moves_at_a_finite_rate():
    """A segment a denormal number of seconds long (found by hypothesis) gives a finite rate."""
    from atlas_balance.atlas.limit3d import Stroke

    s = Stroke(a1=0.5, t1=1e-311, a2=0.2, t2=0.05)
    for t in (0.0, 5e-312, 1e-311, 0.01):
        q, qd = s.setpoint(t, 1.0, 0.5)
        assert math.isfinite(q) and math.isfinite(qd)
