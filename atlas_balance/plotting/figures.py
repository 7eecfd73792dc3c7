"""The note's Figs 5-16, one PNG per figure, axes labelled with units.

Each ``fig_*`` function takes data (params, results) and returns a matplotlib Figure, drawn
into ``ax`` (one axes) or ``fig`` (several panels) when given (see :mod:`atlas_balance.plotting`);
:func:`note_figures` runs the experiments and makes them all, :func:`save_figures` writes them.

A figure of a run that did not balance says so: its title gets a red second line "DID NOT
BALANCE (fell at 1.74 s)" and a red box names the status, when and why it ended (:func:`run_verdict`); :func:`note_figures` also reports
each such run through its ``report`` callback (``figures`` prints them on stderr).
Contour levels of the gravity load scale with the model (:func:`gravity_level_step`: 1 N m
for the note's example, 100 N m for an identified Atlas), so they stay apart.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis import experiments as ex
from ..controllers.switching import PHASE_NAMES
from ..model.dynamics import displacement
from ..simulation.status import MESSAGES
from ..model.gravity import equilibrium_q1, fit_gravity_model, gravity_load_grid
from ..output import atomic_path
from . import _mpl, close_figure

#: one colour per switching phase (lean, freeze, reverse, freeze-2, straighten, catch): all differ
PHASE_COLOURS = ("tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:cyan", "k")
#: the note's Kg1 (N m/rad) for which the gravity contours are 1 N m apart (Figs 5, 8)
_NOTE_KG1 = 20.0


def _new(title, ax=None, figsize=(6.4, 4.4)):
    fig, ax = _mpl.axes(ax, figsize=figsize, constrained_layout=True)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _nice(x: float) -> float:
    """The 1-2-5 number nearest ``x`` (> 0) in log scale."""
    e = np.floor(np.log10(x))
    m = x / 10 ** e
    m = 1.0 if m < 1.5 else 2.0 if m < 3.5 else 5.0 if m < 7.5 else 10.0
    return float(m * 10 ** e)


def gravity_level_step(params, fit=None) -> float:
    """Spacing [N m] of the constant-g(1) contours of Figs 5 and 8: the note's 1 N m scaled with
    the model's gravity stiffness |Kg1| / 20 N m/rad, rounded to 1-2-5 (1 N m for the note's
    example, 100 N m for Atlas v5)."""
    fit = fit or fit_gravity_model(params)
    return _nice(abs(fit.g1_coefficients[0]) / _NOTE_KG1)


def _fmt_nm(v: float) -> str:
    return f"{v:g} N m"


def run_verdict(result) -> str | None:
    """None for a balanced run; else a sentence saying how it ended: "did not balance: fell at
    t = 2.34 s (|q1| reached the fall bound)" or "did not settle upright within 6 s"."""
    if result.status == "balanced":
        return None
    t_end = float(result.t[-1]) if len(result.t) else float("nan")
    why = result.message or MESSAGES.get(result.status, "")
    if result.status == "unsettled":
        return f"did not balance: not at rest upright after {t_end:.3g} s"
    return f"did not balance: {result.status} at t = {t_end:.3g} s ({why})"


def _announce(ax, result, title_artist=None) -> str | None:
    """Mark a run that did not balance: a red box in ``ax`` with :func:`run_verdict`, and a
    second, red line "DID NOT BALANCE (fell at 1.74 s)" under ``title_artist`` (default: the
    axes title). Returns the verdict (None if balanced)."""
    verdict = run_verdict(result)
    if verdict is None:
        return None
    ax.text(0.5, 0.5, verdict, transform=ax.transAxes, ha="center", va="center", fontsize=8, color="darkred",
            wrap=True, zorder=10, bbox=dict(boxstyle="round", fc="mistyrose", ec="darkred", alpha=0.9))
    t_end = float(result.t[-1]) if len(result.t) else float("nan")
    line = f"DID NOT BALANCE ({result.status} at {t_end:.3g} s)"
    artist = ax.title if title_artist is None else title_artist
    artist.set_text(f"{artist.get_text()}\n{line}")
    artist.set_color("darkred")
    return verdict


