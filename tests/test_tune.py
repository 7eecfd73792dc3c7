"""Gain tuning: the objective is the success fraction on the test states, the search is seeded
and reported, it keeps the default as a candidate, improves a region when a better gain set is
in the box, and the CLI reports bad limits with exit 2."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from cli_helpers import run_main
from figcheck import assert_png_size, legend_texts

from atlas_balance import SimulationOptions, make_controller, simulate
from atlas_balance.analysis.tune import (
    GainRange, TuneError, default_box, evaluate, grid_states, largest_lean_at_rest, tune,
)
from atlas_balance.analysis.capture import capture_lean_bound
from atlas_balance.errors import InputError

LIMITS = SimulationOptions(q2_limit=0.6)


def _strip(rep):
    rep = rep.to_json()
    rep.pop("elapsed_s")
    return json.dumps(rep, sort_keys=True, default=str)


def test_grid_states_and_default_box(seed_params):
    X = grid_states(0.04, 0.1, (5, 3))
    assert X.shape == (15, 4)
    assert np.all(X[:, 1] == 0) and np.all(X[:, 3] == 0)
    assert X[:, 0].min() == -0.04 and X[:, 0].max() == 0.04
    assert sorted(set(X[:, 2])) == [-0.1, 0.0, 0.1]
    span, rate = default_box(seed_params, 0.6)
    assert span == pytest.approx(1.2 * capture_lean_bound(seed_params, 0.6))
    assert default_box(seed_params, math.inf)[0] == 0.2
    with pytest.raises(InputError):
        grid_states(2.0, 0.1, 3)
    with pytest.raises(InputError):
        grid_states(0.1, 0.1, 0)


def test_objective_is_success_fraction(seed_params):
    X = grid_states(0.04, 0.05, (5, 2))
    ev = evaluate(seed_params, "sliding-pd", {}, X, 4.0, LIMITS)
    ctrl = make_controller("sliding-pd", seed_params)
    ok = [simulate(seed_params, ctrl, x, 4.0, LIMITS).status == "balanced" for x in X]
    assert ev.n_success == sum(ok)
    assert ev.success_fraction == pytest.approx(np.mean(ok))
    assert list(ev.success) == ok
    assert 0 < ev.success_fraction < 1  # the limit binds somewhere on this grid


def test_search_is_seeded_reported_and_keeps_default(seed_params):
    kw = dict(options=LIMITS, grid=(3, 1), duration=3.0, budget=4, lean_scan=False)
    a = tune(seed_params, "sliding-torque", seed=1, **kw)
    b = tune(seed_params, "sliding-torque", seed=1, **kw)
    c = tune(seed_params, "sliding-torque", seed=2, **kw)
    assert _strip(a) == _strip(b)
    assert [x.gains for x in a.candidates] != [x.gains for x in c.candidates]
    assert len(a.candidates) == 4
    first = a.candidates[0]
    assert first.phase == "default" and first.gains == {"lam": 4.0, "uhat": 100.0, "sigma_lin": 10.0}
    assert a.default is first
    for cand in a.to_json()["candidates"]:
        assert list(cand) == ["index", "phase", "gains", "success_fraction", "n_success", "mean_settle_time",
                              "status_counts", "objective"]
    assert a.best.score.success_fraction == max(x.score.success_fraction for x in a.candidates)
    assert a.best.score.success_fraction >= a.default.score.success_fraction


def test_search_finds_a_larger_region(seed_params):
    """Leans at rest of 0.024 rad: the default gains hit the 0.6 rad waist limit, gains with a
    slower surface and a sharper boundary layer (inside this box) recover them."""
    states = np.array([[0.024, 0, 0, 0], [-0.024, 0, 0, 0]])
    space = (GainRange("lam", 2.8, 3.4), GainRange("uhat", 500.0, 1000.0), GainRange("sigma_lin", 0.5, 1.5))
    rep = tune(seed_params, "sliding-torque", options=LIMITS, states=states, duration=5.0, budget=4,
               seed=0, space=space, method="random", lean_scan=False)
    assert rep.default.score.success_fraction == 0.0
    assert rep.best.score.success_fraction == 1.0


def test_de_respects_budget_and_lqr_gains(seed_params):
    rep = tune(seed_params, "lqr", options=LIMITS, grid=(3, 1), duration=2.0, budget=5, seed=0,
               method="de", lean_scan=False)
    assert len(rep.candidates) == 5
    g = rep.best.gains
    assert len(g["Q"]) == 4 and g["R"] > 0
    make_controller("lqr", seed_params, **g)  # the reported gains are usable as they are
    # de's first member is the default clipped to the box: the true default is evaluated apart
    assert rep.default.index is None and rep.default.gains == {"Q": (10.0, 10.0, 1.0, 1.0), "R": 1.0}


def test_default_candidate_is_the_robots_default(seed_params):
    """An identified robot has its own default gains (docs/gains.md): the default candidate is
    them, also in the tuple entries a search box leaves out."""
    atlas = replace(seed_params, robot="atlas")
    want = make_controller("lqr", atlas).gains
    assert want.Q != make_controller("lqr", seed_params).gains.Q  # the rule differs: not vacuous
    space = (GainRange("Q_q2", 1e-2, 1e4), GainRange("R", 1e-3, 1e2))
    rep = tune(atlas, "lqr", options=LIMITS, grid=(3, 1), duration=1.0, budget=2, seed=0, space=space,
               method="random", lean_scan=False)
    assert rep.default.gains == {"Q": want.Q, "R": want.R}
    other = rep.candidates[1].gains
    assert other["Q"][0] == want.Q[0] and other["Q"][2:] == want.Q[2:] and other["Q"][1] != want.Q[1]
    with pytest.raises(TuneError, match="Q_x"):
        tune(atlas, "lqr", space=(GainRange("Q_x", 1.0, 2.0),), grid=(2, 1), budget=1, lean_scan=False)


def test_lean_scan(seed_params):
    res = largest_lean_at_rest(seed_params, "sliding-pd", {}, LIMITS, 4.0, 0.04, n=20)
    assert res.positive == res.negative == res.both  # the acrobot is symmetric
    assert 0.018 <= res.both <= 0.024  # the defaults recover about 0.022 rad with a 0.6 rad waist
    assert res.resolution == 0.04 / 20


@pytest.mark.parametrize("kw, needle", [
    ({"budget": 0}, "budget"), ({"method": "grid"}, "grid"), ({"seed": -1}, "seed"),
])
def test_bad_settings(seed_params, kw, needle):
    with pytest.raises(TuneError, match=needle):
        tune(seed_params, "sliding-pd", grid=(2, 1), lean_scan=False, **kw)
    with pytest.raises(InputError, match="switching"):
        tune(seed_params, "switching", budget=1)
    with pytest.raises(InputError, match="lam"):
        GainRange("lam", 2.0, 1.0)


def test_cli_writes_report(tmp_path):
    out = tmp_path / "tune.json"
    p = run_main("tune", "--params", "seed-example", "--controller", "sliding-pd", "--q2-limit", "0.6",
             "--budget", "3", "--seed", "4", "--grid", "3x1", "--duration", "3", "--no-lean-scan",
             "--out", str(out), "--plot", "tune.png", "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert_png_size(tmp_path / "tune.png", 3 * 4.6, 3.8, 110)  # decoded: scores and both maps
    rep = json.loads(out.read_text())
    # the maps behind the figure are the scores: their means are the success fractions
    for key in ("default", "best"):
        assert np.mean(rep["maps"][f"{key}_success"]) == pytest.approx(rep[key]["success_fraction"])
    assert np.shape(rep["maps"]["best_success"]) == (3, 1) and len(rep["maps"]["q1"]) == 3
    assert rep["seed"] == 4 and rep["budget"] == 3 and len(rep["candidates"]) == 3
    assert rep["limits"]["q2_limit"] == 0.6 and rep["limits"]["tau_max"] is None  # inf -> null
    assert rep["test_grid"]["shape"] == [3, 1]
    assert "--controller sliding-pd --lam" in p.stdout
    assert p.stderr == ""


@pytest.mark.parametrize("args, needle", [
    (["--q2-limit", "-0.6"], "-0.6"),
    (["--tau-max", "0"], "--tau-max: '0'"),
    (["--q2d-limit", "fast"], "fast"),
    (["--budget", "0"], "--budget: '0'"),
    (["--controller", "switching"], "switching"),
    (["--grid", "3x0"], "3x0"),
    (["--params", "nofile.toml"], "nofile.toml"),
    (["--plot", "tune.jpg"], "tune.jpg"),
])
def test_cli_bad_input_exits_2(tmp_path, args, needle):
    p = run_main("tune", "--budget", "1", "--grid", "2x1", "--duration", "1", "--no-lean-scan", *args, cwd=tmp_path)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr


class _Stream:
    def __init__(self, tty):
        self.tty, self.text = tty, ""

    def isatty(self):
        return self.tty

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_line_progress_only_on_a_terminal():
    from atlas_balance.cli.common import LineProgress

    tty, pipe, quiet = _Stream(True), _Stream(False), _Stream(True)
    for stream, q in ((tty, False), (pipe, False), (quiet, True)):
        prog = LineProgress("tune", quiet=q, stream=stream, every=0.0)
        prog(1, 2, "a")
        prog(2, 2, "b")
    assert tty.text.count("\n") == 2 and "tune: 2/2" in tty.text and tty.text.endswith("b\n")
    assert pipe.text == "" and quiet.text == ""


def _tune_report(maps=True):
    """What plot_tuning reads of a TuneReport: four candidates and, with ``maps``, a 3 x 2 test grid."""
    cands = [SimpleNamespace(index=i, phase=ph, score=SimpleNamespace(success_fraction=f))
             for i, (ph, f) in enumerate([("default", 0.25), ("global", 0.5), ("global", 0.375), ("local", 0.625)])]
    return SimpleNamespace(
        controller="sliding-pd", method="random-local", seed=7, candidates=cands, default=cands[0], best=cands[3],
        maps=SimpleNamespace(q1=[-0.02, 0.0, 0.02], q1d=[-0.1, 0.1], omega=2.7, default_success=[[0, 1], [1, 1], [0, 0]],
                             best_success=[[1, 1], [1, 1], [0, 1]]) if maps else None,
        capture_bound=0.04 if maps else None,
    )


def test_plot_tuning_figure():
    """The scores in the order evaluated with the best so far and the default's level; the maps
    of the test grid (success 1, else 0) under the default and the best gains, with the
    capture band."""
    import matplotlib.pyplot as plt

    from atlas_balance.plotting import close_figure
    from atlas_balance.plotting.tune_plots import plot_tuning

    fig = plot_tuning(_tune_report())
    scores, default, best = fig.axes
    assert scores.get_title() == "sliding-pd: random-local search, seed 7"
    assert legend_texts(scores) == ["default", "global", "local", "best so far", "default gains"]
    dots = np.vstack([c.get_offsets() for c in scores.collections])
    assert sorted(map(tuple, dots)) == [(0, 0.25), (1, 0.5), (2, 0.375), (3, 0.625)]
    step, level = scores.get_lines()
    assert list(step.get_ydata()) == [0.25, 0.5, 0.5, 0.625] and list(level.get_ydata()) == [0.25, 0.25]
    assert default.get_title() == "default gains: 25.0% balanced"
    assert best.get_title() == "best gains: 62.5% balanced"
    np.testing.assert_array_equal(np.asarray(default.collections[0].get_array()).reshape(2, 3),
                                  np.array(_tune_report().maps.default_success, float).T)
    band = best.get_lines()[0]  # q1_dot = omega (bound - q1)
    np.testing.assert_allclose(band.get_ydata(), 2.7 * (0.04 - np.array([-0.02, 0.0, 0.02])))
    assert legend_texts(best) == ["linear capture bound"]
    close_figure(fig)
    fig = plot_tuning(_tune_report(maps=False))  # no maps: the scores alone
    assert len(fig.axes) == 1
    close_figure(fig)
    given = plt.figure()
    assert plot_tuning(_tune_report(), fig=given) is given and len(given.axes) == 3
    plt.close(given)


def test_the_searchs_own_candidates_do_not_warn_and_a_users_far_off_gains_still_do(seed_params):
    """tune generates gains far from the defaults on purpose (its box spans decades): no
    GainScaleWarning for those; the same gains given by a user still warn."""
    import warnings

    from atlas_balance.controllers.sliding_mode import FAR_OFF, GainScaleWarning

    default = make_controller("sliding-pd", seed_params).gains.sigma_lin
    with warnings.catch_warnings():
        warnings.simplefilter("error", GainScaleWarning)
        rep = tune(seed_params, "sliding-pd", grid=(3, 1), duration=0.5, budget=6, seed=0, lean_scan=False)
    far = [c.gains for c in rep.candidates if not default / FAR_OFF <= c.gains["sigma_lin"] <= default * FAR_OFF]
    assert far, "no candidate far off: the test would prove nothing"
    with pytest.warns(GainScaleWarning, match="sigma_lin"):
        make_controller("sliding-pd", seed_params, **far[0])


def test_the_command_line_shows_a_far_off_gain_as_one_warning_line_and_tune_none():
    r = run_main("simulate", "--sigma-lin", "0.1", "--duration", "0.2")
    assert r.returncode == 0, r.stderr
    assert r.stderr.splitlines() == [r.stderr.splitlines()[0]] and r.stderr.startswith(
        "atlas-balance: warning: sliding-mode gains far from this robot's defaults: sigma_lin=0.1"), r.stderr
    assert "GainScaleWarning" not in r.stderr and ".py:" not in r.stderr
    r = run_main("tune", "--grid", "3x1", "--duration", "0.5", "--budget", "6", "--no-lean-scan", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "warning" not in r.stderr.lower(), r.stderr
