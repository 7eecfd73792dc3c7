"""Figures a reader can trust: each test checks, on the returned matplotlib Figure (or the file
written), a property whose absence once misled a new user (titles that name what was run,
bounds drawn only where they apply, axes that do not blow noise up into trends, runs that did
not balance announced, strips that show the motion)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from figcheck import close_all, legend_texts

from atlas_balance import AcrobotParams, make_controller
from atlas_balance.simulation import SimulationOptions


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    close_all()


@pytest.fixture(scope="module")
def atlas_params():
    """The acrobot identified from Atlas v5, arms down: what ``identify --posture arms-down
    --out`` writes (and ``figures --params`` reads)."""
    from conftest import SHARED

    urdf = SHARED / "atlas" / "atlas_v5.urdf"
    if not urdf.is_file():
        pytest.skip(f"Atlas URDF {urdf} is absent")
    from atlas_balance.identification import identify, load_urdf

    return identify(load_urdf(urdf), "right", "arms-down", 0.0).params


# --- figures --params for a real robot -------------------------------------------------------
def _finite_limits(fig):
    for ax in fig.axes:
        for lim in (ax.get_xlim(), ax.get_ylim()):
            assert all(math.isfinite(v) for v in lim), (ax.get_title(), lim)


def test_atlas_note_figures_balance_with_sensible_axes(atlas_params):
    """The identified Atlas: the runs use its default gains and a lean it can recover, so every
    figure's axes are finite and the angles stay within a fraction of a radian."""
    from atlas_balance.analysis import experiments as ex
    from atlas_balance.plotting.figures import note_figures

    assert not ex.is_note_example(atlas_params) and atlas_params.robot == "atlas"
    x0 = ex.figure_start(atlas_params)
    assert 0 < x0[0] < 0.059 / 2  # well inside the foot (the COM leaves it at 0.059 rad)
    said = []
    figs = note_figures(atlas_params, report=said.append)
    assert said == []  # every run balanced: nothing to announce
    for name, fig in figs.items():
        _finite_limits(fig)
        titles = [ax.get_title() for ax in fig.axes] + [fig.get_suptitle()]
        assert not any("DID NOT BALANCE" in t for t in titles), name
    for name in ("fig10_sliding_torque_angles.png", "fig15_sliding_pd_angles.png"):
        lo, hi = figs[name].axes[0].get_ylim()
        assert -1.5 < lo and hi < 1.5, (name, lo, hi)  # not x1e22 rad
    # Fig 5's contours are 100 N m apart for a robot with Kg1 ~ 1900 N m/rad (1 N m would merge)
    assert "100 N m steps" in legend_texts(figs["fig05_gravity_load.png"].axes[0])[1]


def test_a_run_that_falls_is_announced(atlas_params):
    from atlas_balance.plotting.figures import note_figures

    said = []
    figs = note_figures(atlas_params, x0=(0.03, 0.0, 0.0, 0.0), report=said.append)
    assert any(m.startswith("Figs 9-13: sliding-torque") and "did not balance" in m for m in said), said
    title = figs["fig10_sliding_torque_angles.png"].axes[0].get_title()
    assert "DID NOT BALANCE" in title and "fell" in title
    texts = [t.get_text() for t in figs["fig10_sliding_torque_angles.png"].axes[0].texts]
    assert any("did not balance: fell at t =" in t for t in texts)
    assert "DID NOT BALANCE" in figs["fig09_sliding_torque_states.png"].get_suptitle()
    _finite_limits(figs["fig10_sliding_torque_angles.png"])