def fig5_gravity_load(params, fit=None, *, ax=None):
    """Lines of constant g(1) (blue, every :func:`gravity_level_step`: 1 N m for the note's
    example) and of the linear fit (red); g(1) = 0 in black."""
    fit = fit or fit_gravity_model(params)
    fig, ax = _new("Fig 5: gravity load g(1) and its linear model", ax)
    Q1, Q2, G = gravity_load_grid(params, (-0.4, 0.4), (-1.5, 1.5))
    step = gravity_level_step(params, fit)
    levels = step * np.arange(-8, 9, 1.0)
    ax.contour(Q2, Q1, G, levels=levels, colors="tab:blue", linewidths=0.8, negative_linestyles="solid")
    k1, k2 = fit.g1_coefficients
    ax.contour(Q2, Q1, k1 * Q1 + k2 * Q2, levels=levels, colors="tab:red", linewidths=0.6, linestyles="--")
    q2 = np.linspace(-1.5, 1.5, 301)
    ax.plot(q2, equilibrium_q1(params, q2), "k", lw=1.6, label="g(1) = 0 (equilibria, Fig 2)")
    ax.plot([], [], color="tab:blue", label=f"g(1) = const, {_fmt_nm(step)} steps")
    ax.plot([], [], "--", color="tab:red", label=f"fit g(1) = {k1:.1f} q1 {k2:+.2f} q2")
    ax.set_xlabel("q2, waist angle [rad]")
    ax.set_ylabel("q1, lean angle [rad]")
    ax.legend(loc="upper right", fontsize=8)
    return fig


def fig_oscillation(params, exp: ex.OscillationExperiment, number: int, *, ax=None):
    """q1 against q2 under the square-wave waist torque, with the fitted slope (Figs 6-7)."""
    label = "with" if number == 7 else "without"
    fig, ax = _new(f"Fig {number}: q1 vs q2, square-wave waist torque ({label} Coriolis)", ax)
    r = exp.result
    ax.plot(r.q[:, 1], r.q[:, 0], lw=1.2, label="simulated")
    q2 = r.q[:, 1]
    i0 = 0
    ax.plot(q2, r.q[i0, 0] + exp.slope * (q2 - q2[i0]), "r:", lw=1,
            label=f"fitted slope dq1/dq2 = {exp.slope:.3f}")
    ax.set_xlabel("q2, waist angle [rad]")
    ax.set_ylabel("q1, lean angle [rad]")
    ax.legend(fontsize=8)
    ax.text(0.02, 0.02, f"-M12/M11 over the swing: {exp.ratio_range[0]:.3f} .. {exp.ratio_range[1]:.3f}",
            transform=ax.transAxes, fontsize=8)
    return fig


