"""The note's Figs 5-16, one PNG per figure, axes labelled with units.

Each ``fig_*`` function takes data (params, results) and returns a matplotlib Figure, drawn
into ``ax`` (one axes) or ``fig`` (several panels) when given (see :mod:`atlas_balance.plotting`);
:func:`note_figures` runs the experiments and makes them all, :func:`save_figures` writes them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis import experiments as ex
from ..controllers.switching import PHASE_NAMES
from ..model.dynamics import displacement
from ..model.gravity import equilibrium_q1, fit_gravity_model, gravity_load_grid
from ..output import atomic_path
from . import _mpl, close_figure

PHASE_COLOURS = ("tab:blue", "tab:green", "tab:purple", "tab:green", "tab:cyan", "k")


def _new(title, ax=None, figsize=(6.4, 4.4)):
    fig, ax = _mpl.axes(ax, figsize=figsize, constrained_layout=True)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    return fig, ax


def fig5_gravity_load(params, fit=None, *, ax=None):
    """Lines of constant g(1) every 1 N m (blue) and of the linear fit (red); g(1) = 0 in black."""
    fit = fit or fit_gravity_model(params)
    fig, ax = _new("Fig 5: gravity load g(1) and its linear model", ax)
    Q1, Q2, G = gravity_load_grid(params, (-0.4, 0.4), (-1.5, 1.5))
    levels = np.arange(-8, 9, 1.0)
    ax.contour(Q2, Q1, G, levels=levels, colors="tab:blue", linewidths=0.8, negative_linestyles="solid")
    k1, k2 = fit.g1_coefficients
    ax.contour(Q2, Q1, k1 * Q1 + k2 * Q2, levels=levels, colors="tab:red", linewidths=0.6, linestyles="--")
    q2 = np.linspace(-1.5, 1.5, 301)
    ax.plot(q2, equilibrium_q1(params, q2), "k", lw=1.6, label="g(1) = 0 (equilibria, Fig 2)")
    ax.plot([], [], color="tab:blue", label="g(1) = const, 1 N m steps")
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
    """The switching run in the (q2, q1) plane, coloured by phase, over g(1) contours."""
    fig, ax = _new("Fig 8: switching strategy, lean - freeze - reverse - freeze - straighten", ax)
    Q1, Q2, G = gravity_load_grid(params, (-0.45, 0.45), (-1.4, 1.4))
    ax.contour(Q2, Q1, G, levels=[-2, -1, 1, 2], colors="tab:red", linewidths=0.6)
    q2 = np.linspace(-1.4, 1.4, 301)
    ax.plot(q2, equilibrium_q1(params, q2), "k", lw=1.4, label="g(1) = 0")
    phase = result.internals["phase"]
    for k, name in enumerate(PHASE_NAMES):
        m = phase == k
        if m.any():
            ax.plot(result.q[m, 1], result.q[m, 0], ".", ms=2, color=PHASE_COLOURS[k], label=name)
            i = np.flatnonzero(m)[0]
            ax.plot(result.q[i, 1], result.q[i, 0], "s", color=PHASE_COLOURS[k], mfc="none", ms=8)
    ax.set_xlabel("q2, waist angle [rad]")
    ax.set_ylabel("q1, lean angle [rad]")
    ax.legend(fontsize=7, loc="lower left")
    return fig


def fig_states(result, number: int, title: str, *, fig=None):
    """D, h, g and g_dot against time, four panels sharing the time axis (Figs 9, 14)."""
    fig = _mpl.figure(fig, figsize=(6.4, 6.4), constrained_layout=True)
    axs = fig.subplots(4, 1, sharex=True)
    fig.suptitle(f"Fig {number}: {title}")
    labels = (("D", "D [kg m^2 rad]"), ("h", "h [kg m^2/s]"), ("g", "g = -g(1) [N m]"), ("g_dot", "g_dot [N m/s]"))
    for ax, (key, lab) in zip(axs, labels):
        ax.plot(result.t, result.internals[key])
        ax.set_ylabel(lab, fontsize=8)
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("time [s]")
    return fig


def fig_angles(result, number: int, title: str, *, ax=None):
    """q1, q2 (and the q2 command when the run used the PD interface) against time."""
    fig, ax = _new(f"Fig {number}: {title}", ax)
    ax.plot(result.t, result.q[:, 0], label="q1 (lean)")
    ax.plot(result.t, result.q[:, 1], label="q2 (waist)")
    if np.any(result.setpoints["kp"] > 0):
        ax.plot(result.t, result.setpoints["q2_ref"], "--", lw=0.8, label="q2 command (eq. 28)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("angle [rad]")
    ax.legend(fontsize=8)
    return fig


def fig_accel(result, number: int, title: str, *, ax=None):
    """The commanded waist acceleration u against time."""
    fig, ax = _new(f"Fig {number}: {title}", ax)
    ax.plot(result.t, result.internals["u"])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("commanded q2_ddot, u [rad/s^2]")
    return fig


def fig_torque(result, number: int, title: str, *, ax=None):
    """The waist torque tau2 against time."""
    fig, ax = _new(f"Fig {number}: {title}", ax)
    ax.plot(result.t, result.tau2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("waist torque tau2 [N m]")
    return fig


def fig_sigma(result, number: int, title: str, *, ax=None):
    """The sliding constraint sigma(x) against time, with the reach time."""
    fig, ax = _new(f"Fig {number}: {title}", ax)
    ax.plot(result.t, result.internals["sigma"])
    if np.isfinite(result.reach_time):
        ax.axvline(result.reach_time, color="r", ls=":", label=f"reached at {result.reach_time:.2f} s")
        ax.legend(fontsize=8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("sigma(x) [N m/s]")
    return fig


def note_figures(params) -> dict:
    """All of Figs 5-16 as {filename: Figure}."""
    torque, pd = ex.sliding_mode_runs(params)
    figs = {
        "fig05_gravity_load.png": fig5_gravity_load(params),
        "fig06_oscillation.png": fig_oscillation(params, ex.oscillation_experiment(params, coriolis=False), 6),
        "fig07_oscillation_coriolis.png": fig_oscillation(params, ex.oscillation_experiment(params, coriolis=True), 7),
        "fig08_switching.png": fig8_switching(params, ex.switching_run(params)),
        "fig09_sliding_torque_states.png": fig_states(torque, 9, "sliding-mode torque control: state variables"),
        "fig10_sliding_torque_angles.png": fig_angles(torque, 10, "sliding-mode torque control: joint angles"),
        "fig11_sliding_torque_accel.png": fig_accel(torque, 11, "sliding-mode torque control: desired q2 acceleration"),
        "fig12_sliding_torque_torque.png": fig_torque(torque, 12, "sliding-mode torque control: waist torque"),
        "fig13_sliding_torque_sigma.png": fig_sigma(torque, 13, "sliding-mode torque control: constraint sigma(x)"),
        "fig14_sliding_pd_states.png": fig_states(pd, 14, "sliding mode through PD commands: states"),
        "fig15_sliding_pd_angles.png": fig_angles(pd, 15, "sliding mode through PD commands: joint angles"),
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
