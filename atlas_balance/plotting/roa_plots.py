"""ROA map: statuses of a 2-D slice (or random samples) coloured, with the linear capture bound
(analysis/capture.py) drawn over it as the physical limit when the waist range is finite.

The title names the controller, the limits the runs had and their duration, so that maps of
different controllers or limits cannot be mistaken for one another."""

from __future__ import annotations

import math

import numpy as np

from ..model.limits import WaistLimits
from ..simulation.status import STATUS_NAMES
from . import _mpl

STATUS_COLOURS = {
    "balanced": "#2ca02c",
    "unsettled": "#ffbf00",
    "fell": "#d62728",
    "joint_limit": "#9467bd",
    "diverged": "#7f7f7f",
    "foot_tipped": "#8c564b",
}
LABELS = {"q1": "q1 [rad]", "q2": "q2 [rad]", "q1d": "q1_dot [rad/s]", "q2d": "q2_dot [rad/s]"}
AXES = ("q1", "q2", "q1d", "q2d")
NOTE_Q2_LIMIT = 0.6  # the note's "about +/- 0.6 rad" waist range (not drawn: a bound needs a limit)


def _capture_overlay(ax, params, axes, fixed, q2_limit, xlim, ylim, n=201):
    """Contour capture_margin = 0 on the slice for the finite waist limit ``q2_limit``; returns
    the legend label, or None (no finite limit: there is no capture bound to draw)."""
    from ..analysis.capture import capture_margin

    if q2_limit is None or not math.isfinite(q2_limit):
        return None
    q2max = float(q2_limit)
    a = np.linspace(*xlim, n)
    b = np.linspace(*ylim, n)
    A, B = np.meshgrid(a, b, indexing="ij")
    x = np.zeros(A.shape + (4,))
    for k, v in fixed.items():
        x[..., AXES.index(k)] = v
    x[..., AXES.index(axes[0])] = A
    x[..., AXES.index(axes[1])] = B
    m = capture_margin(params, x, q2max)
    if not (np.nanmin(m) < 0 < np.nanmax(m)):
        return None
    ax.contour(A, B, m, levels=[0.0], colors="k", linewidths=1.5, linestyles="--")
    return (f"linear capture bound for the q2 limit {q2max:g} rad: "
            f"|D + h/omega| = |b4| q2_max/omega^2")


def _limit_text(value, unit: str) -> str:
    v = float(value) if value is not None else math.inf
    return "no limit" if not math.isfinite(v) else f"<= {v:g} {unit}"


def _run_conditions(result, limits, duration):
    """The waist limits (a WaistLimits) and the duration of the runs: the given ones (``limits``:
    anything ``WaistLimits.of`` reads, e.g. SimulationOptions, analysis.limit.Limits, a mapping),
    else what the result's batch recorded."""
    if limits is not None:
        lim = WaistLimits.of(limits)
    else:
        lim = WaistLimits.from_options(getattr(getattr(result, "batch", None), "options", None) or {})
    if duration is None:
        duration = getattr(getattr(result, "batch", None), "duration", math.nan)
    return lim, float(duration)


def roa_title(result, controller=None, limits=None, duration=None) -> str:
    """"ROA of <controller>: success 24.0 % (q2=0, q2d=0)" and a second line with the limits
    and the duration of the runs (see :func:`plot_roa`)."""
    lim, dur = _run_conditions(result, limits, duration)
    name = controller if isinstance(controller, str) else (
        getattr(controller, "name", None) if controller is not None else None)
    name = name or (result.meta.get("controller") if getattr(result, "meta", None) else None) or "unnamed controller"
    fx = ", ".join(f"{k}={v:g}" for k, v in result.fixed.items())
    line1 = f"ROA of {name}: success {100 * result.success_fraction:.1f}%" + (f" ({fx})" if fx else "")
    line2 = (f"|tau2| {_limit_text(lim.tau_max, 'N m')}, |q2| {_limit_text(lim.q2_max, 'rad')}, "
             f"|q2_dot| {_limit_text(lim.q2d_max, 'rad/s')}; "
             + (f"{dur:g} s runs" if math.isfinite(dur) else "run length not given"))
    return f"{line1}\n{line2}"


