"""The 3D physical limit's figure (docs/limit-aware.md, "The 3D physical limit"): runs of the 3D
Atlas side by side — lean q1, waist q2 and waist torque against time, the waist range and
effort as dashed lines, each run labelled with its lean and status, a stroke's hand-over marked."""

from __future__ import annotations

import math

import numpy as np

from . import _mpl


def plot_stroke_runs(runs: dict, q2_max: float, tau_max: float, path=None, *, fig=None, title: str = ""):
    """``runs``: label -> (AtlasResult, hand-over time or nan). Three stacked axes (q1, q2,
    waist torque on the acrobot's sign: tau2 = -back_bkx torque). Returns the figure (saved to
    ``path`` when given; closing is the caller's)."""
    fig = _mpl.figure(fig, figsize=(7.5, 7.5))
    axes = fig.subplots(3, 1, sharex=True)
    for i, (label, (r, t_h)) in enumerate(runs.items()):
        c = f"C{i}"
        name = f"{label}: lean {r.lean:+.4f} rad, {r.status}"
        axes[0].plot(r.t, r.q[:, 0], color=c, label=name)
        axes[1].plot(r.t, r.q[:, 1], color=c, label=name)
        axes[2].plot(r.t, -np.asarray(r.back_torque), color=c, lw=0.8, label=name)
        if math.isfinite(t_h) and t_h > 0:
            for ax in axes:
                ax.axvline(t_h, color=c, ls=":", lw=0.9)
    for ax, v, unit in ((axes[1], q2_max, "rad"), (axes[2], tau_max, "N m")):
        for s in (1, -1):
            ax.axhline(s * v, color="k", ls="--", lw=0.8, label=f"limit ±{v:.4g} {unit}" if s > 0 else None)
    axes[0].axhline(0.0, color="0.7", lw=0.5)
    axes[0].set_ylabel("lean q1 [rad]")
    axes[1].set_ylabel("waist q2 [rad]")
    axes[2].set_ylabel("waist torque tau2 [N m]")
    axes[2].set_xlabel("time [s]  (dotted: the stroke's hand-over to limit-aware)")
    axes[0].legend(loc="upper right", fontsize=7)
    axes[1].legend(loc="lower right", fontsize=7)
    if title:
        axes[0].set_title(title, fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
