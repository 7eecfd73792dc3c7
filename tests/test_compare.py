"""compare: controllers against the physical limit."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from cli_helpers import run_main
from figcheck import assert_png_size, legend_texts

from atlas_balance import AcrobotParams, make_controller
from atlas_balance.analysis.capture import capture_lean_bound
from atlas_balance.analysis.compare import (
    CompareError, compare_controllers, format_table, max_recoverable_lean, run_states,
)
from atlas_balance.analysis.limit import Limits, LimitSettings, effective_bounds
from atlas_balance.simulation import SimulationOptions, simulate

# what compare_controllers reads of a PhysicalLimit (limits |q2| <= 0.6 with the optimiser's caps)
FAKE_PHYSICAL = SimpleNamespace(max_lean_positive=0.0373, max_lean_negative=-0.0373, limits=Limits(q2_max=0.6),
                                bounds=effective_bounds(Limits(q2_max=0.6), LimitSettings(), AcrobotParams.seed_example()),
                                horizon=3.0)


def test_max_recoverable_lean_is_an_edge(seed_params):
    ctrl = make_controller("sliding-torque", seed_params)
    opts = SimulationOptions(q2_limit=0.6)
    lean = max_recoverable_lean(seed_params, ctrl, 1.0, opts, duration=8.0)
    assert 0.0 < lean < capture_lean_bound(seed_params, 0.6)
    assert simulate(seed_params, ctrl, [lean, 0, 0, 0], 8.0, opts).status == "balanced"
    assert simulate(seed_params, ctrl, [lean * 1.01, 0, 0, 0], 8.0, opts).status != "balanced"
    # no control never balances a lean
    assert max_recoverable_lean(seed_params, make_controller("none", seed_params), 1.0, opts) == 0.0


def test_run_states_matches_single_runs(seed_params):
    ctrl = make_controller("lqr", seed_params)
    opts = SimulationOptions(q2_limit=0.6)
    X = np.array([[0.01, 0, 0, 0], [0.03, 0, 0, 0], [0.0, 0, 0.05, 0]])
    ok = run_states(seed_params, ctrl, X, 8.0, opts).success
    for i, x in enumerate(X):
        r = simulate(seed_params, ctrl, x, 8.0, opts)
        assert ok[i] == (r.status == "balanced")


def test_compare_controllers_capture_area(seed_params, tmp_path):
    lim = Limits(q2_max=0.6)
    spec = {"axes": ("q1", "q1d"), "q1": (-0.1, 0.1), "q1d": (-0.5, 0.5), "n": 11}
    res = compare_controllers(seed_params, lim, ("none", "sliding-torque"), slice_spec=spec,
                              physical_area="capture", physical=FAKE_PHYSICAL)
    rows = {r.controller: r for r in res.rows}
    assert rows["none"].max_lean_positive == 0.0
    st = rows["sliding-torque"]
    assert st.max_lean_positive == pytest.approx(-st.max_lean_negative, rel=1e-3)
    assert st.lean_fraction_positive == pytest.approx(st.max_lean_positive / 0.0373)
    assert st.area_fraction == pytest.approx(st.roa_points / res.physical.area_points)
    assert 0 < st.area_fraction <= 1.0
    assert st.outside_physical_points == 0
    assert st.settle_time is not None and 0 < st.settle_time < 8
    assert res.to_json()["controllers"][1] == st.to_json() and list(st.to_json())[0] == "controller"
    # the capture band on the slice: |q1 + q1d/omega| < bound
    assert res.physical_mask.shape == (11, 11)
    assert res.physical_mask[5, 5] and not res.physical_mask[0, 5]
    table = format_table(res)
    assert "sliding-torque" in table and "physical limit" in table
    from atlas_balance.plotting import close_figure
    from atlas_balance.plotting.compare_plots import plot_comparison

    out = tmp_path / "c.png"
    fig = plot_comparison(res, out)
    ax, bx = fig.axes
    assert ax.get_title() == "standard slice (q2 = q2_dot = 0)" and ax.get_xlabel() == "q1 [rad]"
    assert legend_texts(ax) == ["physically recoverable (capture)", "none ROA", "sliding-torque ROA"]
    assert [t.get_text() for t in bx.get_xticklabels()] == ["none", "sliding-torque"]
    heights = [p.get_height() for p in bx.patches]  # bars grouped by measure, controllers in order
    keys = ("lean_fraction_positive", "lean_fraction_negative", "area_fraction")
    assert heights == pytest.approx([getattr(r, k) or 0.0 for k in keys for r in res.rows])
    assert legend_texts(bx) == ["max lean +", "max lean -", "ROA area on slice"]
    # an infinite limit reads "no limit" (with the optimiser's cap, when the physical limit had one)
    assert fig.get_suptitle() == ("controllers vs physical limit: |q2| <= 0.6 rad, |tau2| no limit (optimiser caps "
                                  "1962 N m), |q2_dot| no limit (optimiser caps 100 rad/s)")
    assert_png_size(out, 12, 5, 110)
    close_figure(fig)
    fig = plot_comparison(res, title="mine")  # no path: nothing written
    assert fig.get_suptitle() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["c.png"]
    close_figure(fig)


class ForwardingLQR:
    """A user's controller: a plain class (no base, no registered class) that forwards to the
    built-in LQR through reset and __call__ only, so it runs in the Python loop."""

    name = "forwarding-lqr"

    def __init__(self, params):
        self.inner = make_controller("lqr", params)

    def reset(self, t0, q, qd, dt):
        self.inner.reset(t0, q, qd, dt)

    def __call__(self, t, q, qd):
        return self.inner(t, q, qd)


@pytest.mark.slow  # over 10 s warm: the README's test command stays under 4 min
def test_a_user_controller_object_gives_the_builtin_row(seed_params):
    from atlas_balance.controllers import compiled_kernel
    from atlas_balance.plotting import close_figure
    from atlas_balance.plotting.compare_plots import plot_comparison

    lim = Limits(q2_max=0.6)
    kw = dict(slice_spec={"axes": ("q1", "q1d"), "q1": (-0.1, 0.1), "q1d": (-0.5, 0.5), "n": 5}, duration=4.0,
              physical_area="capture", physical=FAKE_PHYSICAL)
    mine = ForwardingLQR(seed_params)
    assert compiled_kernel(mine) is None  # the Python loop, not the compiled one
    res = compare_controllers(seed_params, lim, ["lqr", mine], **kw)
    ref, got = res.rows
    assert 0 < ref.max_lean_positive < 0.0373 and 0 < ref.roa_points < 25  # not vacuous
    assert got.controller == "forwarding-lqr"
    assert replace(got, controller="lqr") == ref
    np.testing.assert_array_equal(res.roa["forwarding-lqr"], res.roa["lqr"])
    fig = plot_comparison(res)  # a label without a colour of its own
    assert legend_texts(fig.axes[0])[-2:] == ["lqr ROA", "forwarding-lqr ROA"]
    close_figure(fig)
    # a mapping labels the rows as given
    res = compare_controllers(seed_params, lim, {"mine": mine}, **kw)
    assert [r.controller for r in res.rows] == ["mine"] and replace(res.rows[0], controller="lqr") == ref
    with pytest.raises(CompareError, match="labelled 'lqr'"):
        compare_controllers(seed_params, lim, ["lqr", make_controller("lqr", seed_params)], **kw)


def test_compare_rejects_bad_settings(seed_params):
    with pytest.raises(CompareError, match="physical_area"):
        compare_controllers(seed_params, Limits(), physical_area="guess", physical=FAKE_PHYSICAL)
    with pytest.raises(CompareError, match="reference_lean"):
        compare_controllers(seed_params, Limits(), reference_lean=2.0, physical=FAKE_PHYSICAL)
    with pytest.raises(CompareError, match="not Limits"):  # a physical limit for other limits
        compare_controllers(seed_params, Limits(), physical=FAKE_PHYSICAL, physical_area="capture")
    with pytest.raises(CompareError, match="workers"):
        compare_controllers(seed_params, Limits(q2_max=0.6), physical=FAKE_PHYSICAL, workers=0)


def _cli(*args, timeout=150, cwd=None):
    return subprocess.run([sys.executable, "-m", "atlas_balance", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)


@pytest.mark.parametrize("args, word", [
    (["--q2-limit", "-0.6"], "-0.6"),
    (["--q2-limit", "0"], "--q2-limit"),
    (["--tau-max", "x"], "x"),
    (["--controllers", "lqr,magic"], "magic"),
    (["--controllers", "lqr,no_such_module:Mine"], "no_such_module"),
    (["--grid", "1"], "--grid"),
    (["--reference-lean", "2"], "--reference-lean"),
    (["--plot", "out.jpg"], "out.jpg"),
])
def test_compare_cli_bad_input(args, word):
    r = run_main("compare", *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], r.stderr
    assert "Traceback" not in r.stderr


MY_CONTROLLER = """
from atlas_balance import AcrobotParams, make_controller


