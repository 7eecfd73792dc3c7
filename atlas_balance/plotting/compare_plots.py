"""Figure of ``atlas-balance compare``: controllers' regions of attraction on the standard slice
against the physical limit, and the fractions of the physical limit they reach."""

from __future__ import annotations

import itertools

import numpy as np

from . import _mpl

_COLOURS = {"none": "0.5", "lqr": "tab:blue", "sliding-torque": "tab:orange", "sliding-pd": "tab:green",
            "switching": "tab:red"}


def plot_comparison(result, path=None, title: str | None = None, *, fig=None):
    """The comparison figure of a :class:`~atlas_balance.analysis.compare.ComparisonResult`: the
    ROAs on the standard slice over the physical limit, and the fractions of the limit each
    controller reaches (two panels); saved (PNG) to ``path`` if given. Returns the figure."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    own = fig is None
    fig = _mpl.figure(fig, figsize=(12, 5))
    ax, bx = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.2, 1]})
    A, B = result.grid_a, result.grid_b
    a_name, b_name = result.slice["axes"]
    ax.contourf(A, B, result.physical_mask.astype(float), levels=[0.5, 1.5], colors=["0.88"])
    handles = [Patch(color="0.88", label=f"physically recoverable ({result.physical.area_method})")]
    if result.boundary is not None:
        pts = np.asarray(result.boundary.points)
        good = np.all(np.isfinite(pts), axis=1)
        ax.plot(pts[good, 0], pts[good, 1], "k.", ms=6)
        handles.append(Line2D([], [], color="k", marker=".", ls="", label="optimised boundary rays"))
    others = itertools.cycle([f"C{i}" for i in range(4, 10)])  # for controllers of one's own
    for name, ok in result.roa.items():
        c = _COLOURS.get(name) or next(others)
        if ok.any() and not ok.all():
            ax.contour(A, B, ok.astype(float), levels=[0.5], colors=[c], linewidths=1.8)
        handles.append(Line2D([], [], color=c, lw=1.8, label=f"{name} ROA"))
    ax.set_xlabel(f"{a_name} [rad]")
    ax.set_ylabel(f"{b_name} [rad/s]" if b_name.endswith("d") else f"{b_name} [rad]")
    ax.set_title("standard slice (q2 = q2_dot = 0)")
    ax.legend(handles=handles, fontsize=7, loc="upper right")

    names = [r.controller for r in result.rows]
    x = np.arange(len(names))
    w = 0.27

    def vals(key):
        return [getattr(r, key) or 0.0 for r in result.rows]

    bx.bar(x - w, vals("lean_fraction_positive"), w, label="max lean +")
    bx.bar(x, vals("lean_fraction_negative"), w, label="max lean -")
    bx.bar(x + w, vals("area_fraction"), w, label="ROA area on slice")
    bx.axhline(1.0, color="k", lw=1, ls="--")
    bx.set_xticks(x)
    bx.set_xticklabels(names, rotation=20, fontsize=8)
    bx.set_ylabel("fraction of the physical limit")
    bx.legend(fontsize=8)
    lim = result.limits

    def fmt(v, unit):
        return "none" if not np.isfinite(v) else f"{v:g} {unit}"

    fig.suptitle(title or (f"controllers vs physical limit: |q2| {fmt(lim.q2_max, 'rad')}, "
                           f"|tau2| {fmt(lim.tau_max, 'N m')}, |q2_dot| {fmt(lim.q2d_max, 'rad/s')}"))
    if own:
        fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110, format="png")
    return fig