def plot_roa(result, path, params, q2_limit: float | None = None, title: str | None = None,
             limit_boundary=None, *, ax=None, controller=None, limits=None, duration=None):
    """The ROA map of a :class:`~atlas_balance.analysis.roa.RoaResult`: statuses coloured, the
    linear capture bound (only for a finite waist limit: ``q2_limit``, else the runs' own
    q2 limit) and (``limit_boundary``, a :class:`~atlas_balance.analysis.limit.SliceBoundary`)
    the optimal-control limit drawn over them, the legend below the axes. Saved to ``path``
    unless it is None. Returns the figure.

    The title (unless ``title``) names ``controller`` (a name or an object with ``name``;
    default the result's ``meta["controller"]``), the limits (``limits``: anything
    ``WaistLimits.of`` reads; default the limits the batch ran with) and the run
    length ``duration`` [s] (default the batch's)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    run_limits, _ = _run_conditions(result, limits, duration)
    if q2_limit is None:
        q2_limit = run_limits.q2_max
    own = ax is None
    fig, ax = _mpl.axes(ax, figsize=(7.0, 6.4))
    cmap = ListedColormap([STATUS_COLOURS[s] for s in STATUS_NAMES])
    codes = result.batch.status_code
    if result.kind == "grid":
        a0, a1 = result.axes
        v0, v1 = result.values
        C = codes.reshape(v0.size, v1.size)
        ax.pcolormesh(v0, v1, C.T, cmap=cmap, vmin=-0.5, vmax=len(STATUS_NAMES) - 0.5, shading="nearest")
        xlim, ylim = (v0[0], v0[-1]), (v1[0], v1[-1])
        fixed = result.fixed
    else:
        a0 = result.axes[0]
        a1 = result.axes[1] if len(result.axes) > 1 else ("q1d" if a0 != "q1d" else "q1")
        x = result.states
        ax.scatter(x[:, AXES.index(a0)], x[:, AXES.index(a1)], c=codes, cmap=cmap, vmin=-0.5,
                   vmax=len(STATUS_NAMES) - 0.5, s=6, linewidths=0)
        lo0, hi0 = x[:, AXES.index(a0)].min(), x[:, AXES.index(a0)].max()
        lo1, hi1 = x[:, AXES.index(a1)].min(), x[:, AXES.index(a1)].max()
        xlim, ylim = (lo0, hi0 if hi0 > lo0 else lo0 + 1e-9), (lo1, hi1 if hi1 > lo1 else lo1 + 1e-9)
        # other box axes vary too: draw the bound on the slice through the fixed values / zero
        fixed = {k: v for k, v in result.fixed.items() if k not in (a0, a1)}
    handles = [Patch(color=STATUS_COLOURS[s], label=s) for s in STATUS_NAMES
               if np.any(codes == STATUS_NAMES.index(s))]
    label = _capture_overlay(ax, params, (a0, a1), fixed, q2_limit, xlim, ylim)
    if label:
        from matplotlib.lines import Line2D

        handles.append(Line2D([], [], color="k", ls="--", label=label))
    if limit_boundary is not None:
        from matplotlib.lines import Line2D

        pts = np.asarray(limit_boundary.points, dtype=float)
        ok = np.asarray(limit_boundary.success, dtype=bool)
        if ok.any():
            p = pts[ok]
            p = np.vstack([p, p[:1]])
            ax.plot(p[:, 0], p[:, 1], "b-o", ms=3, lw=1.2)
            handles.append(Line2D([], [], color="b", marker="o",
                                  label=f"optimal-control limit: polygon through {int(ok.sum())} optimised rays"))
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel(LABELS[a0])
    ax.set_ylabel(LABELS[a1])
    ax.set_title(title or roa_title(result, controller, limits, duration), fontsize=10)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize=7,
              framealpha=0.85)
    if own:
        fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")  # keep the legend below the axes in the file
    return fig