class Forwarding:
    name = "forwarding"

    def __init__(self, params):
        self.inner = make_controller("lqr", params)

    def reset(self, t0, q, qd, dt):
        self.inner.reset(t0, q, qd, dt)

    def __call__(self, t, q, qd):
        return self.inner(t, q, qd)
"""


@pytest.mark.slow  # over 10 s warm: the README's test command stays under 4 min
def test_compare_cli_json_and_png(tmp_path):
    pytest.importorskip("casadi")
    (tmp_path / "my_ctrl.py").write_text(MY_CONTROLLER)
    png = tmp_path / "cmp.png"
    r = _cli("compare", "--q2-limit", "0.6", "--controllers", "lqr,sliding-torque,my_ctrl:Forwarding", "--grid", "9",
             "--duration", "4", "--physical-area", "capture", "--intervals", "30", "--step", "0.01",
             "--fine-interval", "0.01", "--workers", "1",
             "--plot", str(png), "--json", cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    names = [row["controller"] for row in out["controllers"]]
    assert names == ["lqr", "sliding-torque", "forwarding"]
    assert {**out["controllers"][2], "controller": "lqr"} == out["controllers"][0]  # a user's LQR: the same row
    phys = out["physical"]
    assert 0 < phys["max_lean_positive"] < phys["capture_bound"]
    for row in out["controllers"]:
        assert row["max_lean_positive"] <= phys["max_lean_positive"]
        assert 0 <= row["lean_fraction_positive"] <= 1
    assert_png_size(png, 12, 5, 110)  # the comparison figure, decoded
    assert not math.isnan(out["reference_lean"])
