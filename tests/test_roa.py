"""ROA sweeps: grid/box/fixed parsing, the grid's index order, seeded samples, area, NPZ arrays."""

from __future__ import annotations

import numpy as np
import pytest
from figcheck import legend_texts, png_shape

from atlas_balance import SimulationOptions, make_controller, simulate
from atlas_balance.analysis.roa import (
    RoaError, grid_states, parse_box, parse_fixed, parse_grid, roa_grid, roa_samples,
)

FAST = SimulationOptions(control_rate=250.0, settle_hold=0.2)


def test_parse_grid():
    axes = parse_grid("q1=-0.1:0.1:5, q1d=-0.5:0.5:3")
    assert [a for a, _ in axes] == ["q1", "q1d"]
    np.testing.assert_allclose(axes[0][1], np.linspace(-0.1, 0.1, 5))
    np.testing.assert_allclose(axes[1][1], [-0.5, 0.0, 0.5])


@pytest.mark.parametrize(
    "spec, match",
    [
        ("q1=-0.1:0.1", "LOW:HIGH:N"),
        ("q1=-0.1:0.1:81", "exactly two"),
        ("q1=-0.1:0.1:5,q1d=-1:1:5,q2=0:1:3", "exactly two"),
        ("q3=-0.1:0.1:5,q1d=-1:1:5", "unknown axis 'q3'"),
        ("q1=-0.1:0.1:1,q1d=-1:1:5", "N=1 must be >= 2"),
        ("q1=0.1:-0.1:5,q1d=-1:1:5", "must be < high"),
        ("q1=0.1:0.1:5,q1d=-1:1:5", "must be < high"),
        ("q1=a:0.1:5,q1d=-1:1:5", "'a' is not a number"),
        ("q1=-0.1:0.1:5.5,q1d=-1:1:5", "whole number"),
        ("q1=-0.1:0.1:5,q1=-1:1:5", "twice"),
        ("q1=-0.1:inf:5,q1d=-1:1:5", "not finite"),
        ("", "empty"),
        ("q1", "NAME="),
    ],
)
def test_bad_grids(spec, match):
    with pytest.raises(RoaError, match=match):
        parse_grid(spec)


def test_parse_box_and_fixed():
    assert parse_box("q1=-0.1:0.1,q2d=-1:1") == [("q1", -0.1, 0.1), ("q2d", -1.0, 1.0)]
    assert parse_fixed("q2=0.05,q2d=0") == {"q2": 0.05, "q2d": 0.0}
    assert parse_fixed("") == {} and parse_fixed(None) == {}
    for bad, match in (("q1=0:0", "must be < high"), ("x=0:1", "unknown axis"), ("q1=0:1:3", "LOW:HIGH")):
        with pytest.raises(RoaError, match=match):
            parse_box(bad)
    with pytest.raises(RoaError, match="not a number"):
        parse_fixed("q2=zero")


def test_swept_axis_cannot_be_fixed():
    with pytest.raises(RoaError, match="both swept and fixed"):
        grid_states(parse_grid("q1=-0.1:0.1:3,q1d=-1:1:3"), {"q1": 0.0})


def test_grid_index_order_matches_single_runs(seed_params):
    """status[i, j] is the run from (first axis value i, second axis value j), fixed values used."""
    ctrl = make_controller("sliding-pd", seed_params)
    axes = parse_grid("q1=-0.08:0.08:4,q2d=-0.6:0.6:3")
    r = roa_grid(seed_params, ctrl, axes, 1.5, FAST, fixed={"q2": 0.02, "q1d": 0.05})
    assert r.status.shape == (4, 3) and r.success.shape == (4, 3)
    assert r.batch.n_runs == 12
    for i, j in ((0, 0), (1, 2), (3, 1), (2, 0)):
        x = (axes[0][1][i], 0.02, 0.05, axes[1][1][j])
        s = simulate(seed_params, ctrl, x, 1.5, FAST)
        assert r.status[i, j] == s.status
        np.testing.assert_allclose(r.batch.final_state.reshape(4, 3, 4)[i, j], s.final_state, rtol=1e-12,
                                   atol=1e-12, equal_nan=True)


def test_area_and_summary(seed_params):
    ctrl = make_controller("sliding-pd", seed_params)
    r = roa_grid(seed_params, ctrl, "q1=-0.1:0.1:7,q1d=-0.5:0.5:7", 2.0, FAST)
    s = r.summary()
    assert s["success_fraction"] == pytest.approx(r.success.mean())
    assert 0 < s["success_fraction"] < 1  # the slice straddles the boundary of the region
    assert s["area"] == pytest.approx(s["success_fraction"] * 0.2 * 1.0)
    assert s["area_units"] == "rad * rad/s"
    assert s["n_runs"] == 49 and s["state_steps_per_second"] > 0
    d = r.arrays()
    assert d["status"].shape == (7, 7) and d["status"].dtype.kind == "U"
    np.testing.assert_allclose(d["q1"], np.linspace(-0.1, 0.1, 7))
    assert set(np.unique(d["status"])) <= {"unsettled", "balanced", "fell", "joint_limit", "diverged"}


