"""Robustness curves: one subplot per factor (success rate and median settle time vs level),
plus the Monte Carlo distribution of per-sample success rates.

Success and upright rates are drawn on a fixed 0..1 axis; a settle-time axis spans at least
SETTLE_MIN_SPAN seconds or SETTLE_MIN_FRACTION of the settle time (:func:`settle_limits`), so
that sub-millisecond differences do not look like trends."""

from __future__ import annotations

import math

from . import _mpl

#: smallest span of a settle-time axis [s], and as a fraction of the largest settle time
SETTLE_MIN_SPAN = 0.1
SETTLE_MIN_FRACTION = 0.1


def settle_limits(values, min_span: float = SETTLE_MIN_SPAN, min_fraction: float = SETTLE_MIN_FRACTION):
    """(low, high) of a settle-time axis for ``values`` [s] (NaN ignored): the data's range with
    5 % margins, widened about its middle to at least max(min_span, min_fraction * max|value|)
    and kept >= 0; None when no value is finite."""
    finite = [float(v) for v in values if v is not None and math.isfinite(v)]
    if not finite:
        return None
    lo, hi = min(finite), max(finite)
    pad = 0.05 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    need = max(min_span, min_fraction * max(abs(lo), abs(hi)))
    if hi - lo < need:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5 * need, mid + 0.5 * need
    if lo < 0 <= min(finite):
        lo, hi = 0.0, hi - lo
    return lo, hi


def plot_robustness(report, path=None, *, fig=None):
    """The figure of a :class:`~atlas_balance.analysis.robustness.RobustnessReport`: one panel
    per factor (success and upright rate, median settle time on a twin axis) and the Monte
    Carlo histogram; saved (PNG) to ``path`` if given. Returns the figure."""
    factors = report.factors
    mc = report.monte_carlo
    n = len(factors) + (1 if mc.samples else 0)
    ncol = 4 if n > 6 else max(1, min(n, 3))
    nrow = max(1, math.ceil(n / ncol))
    own = fig is None
    fig = _mpl.figure(fig, figsize=(3.6 * ncol, 2.8 * nrow))
    axes = fig.subplots(nrow, ncol, squeeze=False)
    flat = axes.ravel()
    for ax, (name, e) in zip(flat, factors.items()):
        levels = list(e.levels)
        x_label = e.unit
        if name == "torque_limit":
            # plot against the fraction of nominal peak torque; the base (no limit) at the right
            fr = e.extras["peak_fraction"]
            finite = [f for f in fr if math.isfinite(f)]
            right = (max(finite) * 1.25) if finite else 2.0
            xs = [f if math.isfinite(f) else right for f in fr]
            x_label = "limit / nominal peak torque (right: base)"
        elif name == "delay":
            xs = [1e3 * v for v in levels]
            x_label = "delay [ms]"
        else:
            xs = levels
        order = sorted(range(len(xs)), key=lambda i: xs[i])
        xs_o = [xs[i] for i in order]
        sr = [e.success_rate[i] for i in order]
        st = [e.median_settle_time[i] for i in order]
        ax.plot(xs_o, sr, "o-", color="C0", label="success", clip_on=False, zorder=3)
        ax.plot(xs_o, [e.upright_rate[i] for i in order], "^:", color="C2", ms=3, label="upright",
                clip_on=False, zorder=3)
        ax.set_ylim(0.0, 1.0)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(x_label, fontsize=8)
        ax.tick_params(labelsize=7)
        if name in ("angle_noise", "rate_noise", "servo_bandwidth") and all(v > 0 for v in xs_o[1:]):
            if xs_o and xs_o[0] > 0:
                ax.set_xscale("log")
            else:
                ax.set_xscale("symlog", linthresh=min(v for v in xs_o if v > 0))
        if name == "torque_limit" and any(not math.isfinite(f) for f in fr):
            ax.annotate("no limit", (right, 1.0), xytext=(0, -12), textcoords="offset points", ha="center",
                        fontsize=6, color="0.3")
        ax2 = ax.twinx()
        ax2.plot(xs_o, st, "s--", color="C1", ms=3)
        ax2.ticklabel_format(axis="y", useOffset=False)
        lim = settle_limits(st)
        if lim is not None:
            ax2.set_ylim(*lim)
        ax2.set_ylabel("median settle [s]", fontsize=7, color="C1")
        ax2.tick_params(labelsize=7, colors="C1")
        ax.set_ylabel("success rate", fontsize=7, color="C0")
    if factors:
        flat[0].legend(fontsize=6, loc="lower left")
    k = len(factors)
    if mc.samples:
        ax = flat[k]
        ax.hist(mc.sample_success_rate, bins=11, range=(0, 1), color="C4")
        ax.set_title(f"Monte Carlo ({mc.samples} samples, scale {mc.scale:g}): "
                     f"success {mc.success_rate:.2f}", fontsize=8)
        ax.set_xlabel("success rate per sample", fontsize=8)
        ax.set_ylabel("samples (parameter draws)", fontsize=7)
        from matplotlib.ticker import MaxNLocator

        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.tick_params(labelsize=7)
        k += 1
    for ax in flat[k:]:
        ax.set_visible(False)
    nom = report.nominal
    fig.suptitle(f"robustness of {report.controller}: nominal success "
                 f"{nom.success_rate:.2f} on {nom.n} test states", fontsize=10)
    if own:
        fig.tight_layout()
    if path is not None:
        fig.savefig(path, format="png", dpi=110)
    return fig
