"""Gain search figure: the score of every candidate in the order evaluated, with the best so
far, and the test grid's recovered states under the default and the best gains."""

from __future__ import annotations

from . import _mpl

PHASE_COLOURS = {"default": "black", "global": "tab:blue", "local": "tab:orange", "de": "tab:purple"}


def plot_tuning(report, path=None, *, fig=None):
    """The figure of a :class:`~atlas_balance.analysis.tune.TuneReport`: the candidates' scores
    (one panel), with the default and best gains' maps of the test grid when the report has
    them (three panels); saved to ``path`` if given. Returns the figure."""
    import numpy as np
    from matplotlib.colors import ListedColormap

    cands = report.candidates
    maps = report.maps
    ncol = 3 if maps is not None else 1
    own = fig is None
    fig = _mpl.figure(fig, figsize=(4.6 * ncol, 3.8))
    axes = fig.subplots(1, ncol, squeeze=False)
    ax = axes[0, 0]
    idx = np.array([c.index for c in cands])
    frac = np.array([c.score.success_fraction for c in cands])
    for phase in dict.fromkeys(c.phase for c in cands):
        sel = np.array([c.phase == phase for c in cands])
        ax.scatter(idx[sel], frac[sel], s=16, color=PHASE_COLOURS.get(phase, "tab:gray"), label=phase, zorder=3)
    ax.step(idx, np.maximum.accumulate(frac), where="post", color="tab:green", label="best so far")
    ax.axhline(report.default.score.success_fraction, color="black", ls="--", lw=0.8, label="default gains")
    ax.set_xlabel("candidate (order evaluated)")
    ax.set_ylabel("fraction of test states balanced")
    ax.set_title(f"{report.controller}: {report.method} search, seed {report.seed}")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    if maps is not None:
        q1 = np.asarray(maps.q1)
        q1d = np.asarray(maps.q1d)
        bound = report.capture_bound
        for ax, success, label, cand in ((axes[0, 1], maps.default_success, "default", report.default),
                                         (axes[0, 2], maps.best_success, "best", report.best)):
            ok = np.asarray(success, dtype=float)
            ax.pcolormesh(q1, q1d, ok.T, cmap=ListedColormap(["0.85", "tab:green"]),
                          vmin=0, vmax=1, shading="nearest")
            if bound and len(q1d) > 1:
                # the linear capture band |q1 + q1_dot / omega| < bound passes through the grid's corners
                omega = maps.omega
                for sgn in (1.0, -1.0):
                    ax.plot(q1, omega * (sgn * bound - q1), color="tab:red", lw=1.0)
                ax.set_ylim(q1d.min(), q1d.max())
            ax.set_title(f"{label} gains: {cand.score.success_fraction:.1%} balanced")
            ax.set_xlabel("q1 [rad]")
            ax.set_ylabel("q1_dot [rad/s]")
        if bound:
            axes[0, 2].plot([], [], color="tab:red", lw=1.0, label="linear capture bound")
            axes[0, 2].legend(fontsize=7, loc="upper right")
    if own:
        fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
