"""Figure of ``atlas-balance compare``: controllers' regions of attraction on the standard slice
against the physical limit, and the fractions of the physical limit they reach.

On the map every controller's region is an outline of its own width, the largest region's
widest and drawn first, so that outlines which coincide (sliding-torque and sliding-pd) stay
visible as nested stripes (a wide colour with a narrower one inside it); the physically recoverable area is the set the analysis counts (with the
``rays`` method: the polygon through the optimised rays united with the points some
controller recovers), and the polygon itself is outlined and named with its number of rays.
The title says which limits the simulations had and which caps the trajectory optimiser used
where a limit is infinite."""

from __future__ import annotations

import itertools
import math

import numpy as np

from . import _mpl

_COLOURS = {"none": "0.5", "lqr": "tab:blue", "sliding-torque": "tab:orange", "sliding-pd": "tab:green", "limit-aware": "tab:purple",
            "switching": "tab:red"}
_LW_MIN, _LW_STEP = 1.3, 1.5  # outline widths: narrowest, and the step between controllers
_LIMIT_NAMES = (("q2_max", "|q2|", "rad"), ("tau_max", "|tau2|", "N m"), ("q2d_max", "|q2_dot|", "rad/s"))


def limits_text(limits, bounds=None) -> str:
    """"|q2| <= 0.6 rad, |tau2| no limit (optimiser caps 2000 N m), |q2_dot| ...": each limit
    of ``limits`` (a :class:`~atlas_balance.analysis.limit.Limits`), and for an infinite one the
    finite bound the trajectory optimiser imposed instead (``bounds``: the physical limit's
    imposed bounds), if any."""
    bounds = bounds or {}
    parts = []
    for key, label, unit in _LIMIT_NAMES:
        v = float(getattr(limits, key))
        if math.isfinite(v):
            parts.append(f"{label} <= {v:g} {unit}")
            continue
        cap = bounds.get(key)
        text = f"{label} no limit"
        if cap is not None and math.isfinite(float(cap)):
            text += f" (optimiser caps {float(cap):g} {unit})"
        parts.append(text)
    return ", ".join(parts)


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
    method = result.physical.area_method
    ax.contourf(A, B, result.physical_mask.astype(float), levels=[0.5, 1.5], colors=["0.88"])
    handles = []
    boundary = result.boundary
    if method == "rays" and boundary is not None:
        n_rays = int(np.sum(np.asarray(boundary.success, dtype=bool)))
        handles.append(Patch(color="0.88", label="physically recoverable: the polygon united with "
                                                 "the points a controller recovers"))
        pts = np.asarray(boundary.points, dtype=float)
        good = np.all(np.isfinite(pts), axis=1) & np.asarray(boundary.success, dtype=bool)
        if good.any():
            p = np.vstack([pts[good], pts[good][:1]])
            ax.plot(p[:, 0], p[:, 1], color="k", lw=0.9, ls="--", marker=".", ms=7, zorder=4)
            handles.append(Line2D([], [], color="k", lw=0.9, ls="--", marker=".", ms=7,
                                  label=f"interpolated polygon through {n_rays} optimised rays"))
    else:
        handles.append(Patch(color="0.88", label=f"physically recoverable ({method})"))
    others = itertools.cycle([f"C{i}" for i in range(4, 10)])  # for controllers of one's own
    items = list(result.roa.items())
    colours = {name: (_COLOURS.get(name) or next(others)) for name, _ in items}
    # widths by region size (ties: listed order): the largest widest, drawn first, underneath
    rank = sorted(range(len(items)), key=lambda i: (-int(items[i][1].sum()), i))
    width = {items[i][0]: _LW_MIN + _LW_STEP * (len(items) - 1 - r) for r, i in enumerate(rank)}
    for r, i in enumerate(rank):
        name, ok = items[i]
        if ok.any() and not ok.all():
            ax.contour(A, B, ok.astype(float), levels=[0.5], colors=[colours[name]], linewidths=width[name],
                       zorder=3 + r / len(items))
    for name, ok in items:
        extent = " (empty on this slice)" if not ok.any() else " (the whole slice)" if ok.all() else ""
        handles.append(Line2D([], [], color=colours[name], lw=min(width[name], 5.0),
                              label=f"{name} ROA{extent}"))
    ax.set_xlabel(f"{a_name} [rad]")
    ax.set_ylabel(f"{b_name} [rad/s]" if b_name.endswith("d") else f"{b_name} [rad]")
    ax.set_title("standard slice (q2 = q2_dot = 0)")
    ax.legend(handles=handles, fontsize=7, loc="upper right", framealpha=0.9)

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
    fig.suptitle(title or f"controllers vs physical limit: {limits_text(result.limits, result.physical.bounds)}",
                 fontsize=11)
    if own:
        fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110, format="png")
    return fig
