"""Recovery runs of controllers side by side against the waist's limits (docs/limit-aware.md):
lean q1, waist angle q2 and waist torque over time, the limits drawn as dashed lines, each run
labelled with its status."""

from __future__ import annotations

import math

from ..model.limits import WaistLimits
from . import _mpl

COLOURS = {"limit-aware": "tab:purple", "sliding-pd": "tab:green", "sliding-torque": "tab:orange", "lqr": "tab:blue"}


def plot_recovery(runs: dict, limits: dict, path, title: str) -> None:
    """``runs``: label -> SimulationResult from the same initial state; ``limits``: the waist
    limits (anything ``WaistLimits.of`` reads). Writes a PNG to ``path``."""
    limits = WaistLimits.of(limits)
    plt = _mpl.pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    for label, r in runs.items():
        c = COLOURS.get(label)
        name = f"{label}: {r.status}"
        axes[0].plot(r.t, r.q[:, 0], color=c, label=name)
        axes[1].plot(r.t, r.q[:, 1], color=c, label=name)
        axes[2].plot(r.t, r.tau2, color=c, label=name, lw=0.8)
    for ax, key, unit in ((axes[1], "q2_max", "rad"), (axes[2], "tau_max", "N m")):
        v = getattr(limits, key)
        if math.isfinite(v):
            for s in (1, -1):
                ax.axhline(s * v, color="k", ls="--", lw=0.8, label=f"limit ±{v:g} {unit}" if s > 0 else None)
    axes[0].set_ylabel("lean q1 [rad]")
    axes[1].set_ylabel("waist q2 [rad]")
    axes[2].set_ylabel("waist torque tau2 [N m]")
    axes[2].set_xlabel("time [s]")
    axes[0].axhline(0.0, color="0.7", lw=0.5)
    axes[1].legend(loc="upper right", fontsize=8)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(title, fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
