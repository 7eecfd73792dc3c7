"""The note's commands as a user runs them: reproduce, figures, demo. Through the CLI's main()
in this process (cli_helpers.run_main), except what needs a real process: the README's main job
(`demo`) via ``python -m atlas_balance``, ``--help`` of the installed entry point, and one bad
command line (exit status and the single stderr line across the process boundary, nothing else
printed at import)."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from cli_helpers import entry_point, error_line, run_main, run_subprocess
from figcheck import assert_png_size, close_all, legend_texts, no_new_pyplot_figures

from atlas_balance.cli import SUBCOMMANDS


def test_reproduce_json_all_pass():
    r = run_main("reproduce", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["all_passed"] is True
    assert out["total"] == len(out["claims"]) == 17
    keys = {c["key"] for c in out["claims"]}
    assert {"ratio_q2_0", "fit_Kg1", "oscillation_slope", "sliding_reach", "sliding_converge",
            "lean_into_fall", "pd_indistinguishable", "dh_dt", "switching_recovers"} <= keys


def test_reproduce_table():
    r = run_main("reproduce")
    assert r.returncode == 0
    assert "17/17 claims reproduced" in r.stdout
    assert "FAIL" not in r.stdout


def test_figures_writes_figs_5_to_16(tmp_path):
    out = tmp_path / "figs"
    r = run_main("figures", "--out", out)
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in out.glob("*.png"))
    numbers = sorted(int(n[3:5]) for n in names)
    assert numbers == list(range(5, 17))
    for p in out.glob("*.png"):
        assert p.stat().st_size > 10_000  # a real plot, not an empty canvas
        # decoded: the figure's size at save_figures' 110 dpi (Figs 9 and 14 are 4 panels high,
        # Fig 15 has the PD-minus-torque panel under the angles)
        assert_png_size(p, 6.4, 6.4 if p.name.startswith(("fig09", "fig14", "fig15")) else 4.4, 110)
    assert not list(out.glob(".*"))  # no temporary files left behind


# --- the figure functions themselves, checked on the figures they return ----------------------
@pytest.fixture(scope="module")
def note_runs():
    from atlas_balance import AcrobotParams
    from atlas_balance.analysis import experiments as ex

    params = AcrobotParams.seed_example()
    torque, pd = ex.sliding_mode_runs(params)
    yield params, torque, pd
    close_all()


def test_fig5_draws_the_equilibria_and_the_fit(note_runs):
    from atlas_balance import fit_gravity_model
    from atlas_balance.model.gravity import equilibrium_q1
    from atlas_balance.plotting.figures import fig5_gravity_load

    params = note_runs[0]
    fit = fit_gravity_model(params)
    fig = fig5_gravity_load(params, fit)
    (ax,) = fig.axes
    assert ax.get_title() == "Fig 5: gravity load g(1) and its linear model"
    assert ax.get_xlabel() == "q2, waist angle [rad]" and ax.get_ylabel() == "q1, lean angle [rad]"
    eq = ax.get_lines()[0]
    np.testing.assert_array_equal(eq.get_ydata(), equilibrium_q1(params, eq.get_xdata()))
    k1, k2 = fit.g1_coefficients
    assert legend_texts(ax) == ["g(1) = 0 (equilibria, Fig 2)", "g(1) = const, 1 N m steps",
                                f"fit g(1) = {k1:.1f} q1 {k2:+.2f} q2"]
    assert len(ax.collections) >= 2  # the two contour sets, measured and fitted


def test_time_plots_show_the_run(note_runs):
    from atlas_balance.plotting.figures import fig_accel, fig_angles, fig_sigma, fig_torque

    _, torque, pd = note_runs
    fig = fig_angles(pd, 15, "joint angles")
    (ax,) = fig.axes
    assert ax.get_title() == "Fig 15: joint angles"
    q1, q2, cmd = ax.get_lines()
    np.testing.assert_array_equal(q1.get_xdata(), pd.t)
    np.testing.assert_array_equal(q1.get_ydata(), pd.q[:, 0])
    np.testing.assert_array_equal(q2.get_ydata(), pd.q[:, 1])
    np.testing.assert_array_equal(cmd.get_ydata(), pd.setpoints["q2_ref"])
    assert legend_texts(ax) == ["q1 (lean)", "q2 (waist)", "q2 command (eq. 28)"]
    # the torque law sends no position command: no command line
    assert legend_texts(fig_angles(torque, 10, "t").axes[0]) == ["q1 (lean)", "q2 (waist)"]
    np.testing.assert_array_equal(fig_torque(pd, 16, "x").axes[0].get_lines()[0].get_ydata(), pd.tau2)
    np.testing.assert_array_equal(fig_accel(torque, 11, "x").axes[0].get_lines()[0].get_ydata(),
                                  torque.internals["u"])
    ax = fig_sigma(torque, 13, "sigma").axes[0]
    sigma, reach, stays = ax.get_lines()
    np.testing.assert_array_equal(sigma.get_ydata(), torque.internals["sigma"])
    assert list(reach.get_xdata()) == [torque.reach_time] * 2
    # "reached" says what it means: first inside the 5 % band, and from when it stays there
    assert legend_texts(ax)[2:] == [f"first inside the band at {torque.reach_time:.2f} s",
                                    f"inside the band from {stays.get_xdata()[0]:.2f} s on"]


def test_states_and_run_figure_panels(note_runs):
    from atlas_balance import displacement
    from atlas_balance.plotting.figures import fig_states, run_figure

    params, torque, pd = note_runs
    fig = fig_states(pd, 14, "states")
    assert fig.get_suptitle() == "Fig 14: states" and len(fig.axes) == 4
    for ax, key in zip(fig.axes, ("D", "h", "g", "g_dot")):
        np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), pd.internals[key])
    assert fig.axes[-1].get_xlabel() == "time [s]"
    fig = run_figure(pd)
    assert fig.get_suptitle() == f"sliding-pd: {pd.status}" and len(fig.axes) == 4
    d_line = fig.axes[3].get_lines()[0]
    np.testing.assert_array_equal(d_line.get_ydata(), displacement(params, pd.q))
    assert legend_texts(fig.axes[1]) == ["q1_dot", "q2_dot"]
    assert run_figure(pd, "my title").get_suptitle() == "my title"


def test_switching_and_oscillation_figures(note_runs):
    from atlas_balance.analysis import experiments as ex
    from atlas_balance.controllers.switching import PHASE_NAMES
    from atlas_balance.plotting.figures import fig8_switching, fig_oscillation

    params = note_runs[0]
    run = ex.switching_run(params)
    ax = fig8_switching(params, run).axes[0]
    seen = [PHASE_NAMES[k] for k in range(len(PHASE_NAMES)) if np.any(run.internals["phase"] == k)]
    # the constant-g(1) contours are in the legend too, and where each phase starts
    assert legend_texts(ax) == ["g(1) = 0", "g(1) = +1, +2 N m", "g(1) = -1, -2 N m", *seen,
                                "phase starts"] and len(seen) >= 3
    exp = ex.oscillation_experiment(params, coriolis=True)
    ax = fig_oscillation(params, exp, 7).axes[0]
    assert ax.get_title() == "Fig 7: q1 vs q2, square-wave waist torque (with Coriolis)"
    np.testing.assert_array_equal(ax.get_lines()[0].get_xdata(), exp.result.q[:, 1])
    assert legend_texts(ax)[1] == f"fitted slope dq1/dq2 = {exp.slope:.3f}"


def test_figures_draw_into_a_given_ax_or_fig(note_runs):
    """ax=: the function draws there and returns ax.figure, making no figure of its own;
    fig=: the panels go into the given (sub)figure."""
    import matplotlib
    import matplotlib.pyplot as plt

    from atlas_balance.plotting.figures import fig5_gravity_load, fig_states, fig_torque, run_figure

    params, torque, pd = note_runs
    outer, (a, b) = plt.subplots(1, 2)
    backend = matplotlib.get_backend()
    with no_new_pyplot_figures():
        assert fig5_gravity_load(params, ax=a) is outer
        assert fig_torque(pd, 16, "torque", ax=b) is outer
    assert len(outer.axes) == 2 and a.get_title().startswith("Fig 5") and b.get_title() == "Fig 16: torque"
    np.testing.assert_array_equal(b.get_lines()[0].get_ydata(), pd.tau2)
    assert matplotlib.get_backend() == backend
    left, right = plt.figure().subfigures(1, 2)
    with no_new_pyplot_figures():
        assert fig_states(pd, 9, "states", fig=left) is left
        assert run_figure(torque, fig=right) is right
    assert len(left.axes) == 4 and len(right.axes) == 4
    assert right.get_suptitle() == f"sliding-torque: {torque.status}"


def test_save_figures_writes_and_closes(note_runs, tmp_path):
    import matplotlib.pyplot as plt

    from atlas_balance.plotting.figures import fig_torque, save_figures

    fig = fig_torque(note_runs[2], 16, "torque")
    assert plt.fignum_exists(fig.number)  # returned open
    (path,) = save_figures({"t.png": fig}, tmp_path / "sub")
    assert not plt.fignum_exists(fig.number)
    assert_png_size(path, 6.4, 4.4, 110)


def test_figures_bad_params_exit_2(tmp_path):
    error_line(run_main("figures", "--out", tmp_path, "--params", "no-such-preset"), "no-such-preset")
    assert list(tmp_path.iterdir()) == []


def test_demo(tmp_path):
    """The README's first command, as a process: `atlas-balance demo` from an empty folder."""
    r = run_subprocess("demo", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "balanced" in r.stdout and "into the fall" in r.stdout
    out = tmp_path / "atlas-balance-output"
    summary = json.loads((out / "demo_summary.json").read_text())
    assert summary["run"]["status"] == "balanced"
    assert summary["run"]["controller"] == "sliding-pd"
    assert 0.15 < summary["run"]["reach_time"] < 0.45
    # settle_time in the package's band, as `simulate` reports the same run; the note's "upright
    # within 1 mrad" under its own name, in the table too
    import atlas_balance as ab
    from atlas_balance.analysis import experiments as ex

    p = ab.AcrobotParams.seed_example()
    same = ab.simulate(p, ab.make_controller("sliding-pd", p), ex.NOTE_X0, 6.0)
    assert summary["run"]["settle_time"] == same.settle_time
    assert summary["run"]["settle_band"]["angle"] == 0.01
    assert summary["run"]["upright_1mrad_time"] == ex.sliding_mode_runs(p)[1].settle_time > same.settle_time
    assert summary["run"]["upright_1mrad_band"] == {"angle": 1e-3, "rate": 5e-3, "hold": 0.5}
    assert f"{same.settle_time:.3f} s" in r.stdout
    assert any(line.strip().startswith("upright within 1 mrad") and f"{summary['run']['upright_1mrad_time']:.3f}" in line
               for line in r.stdout.splitlines())
    assert len(list(out.glob("fig*.png"))) == 12
    header = (out / "demo_sliding_pd_run.csv").read_text().splitlines()[0]
    assert header.startswith("t_s,q1_rad,q2_rad,q1_dot_rad_per_s")
    assert json.loads((out / "demo_sliding_pd_run.meta.json").read_text())["gains"]["lam"] == 4.0


def test_bad_input_across_the_process_boundary(tmp_path):
    """`python -m atlas_balance`: the exit status 2 reaches the shell and the one error line is
    all of stderr (no warning or log line printed on import)."""
    r = run_subprocess("simulate", "--q1", "nan", "--out", "run.csv", cwd=tmp_path, timeout=120)
    error_line(r, "nan")
    assert list(tmp_path.iterdir()) == []


def test_entry_point_help():
    """The installed `atlas-balance` script (pyproject's [project.scripts]) starts and lists
    every command."""
    r = subprocess.run([*entry_point(), "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: atlas-balance")
    for cmd in SUBCOMMANDS:
        assert cmd in r.stdout, cmd


def test_no_command_prints_help_and_exits_2():
    r = run_main()
    assert r.returncode == 2
    assert r.stdout.startswith("usage: atlas-balance") and "demo" in r.stdout


@pytest.mark.parametrize("cmd", SUBCOMMANDS)
def test_help(cmd):
    """`atlas-balance COMMAND --help` exits 0 and lists every flag the command accepts."""
    import argparse

    from atlas_balance.cli import build_parser

    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    parser = sub.choices[cmd]
    nested = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    # a command made of sub-commands (`ros controller|sim|demo`): each of them
    cases = [((cmd, name), p) for name, p in nested[0].choices.items()] if nested else [((cmd,), parser)]
    for argv, p in cases:
        r = run_main(*argv, "--help")
        assert r.returncode == 0 and r.stderr == ""
        assert r.stdout.startswith(f"usage: atlas-balance {' '.join(argv)}")
        flags = [f for action in p._actions for f in action.option_strings if f.startswith("--")]
        assert len(flags) >= 2  # --help and at least one of its own
        missing = [f for f in flags if f not in r.stdout]
        assert not missing, (argv, missing)