def fig8_switching(params, result, *, ax=None):
    """The switching run in the (q2, q1) plane, coloured by phase (squares: where each phase
    starts), over contours of constant g(1) at +-1 and +-2 :func:`gravity_level_step` (red:
    solid positive, dashed negative; N m for the note's example), all in the legend."""
    from matplotlib.lines import Line2D

    fig, ax = _new("Fig 8: switching strategy, lean - freeze - reverse - freeze - straighten", ax)
    Q1, Q2, G = gravity_load_grid(params, (-0.45, 0.45), (-1.4, 1.4))
    step = gravity_level_step(params)
    levels = [-2 * step, -step, step, 2 * step]
    cs = ax.contour(Q2, Q1, G, levels=levels, colors="tab:red", linewidths=0.6, linestyles=["--", "--", "-", "-"])
    ax.clabel(cs, fmt=lambda v: f"{v:+g}", fontsize=6, inline=True)
    q2 = np.linspace(-1.4, 1.4, 301)
    ax.plot(q2, equilibrium_q1(params, q2), "k", lw=1.4, label="g(1) = 0")
    handles = [ax.get_lines()[-1],
               Line2D([], [], color="tab:red", lw=0.6, label=f"g(1) = +{step:g}, +{2 * step:g} N m"),
               Line2D([], [], color="tab:red", lw=0.6, ls="--", label=f"g(1) = -{step:g}, -{2 * step:g} N m")]
    phase = result.internals["phase"]
    for k, name in enumerate(PHASE_NAMES):
        m = phase == k
        if m.any():
            (h,) = ax.plot(result.q[m, 1], result.q[m, 0], ".", ms=2, color=PHASE_COLOURS[k], label=name)
            handles.append(Line2D([], [], color=PHASE_COLOURS[k], marker=".", ls="", ms=6, label=name))
            i = np.flatnonzero(m)[0]
            ax.plot(result.q[i, 1], result.q[i, 0], "s", color=PHASE_COLOURS[k], mfc="none", ms=8)
    handles.append(Line2D([], [], color="0.3", marker="s", mfc="none", ls="", ms=7, label="phase starts"))
    ax.set_xlabel("q2, waist angle [rad]")
    ax.set_ylabel("q1, lean angle [rad]")
    ax.legend(handles=handles, fontsize=7, loc="lower left")
    _announce(ax, result)
    return fig


def fig_states(result, number: int, title: str, *, fig=None):
    """D, h, g and g_dot against time, four panels sharing the time axis (Figs 9, 14)."""
    fig = _mpl.figure(fig, figsize=(6.4, 6.4), constrained_layout=True)
    axs = fig.subplots(4, 1, sharex=True)
    sup = fig.suptitle(f"Fig {number}: {title}")
    labels = (("D", "D [kg m^2 rad]"), ("h", "h [kg m^2/s]"), ("g", "g = -g(1) [N m]"), ("g_dot", "g_dot [N m/s]"))
    for ax, (key, lab) in zip(axs, labels):
        ax.plot(result.t, result.internals[key])
        ax.set_ylabel(lab, fontsize=8)
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("time [s]")
    _announce(axs[0], result, sup)
    return fig


def _draw_angles(ax, result):
    ax.plot(result.t, result.q[:, 0], label="q1 (lean)")
    ax.plot(result.t, result.q[:, 1], label="q2 (waist)")
    if np.any(result.setpoints["kp"] > 0):
        ax.plot(result.t, result.setpoints["q2_ref"], "--", lw=0.8, label="q2 command (eq. 28)")
    ax.set_ylabel("angle [rad]")
    ax.legend(fontsize=8)


def fig_angles(result, number: int, title: str, *, ax=None):
    """q1, q2 (and the q2 command when the run used the PD interface) against time."""
    fig, ax = _new(f"Fig {number}: {title}", ax)
    _draw_angles(ax, result)
    ax.set_xlabel("time [s]")
    _announce(ax, result)
    return fig


def fig_angles_difference(result, reference, number: int, title: str, *, fig=None,
                          labels=("PD", "torque")):
    """Fig 15: q1, q2 (and the q2 command) of ``result`` against time (top), and below, on its
    own scale, the difference ``result - reference`` of q1 and q2 on their common time grid
    (``labels`` name the two runs: PD minus torque law), which the top panel cannot show when
    the runs are "virtually indistinguishable" (in mrad)."""
    fig = _mpl.figure(fig, figsize=(6.4, 6.4), constrained_layout=True)
    ax, dx = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [1.6, 1]})
    ax.set_title(f"Fig {number}: {title}")
    ax.grid(True, alpha=0.3)
    _draw_angles(ax, result)
    n = min(len(result.t), len(reference.t))
    t = result.t[:n]
    same = n and np.allclose(t, reference.t[:n])
    a, b = labels
    if same:
        dx.plot(t, 1e3 * (result.q[:n, 0] - reference.q[:n, 0]), label=f"q1 {a} - q1 {b}")
        dx.plot(t, 1e3 * (result.q[:n, 1] - reference.q[:n, 1]), label=f"q2 {a} - q2 {b}")
        dx.axhline(0.0, color="k", lw=0.6)
        dx.legend(fontsize=8)
    else:
        dx.text(0.5, 0.5, "the two runs have different time grids", transform=dx.transAxes, ha="center")
    dx.set_ylabel(f"{a} - {b} [mrad]")
    dx.set_title(f"difference from the {b} run (Fig 10)" if number == 15 else f"difference from the {b} run",
                 fontsize=9)
    dx.grid(True, alpha=0.3)
    dx.set_xlabel("time [s]")
    _announce(ax, result)
    if run_verdict(reference) is not None:
        dx.text(0.01, 0.02, f"{b} run {run_verdict(reference)}", transform=dx.transAxes, fontsize=7,
                color="darkred")
    return fig