@pytest.mark.slow  # over 10 s warm: the README's test command stays under 4 min
def test_figures_command_says_what_it_ran(atlas_params, tmp_path):
    params = tmp_path / "v5.toml"
    params.write_text(atlas_params.to_toml())
    r = subprocess.run([sys.executable, "-m", "atlas_balance", "figures", "--params", str(params), "--out",
                        str(tmp_path / "f")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "not the note's example" in r.stderr and "default gains" in r.stderr
    assert "did not balance" not in r.stderr
    assert len(list((tmp_path / "f").glob("fig*.png"))) == 12


def test_the_note_example_keeps_the_notes_runs(seed_params):
    from atlas_balance.analysis import experiments as ex

    assert ex.figure_start(seed_params) == ex.NOTE_X0
    assert ex.oscillation_scale(seed_params) == 1.0
    torque, pd = ex.sliding_mode_runs(seed_params)
    assert torque.status == pd.status == "balanced" and torque.q[0, 0] == 0.05


# --- the note's figures ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def note_runs():
    from atlas_balance.analysis import experiments as ex

    params = AcrobotParams.seed_example()
    torque, pd = ex.sliding_mode_runs(params)
    return params, torque, pd


def test_fig8_contours_in_the_legend_and_phases_apart(note_runs):
    from atlas_balance.analysis import experiments as ex
    from atlas_balance.plotting.figures import PHASE_COLOURS, fig8_switching

    params = note_runs[0]
    ax = fig8_switching(params, ex.switching_run(params)).axes[0]
    labels = legend_texts(ax)
    assert "g(1) = +1, +2 N m" in labels and "g(1) = -1, -2 N m" in labels
    assert len(set(PHASE_COLOURS)) == len(PHASE_COLOURS)  # freeze and freeze-2 no longer share green


def test_fig13_marks_where_sigma_stays_in_the_band(note_runs):
    from atlas_balance.plotting.figures import fig_sigma

    torque = note_runs[1]
    ax = fig_sigma(torque, 13, "sigma").axes[0]
    _, first, stays = ax.get_lines()
    t_first, t_stay = first.get_xdata()[0], stays.get_xdata()[0]
    sigma, t = torque.internals["sigma"], torque.t
    band = 0.05 * abs(sigma[0])
    assert t_first == pytest.approx(torque.reach_time)
    assert np.any(np.abs(sigma[t > t_first]) > band)  # the first crossing is not "reached for good"
    assert t_stay > t_first and np.all(np.abs(sigma[t >= t_stay]) <= band)
    labels = legend_texts(ax)
    assert any("5% of |sigma(0)|" in s for s in labels)


def test_fig15_has_the_pd_minus_torque_panel(note_runs):
    from atlas_balance.plotting.figures import fig_angles_difference

    _, torque, pd = note_runs
    fig = fig_angles_difference(pd, torque, 15, "joint angles")
    angles, diff = fig.axes
    assert angles.get_title() == "Fig 15: joint angles"
    d1, d2 = diff.get_lines()[:2]
    n = min(len(pd.t), len(torque.t))
    np.testing.assert_allclose(d1.get_ydata(), 1e3 * (pd.q[:n, 0] - torque.q[:n, 0]))
    np.testing.assert_allclose(d2.get_ydata(), 1e3 * (pd.q[:n, 1] - torque.q[:n, 1]))
    assert diff.get_ylabel() == "PD - torque [mrad]"
    # on its own scale: the difference is visible (the top panel's range is ~1000x larger)
    assert np.ptp(diff.get_ylim()) < 0.1 * 1e3 * np.ptp(angles.get_ylim())


# --- roa -----------------------------------------------------------------------------------------
FAST = dict(control_rate=200.0)


def _roa(params, name, **opts):
    from atlas_balance.analysis.roa import roa_grid

    return roa_grid(params, make_controller(name, params), "q1=-0.1:0.1:5,q1d=-0.5:0.5:5", 0.5,
                    SimulationOptions(**FAST, **opts))


def test_roa_title_names_controller_limits_duration(seed_params):
    from atlas_balance.plotting.roa_plots import plot_roa

    g = _roa(seed_params, "lqr", tau_max=50.0, q2_limit=0.6)
    title = plot_roa(g, None, seed_params, controller="lqr").axes[0].get_title()
    assert "lqr" in title and "50 N m" in title and "0.6 rad" in title and "0.5 s runs" in title
    other = plot_roa(_roa(seed_params, "sliding-pd"), None, seed_params, controller="sliding-pd").axes[0].get_title()
    assert "sliding-pd" in other and "|q2| no limit" in other and other != title
    # given explicitly (a result that does not carry them)
    t = plot_roa(g, None, seed_params, controller="lqr", limits={"tau_max": 10.0}, duration=2.0).axes[0].get_title()
    assert "10 N m" in t and "2 s runs" in t


def test_roa_capture_bound_only_with_a_waist_limit(seed_params):
    from atlas_balance.plotting.roa_plots import plot_roa

    free = plot_roa(_roa(seed_params, "sliding-pd"), None, seed_params).axes[0]
    assert not any("capture bound" in s for s in legend_texts(free))
    assert not [c for c in free.collections if type(c).__name__ == "QuadContourSet"] and len(free.collections) == 1
    limited = plot_roa(_roa(seed_params, "sliding-pd", q2_limit=0.6), None, seed_params).axes[0]
    (label,) = [s for s in legend_texts(limited) if "capture bound" in s]
    assert "0.6 rad" in label


def test_roa_overlay_legend_names_no_source_file(seed_params):
    from atlas_balance.plotting.roa_plots import plot_roa

    lb = SimpleNamespace(points=np.array([[0.05, 0.0], [0.0, 0.3], [-0.05, 0.0], [0.0, -0.3]]),
                         success=np.array([True, True, True, True]))
    labels = legend_texts(plot_roa(_roa(seed_params, "lqr"), None, seed_params, limit_boundary=lb).axes[0])
    assert not any("analysis/" in s for s in labels)
    assert any("4 optimised rays" in s for s in labels)


# --- compare -------------------------------------------------------------------------------------
def _comparison(bounds):
    a = np.linspace(-0.1, 0.1, 21)
    b = np.linspace(-0.5, 0.5, 21)
    A, B = np.meshgrid(a, b, indexing="ij")
    band = np.abs(A + B / 2.7) < 0.05
    narrow = np.abs(A + B / 2.7) < 0.02
    rows = [SimpleNamespace(controller=n, lean_fraction_positive=0.5, lean_fraction_negative=0.5, area_fraction=0.5)
            for n in ("lqr", "sliding-torque", "sliding-pd")]
    polygon = SimpleNamespace(points=np.array([[0.1, 0.0], [0.0, 0.3], [-0.1, 0.0], [0.0, -0.3]]),
                              success=np.array([True] * 4))
    return SimpleNamespace(
        grid_a=A, grid_b=B, slice={"axes": ("q1", "q1d")}, physical_mask=band,
        physical=SimpleNamespace(area_method="rays", bounds=bounds), boundary=polygon,
        roa={"lqr": narrow, "sliding-torque": band, "sliding-pd": band.copy()}, rows=rows,
        limits=SimpleNamespace(tau_max=math.inf, q2_max=0.6, q2d_max=math.inf))


def test_compare_coinciding_regions_stay_visible_and_caps_are_named():
    from atlas_balance.plotting.compare_plots import plot_comparison

    fig = plot_comparison(_comparison({"tau_max": 2000.0, "q2_max": 0.6, "q2d_max": 100.0}))
    ax = fig.axes[0]
    sets = [c for c in ax.collections if type(c).__name__ == "QuadContourSet" and not c.filled]
    widths = [float(np.atleast_1d(c.get_linewidth())[0]) for c in sets]
    # sliding-torque and sliding-pd have the same region: their outlines differ in width,
    # the wider drawn first (underneath), so both show
    assert len(sets) == 3 and len(set(widths)) == 3 and widths == sorted(widths, reverse=True)
    title = fig.get_suptitle()
    assert "|tau2| no limit (optimiser caps 2000 N m)" in title and "none" not in title
    assert "|q2| <= 0.6 rad" in title
    labels = legend_texts(ax)
    assert any("polygon through 4 optimised rays" in s for s in labels)
    assert any("united with the points a controller recovers" in s for s in labels)


# --- robustness ----------------------------------------------------------------------------------
def _report(settle):
    sweep = SimpleNamespace(levels=[0.9, 1.0, 1.1], unit="x nominal", success_rate=[1.0, 1.0, 1.0],
                            upright_rate=[1.0, 1.0, 1.0], median_settle_time=settle, extras={})
    return SimpleNamespace(
        controller="sliding-pd", nominal=SimpleNamespace(success_rate=1.0, n=4), factors={"param:m2": sweep},
        monte_carlo=SimpleNamespace(samples=3, scale=0.2, success_rate=1.0, sample_success_rate=[1.0, 1.0, 0.75]))


def test_robustness_settle_axes_have_a_minimum_span():
    from atlas_balance.plotting.robustness_plots import plot_robustness

    fig = plot_robustness(_report([3.0101, 3.0103, 3.0102]))  # sub-millisecond differences
    panel = [ax for ax in fig.axes if ax.get_title() == "param:m2"][0]
    twin = [ax for ax in fig.axes if ax.get_ylabel() == "median settle [s]"][0]
    lo, hi = twin.get_ylim()
    assert hi - lo >= max(0.1, 0.1 * 3.0103) - 1e-12 and lo <= 3.0101 and hi >= 3.0103
    assert panel.get_ylim() == (0.0, 1.0)
    # a real spread keeps its own (wider) scale
    twin = [ax for ax in plot_robustness(_report([1.0, 2.0, 4.0])).axes if ax.get_ylabel() == "median settle [s]"][0]
    assert twin.get_ylim()[0] <= 1.0 and twin.get_ylim()[1] >= 4.0


def test_robustness_histogram_y_axis_labelled():
    from atlas_balance.plotting.robustness_plots import plot_robustness

    (mc,) = [ax for ax in plot_robustness(_report([2.0, 2.0, 2.0])).axes if ax.get_title().startswith("Monte Carlo")]
    assert mc.get_ylabel() != "" and "sample" in mc.get_ylabel()


# --- Atlas plots ---------------------------------------------------------------------------------
def test_identification_colours_centred_on_zero(tmp_path):
    from atlas_balance.plotting.atlas_plots import plot_identification

    q1 = np.linspace(-0.08, 0.08, 9)
    q2 = np.zeros(9)
    static = {"q1": q1.tolist(), "q2": q2.tolist(), "g_measured": (900 * q1 + 30).tolist(),  # -42 .. +102
              "g_computed": (880 * q1).tolist(), "Kg1": 900.0, "Kg2": 200.0,
              "computed_multibody": {"Kg1": 880.0, "Kg2": 210.0}}
    moves = {"q2": [0.0, 0.1], "q1": [0.0, -0.03], "slope": -0.3, "expected": -0.31}
    fig = plot_identification(static, moves)
    sc = fig.axes[0].collections[0]
    lo, hi = sc.get_clim()
    assert lo == pytest.approx(-hi) and hi == pytest.approx(np.max(np.abs(static["g_measured"])))
    assert sc.get_cmap().name in ("RdBu_r", "coolwarm", "bwr", "seismic")


def test_atlas_run_draws_the_torque_limit():
    from atlas_balance.plotting.atlas_plots import plot_atlas_run

    t = np.linspace(0.0, 1.0, 101)
    r = SimpleNamespace(t=t, q=np.zeros((101, 2)), waist_limits=(-0.52, 0.52), controller="sliding-pd", lean=0.02,
                        push=0.0, status="joint_limit", back_torque=np.clip(-3000 * t, -300, 300),
                        ankle_torque=0 * t, com_y=0 * t, foot_edges=(-0.067, 0.067))
    torques = plot_atlas_run(r, torque_limit=300.0).axes[1]
    levels = sorted(line.get_ydata()[0] for line in torques.get_lines()[2:])
    assert levels == [-300.0, 300.0]
    assert any("300 N m" in s for s in legend_texts(torques))
    assert len(plot_atlas_run(r).axes[1].get_lines()) == 2  # nothing drawn without a limit


def _moving_then_still():
    """Bodies that move for the first 0.5 s of 3 s, then stand still (frames 0.1 s apart)."""
    parents = [0, 0, 1, 2]
    frames = []
    for k in range(31):
        t = 0.1 * k
        y = 0.2 * min(t, 0.5)
        frames.append((t, np.array([[0, 0, 0], [0, 0.0, 0.1], [0, y, 0.9], [0, 2 * y, 1.5]], float)))
    return frames, parents


def test_stick_strip_frames_follow_the_motion(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from atlas_balance.plotting.atlas_plots import stick_animation

    frames, parents = _moving_then_still()
    seen = {}
    save = Figure.savefig

    def spy(self, *a, **k):
        seen["titles"] = [ax.get_title() for ax in self.axes]
        return save(self, *a, **k)

    monkeypatch.setattr(Figure, "savefig", spy)
    stick_animation(frames, parents, tmp_path / "s.png")
    times = [float(s.split("=")[1].split("s")[0]) for s in seen["titles"]]
    assert len(times) == 8 and times[0] == 0.0 and times[-1] == pytest.approx(3.0)
    assert np.ptp(np.diff(times)) > 0.5  # not evenly spaced ...
    assert sum(t <= 0.5 for t in times) >= 5  # ... most frames where the bodies move


@pytest.mark.slow  # over 10 s warm: the README's test command stays under 4 min
def test_stick_gif_plays_in_real_time(tmp_path):
    pytest.importorskip("PIL")
    from PIL import Image

    from atlas_balance.plotting.atlas_plots import stick_animation

    frames, parents = _moving_then_still()
    note = stick_animation(frames, parents, tmp_path / "s.gif")
    assert "real time" in note
    with Image.open(tmp_path / "s.gif") as im:
        assert im.info["duration"] == 100  # ms per frame = the 0.1 s between frames
    note = stick_animation(frames, parents, tmp_path / "f.gif", fps=20)
    assert "played at 2x real time" in note
    # frames 5 ms apart (a 0.3 s run): every 4th kept, 20 ms each, still real time
    fast = [(0.005 * k, x) for k, (_, x) in enumerate(frames[:24])]
    assert "real time" in stick_animation(fast, parents, tmp_path / "q.gif")
    with Image.open(tmp_path / "q.gif") as im:
        assert im.info["duration"] == 20 and im.n_frames == 6


_RENDER = r"""
import json, sys
import numpy as np
from atlas_balance.atlas.sim import AtlasBalance
from atlas_balance.atlas.render import RenderUnavailable, render_run
from atlas_balance.identification import load_urdf
from PIL import Image
ab = AtlasBalance(robot=load_urdf(sys.argv[1]), stance="right", posture="zero", lift=0.5)
res = ab.run("sliding-pd", lean=0.01, duration=1.0, record_frames=20)
frames = [(f[0], f[2]) for f in res.extra["frames"]]
try:
    gif = render_run(ab, frames, sys.argv[2] + "/v.gif")
    png = render_run(ab, frames, sys.argv[2] + "/v.png")
except RenderUnavailable as exc:
    print(json.dumps({"unavailable": str(exc)}))
    sys.exit(0)
with Image.open(sys.argv[2] + "/v.gif") as im:
    im.seek(0)
    first = np.asarray(im.convert("RGB"), float)
    out = {"size": im.size, "duration": im.info["duration"], "n": im.n_frames, "mean": first.mean(),
           "corner": first[:20, :60].mean(), "dt": frames[1][0] - frames[0][0], "gif": gif, "png": png}
with Image.open(sys.argv[2] + "/v.png") as im:
    out["strip"] = im.size
print(json.dumps(out))
"""


@pytest.mark.slow  # over 10 s warm: the README's test command stays under 4 min
def test_mujoco_frames_are_lit_stamped_and_real_time(atlas_urdf, mujoco, tmp_path):
    env = dict(os.environ, MUJOCO_GL="egl")
    r = subprocess.run([sys.executable, "-c", _RENDER, str(atlas_urdf), str(tmp_path)], capture_output=True,
                       text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    if "unavailable" in out:
        pytest.skip(f"no OpenGL/EGL here: {out['unavailable']}")
    assert out["size"] == [640, 480] and out["strip"] == [8 * 640, 480]
    assert out["duration"] == round(1000 * out["dt"])  # real time
    assert "real time" in out["gif"] and "equal steps of body motion" in out["png"]
    assert out["mean"] > 120  # lit, on a light background (the old frames averaged ~40 of 255)
    assert out["corner"] > 200  # the white box of the time stamp