def test_samples_are_seeded(seed_params):
    ctrl = make_controller("lqr", seed_params)
    box = "q1=-0.05:0.05,q1d=-0.2:0.2"
    a = roa_samples(seed_params, ctrl, box, 20, 1.0, FAST, fixed="q2=0.01", seed=4)
    b = roa_samples(seed_params, ctrl, box, 20, 1.0, FAST, fixed="q2=0.01", seed=4)
    c = roa_samples(seed_params, ctrl, box, 20, 1.0, FAST, fixed="q2=0.01", seed=5)
    np.testing.assert_array_equal(a.states, b.states)
    assert list(a.status) == list(b.status)
    assert not np.array_equal(a.states, c.states)
    assert np.all(np.abs(a.states[:, 0]) <= 0.05) and np.all(a.states[:, 1] == 0.01) and np.all(a.states[:, 3] == 0)
    assert a.summary()["area"] == pytest.approx(a.success_fraction * 0.1 * 0.4)


@pytest.mark.slow  # starts worker processes
def test_workers_equal_single_process(seed_params):
    ctrl = make_controller("sliding-torque", seed_params)
    a = roa_grid(seed_params, ctrl, "q1=-0.1:0.1:4,q1d=-0.5:0.5:4", 1.0, FAST)
    b = roa_grid(seed_params, ctrl, "q1=-0.1:0.1:4,q1d=-0.5:0.5:4", 1.0, FAST, workers=2, chunk_size=3)
    assert b.batch.backend == "processes"
    np.testing.assert_array_equal(a.status, b.status)
    assert np.array_equal(a.batch.final_state, b.batch.final_state, equal_nan=True)


def test_plots_grid_and_samples(seed_params, tmp_path):
    pytest.importorskip("matplotlib")
    from atlas_balance.plotting.roa_plots import plot_roa

    ctrl = make_controller("sliding-pd", seed_params)
    g = roa_grid(seed_params, ctrl, "q1=-0.1:0.1:5,q1d=-0.5:0.5:5", 0.5, FAST)
    s = roa_samples(seed_params, ctrl, "q1=-0.1:0.1", 15, 0.5, FAST, seed=1)  # one box axis
    from atlas_balance.plotting import close_figure
    from atlas_balance.simulation.status import STATUS_NAMES

    present = [n for n in STATUS_NAMES if np.any(g.batch.status_code == STATUS_NAMES.index(n))]
    fig = plot_roa(g, tmp_path / "g.png", seed_params, q2_limit=0.6, controller="sliding-pd")
    (ax,) = fig.axes
    (mesh,) = ax.collections[:1]
    # the map is the status codes, q1 along x and q1_dot along y
    np.testing.assert_array_equal(np.asarray(mesh.get_array()).reshape(5, 5), g.batch.status_code.reshape(5, 5).T)
    assert ax.get_xlabel() == "q1 [rad]" and ax.get_ylabel() == "q1_dot [rad/s]"
    assert ax.get_xlim() == (-0.1, 0.1) and ax.get_ylim() == (-0.5, 0.5)
    # the title names the controller, the limits and the run length (tests/test_figures_trust.py)
    assert ax.get_title().startswith(f"ROA of sliding-pd: success {100 * g.success_fraction:.1f}%")
    labels = legend_texts(ax)
    assert labels[:-1] == present and "q2 limit 0.6 rad" in labels[-1]
    close_figure(fig)
    assert png_shape(tmp_path / "g.png")  # decodes (bbox_inches="tight": the size follows the legend)
    # no waist limit: there is no capture bound to draw (the note's 0.6 rad does not apply)
    fig = plot_roa(g, None, seed_params, title="custom")
    assert not any("capture bound" in t for t in legend_texts(fig.axes[0]))
    assert fig.axes[0].get_title() == "custom" and not (tmp_path / "None").exists()
    close_figure(fig)
    # samples: one dot per state at its (q1, q1_dot); q1_dot was not sampled: the second axis
    fig = plot_roa(s, tmp_path / "s.png", seed_params, q2_limit=0.5)
    dots = fig.axes[0].collections[0]
    np.testing.assert_array_equal(dots.get_offsets(), s.states[:, [0, 2]])
    np.testing.assert_array_equal(dots.get_array(), s.batch.status_code)
    close_figure(fig)
    # drawn into a given axes, with the optimal-control limit over it
    import matplotlib.pyplot as plt

    outer, (a, b) = plt.subplots(1, 2)
    from types import SimpleNamespace

    lb = SimpleNamespace(points=np.array([[0.05, 0.0], [0.0, 0.3], [-0.05, 0.0], [0.0, -0.3]]),
                         success=np.array([True, True, True, False]))
    assert plot_roa(g, None, seed_params, q2_limit=0.6, limit_boundary=lb, ax=b) is outer
    assert len(outer.axes) == 2 and not a.has_data()
    ring = b.get_lines()[-1]
    np.testing.assert_array_equal(ring.get_xydata(), [[0.05, 0.0], [0.0, 0.3], [-0.05, 0.0], [0.05, 0.0]])
    assert legend_texts(b)[-1].startswith("optimal-control limit")
    plt.close(outer)