def fig_accel(result, number: int, title: str, *, ax=None):
    """The commanded waist acceleration u against time."""
    fig, ax = _new(f"Fig {number}: {title}", ax)
    ax.plot(result.t, result.internals["u"])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("commanded q2_ddot, u [rad/s^2]")
    _announce(ax, result)
    return fig


def fig_torque(result, number: int, title: str, *, ax=None):
    """The waist torque tau2 against time."""
    fig, ax = _new(f"Fig {number}: {title}", ax)
    ax.plot(result.t, result.tau2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("waist torque tau2 [N m]")
    _announce(ax, result)
    return fig


def reach_times(result, fraction: float | None = None) -> tuple[float, float]:
    """(first, settled) times [s] of the reaching phase: when |sigma| first drops to
    ``fraction`` |sigma(0)| (the simulator's ``reach_time``; default fraction: the run's
    ``reach_fraction``, 5 %), and from when it stays within that band to the end of the run
    (NaN if never)."""
    frac = float(result.options.get("reach_fraction", 0.05)) if fraction is None else float(fraction)
    sigma = np.asarray(result.internals["sigma"], dtype=float)
    t = np.asarray(result.t, dtype=float)
    if sigma.size == 0 or not np.isfinite(sigma[0]):
        return float("nan"), float("nan")
    band = frac * abs(sigma[0])
    inside = np.abs(sigma) <= band
    first = float(t[np.argmax(inside)]) if inside.any() else float("nan")
    if not inside[-1]:
        return first, float("nan")
    out = np.flatnonzero(~inside)
    stay = float(t[out[-1] + 1]) if out.size else float(t[0])
    return first, stay


def fig_sigma(result, number: int, title: str, *, ax=None):
    """The sliding constraint sigma(x) against time, with the reach band |sigma| <= 5 % of
    |sigma(0)| shaded, the time sigma first enters it (the simulator's reach time) and the
    time from which it stays inside (:func:`reach_times`)."""
    fig, ax = _new(f"Fig {number}: {title}", ax)
    ax.plot(result.t, result.internals["sigma"], label="sigma(x)")
    frac = float(result.options.get("reach_fraction", 0.05))
    sigma0 = float(result.internals["sigma"][0]) if len(result.t) else float("nan")
    first, stay = reach_times(result, frac)
    if np.isfinite(result.reach_time):
        first = float(result.reach_time)  # the simulator's own (same definition)
    if np.isfinite(sigma0):
        band = frac * abs(sigma0)
        ax.axhspan(-band, band, color="tab:red", alpha=0.12, lw=0,
                   label=f"reach band |sigma| <= {100 * frac:g}% of |sigma(0)| = {band:.3g}")
    if np.isfinite(first):
        ax.axvline(first, color="r", ls=":", label=f"first inside the band at {first:.2f} s")
    if np.isfinite(stay):
        ax.axvline(stay, color="darkred", ls="--", lw=1, label=f"inside the band from {stay:.2f} s on")
    ax.legend(fontsize=8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("sigma(x) [N m/s]")
    _announce(ax, result)
    return fig


def note_figures(params, *, x0=None, report=None) -> dict:
    """All of Figs 5-16 as {filename: Figure}. The runs start from ``x0`` (default
    :func:`~atlas_balance.analysis.experiments.figure_start`: the note's lean for the note's
    example, half the capture bound for another model) with the robot's default gains.
    ``report(message)``, if given, is called once for each run that did not balance (its
    figures say so too)."""
    torque, pd = ex.sliding_mode_runs(params, x0=x0)
    switching = ex.switching_run(params, x0=x0)
    if report is not None:
        for figs_of, name, r in (("Fig 8", "switching", switching), ("Figs 9-13", "sliding-torque", torque),
                                 ("Figs 14-16", "sliding-pd", pd)):
            verdict = run_verdict(r)
            if verdict is not None:
                report(f"{figs_of}: {name} from q1 = {r.q[0, 0]:.4g} rad {verdict}")
    figs = {
        "fig05_gravity_load.png": fig5_gravity_load(params),
        "fig06_oscillation.png": fig_oscillation(params, ex.oscillation_experiment(params, coriolis=False), 6),
        "fig07_oscillation_coriolis.png": fig_oscillation(params, ex.oscillation_experiment(params, coriolis=True), 7),
        "fig08_switching.png": fig8_switching(params, switching),
        "fig09_sliding_torque_states.png": fig_states(torque, 9, "sliding-mode torque control: state variables"),
        "fig10_sliding_torque_angles.png": fig_angles(torque, 10, "sliding-mode torque control: joint angles"),
        "fig11_sliding_torque_accel.png": fig_accel(torque, 11, "sliding-mode torque control: desired q2 acceleration"),
        "fig12_sliding_torque_torque.png": fig_torque(torque, 12, "sliding-mode torque control: waist torque"),
        "fig13_sliding_torque_sigma.png": fig_sigma(torque, 13, "sliding-mode torque control: constraint sigma(x)"),
        "fig14_sliding_pd_states.png": fig_states(pd, 14, "sliding mode through PD commands: states"),
        "fig15_sliding_pd_angles.png": fig_angles_difference(
            pd, torque, 15, "sliding mode through PD commands: joint angles"),
        "fig16_sliding_pd_torque.png": fig_torque(pd, 16, "sliding mode through PD commands: waist torque"),
    }
    return figs


def save_figures(figs: dict, outdir: str | Path, dpi: int = 110) -> list[Path]:
    """Write each figure atomically into outdir (created if needed), then close it."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, fig in figs.items():
        path = outdir / name
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
        close_figure(fig)
        written.append(path)
    return written


def run_figure(result, title: str | None = None, *, fig=None):
    """A four-panel overview of any run: angles, rates, torque, D and h."""
    fig = _mpl.figure(fig, figsize=(9, 6), constrained_layout=True)
    axs = fig.subplots(2, 2, sharex=True)
    fig.suptitle(title or f"{result.controller.get('controller')}: {result.status}")
    axs[0, 0].plot(result.t, result.q[:, 0], label="q1")
    axs[0, 0].plot(result.t, result.q[:, 1], label="q2")
    axs[0, 0].set_ylabel("angle [rad]")
    axs[0, 0].legend(fontsize=8)
    axs[0, 1].plot(result.t, result.qd[:, 0], label="q1_dot")
    axs[0, 1].plot(result.t, result.qd[:, 1], label="q2_dot")
    axs[0, 1].set_ylabel("rate [rad/s]")
    axs[0, 1].legend(fontsize=8)
    axs[1, 0].plot(result.t, result.tau2)
    axs[1, 0].set_ylabel("tau2 [N m]")
    axs[1, 1].plot(result.t, displacement(result.params, result.q), label="D")
    axs[1, 1].plot(result.t, result.internals["h"], label="h")
    axs[1, 1].set_ylabel("D [kg m^2 rad], h [kg m^2/s]")
    axs[1, 1].legend(fontsize=8)
    for ax in axs.ravel():
        ax.grid(True, alpha=0.3)
    for ax in axs[1]:
        ax.set_xlabel("time [s]")
    return fig
