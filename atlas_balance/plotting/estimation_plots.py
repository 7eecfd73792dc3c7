"""The state estimator on the whole robot (scripts/estimation_study.py): the largest lean caught
per case and side, without the estimator and with it, beside the targets."""

from __future__ import annotations

import numpy as np

from . import _mpl

#: how each variant of the study is drawn: (label, face colour, hatch)
VARIANT_STYLE = {"today": ("today (raw IMU lean)", "0.72", "//"), "estimator": ("with the estimator (kf)", "C0", "")}


def _rests_text(side: dict | None) -> str:
    if not side or side.get("rests") is None:
        return ""
    return f"{100 * side['rests']:.0f}%"


def plot_study_ranges(result: dict, path=None, *, fig=None):
    """Two panels, toward the left (+ lean) above the right (- lean): for each case of
    ``result`` (the study's JSON: ``cases`` [{key, name or a short label, variants: {variant:
    {left, right: {caught, rests}}}}], optional ``targets`` [{case, left, right}] of caught leans, optional
    ``resolution``, ``controller``, ``duration``), a bar per variant at its largest caught lean
    [mrad], labelled half-way up with the share of its caught runs that come to rest (a bar
    below 3 mrad: above it, or its value when it has no share), and the case's
    target as a black line across its bars. A case or variant missing from ``result`` leaves
    a gap. Saved to ``path`` (PNG) if given; returns the figure."""
    own = fig is None
    fig = _mpl.figure(fig, figsize=(12, 7.5))
    axes = fig.subplots(2, 1, sharex=True)
    cases = list(result.get("cases", []))
    variants = [v for v in VARIANT_STYLE if any(v in c.get("variants", {}) for c in cases)]
    variants += sorted({v for c in cases for v in c.get("variants", {})} - set(variants))
    n = max(len(variants), 1)
    width = 0.8 / n
    x = np.arange(len(cases))
    goals = {}
    for t in result.get("targets", []):
        if t.get("left") is not None or t.get("right") is not None:
            goals[t["case"]] = t
    top = 0.0
    for ax, side, sign in ((axes[0], "left", "+"), (axes[1], "right", "-")):
        for j, variant in enumerate(variants):
            label, colour, hatch = VARIANT_STYLE.get(variant, (variant, f"C{j + 1}", ""))
            vals, texts = [], []
            for c in cases:
                s = c.get("variants", {}).get(variant, {}).get(side)
                vals.append(np.nan if s is None or s.get("caught") is None else 1e3 * s["caught"])
                texts.append(_rests_text(s))
            pos = x + (j - (n - 1) / 2) * width
            ax.bar(pos, vals, width * 0.92, color=colour, hatch=hatch, edgecolor="k", lw=0.5,
                   label=label if side == "left" else None)
            dark = colour not in ("0.72", "w", "white")
            for p, v, tx in zip(pos, vals, texts):
                if not np.isfinite(v):
                    continue
                top = max(top, v)
                if v < 3.0:  # a short bar: its label above it
                    ax.text(p, v + 0.2, tx or f"{v:.1f}", ha="center", va="bottom", fontsize=6.5, rotation=90)
                elif tx:  # half-way up: clear of the target lines, which sit near the tops
                    ax.text(p, v / 2, tx, ha="center", va="center", fontsize=6.5, rotation=90,
                            color="w" if dark else "k", bbox={"fc": colour, "ec": "none", "pad": 0.5})
        first = True
        for i, c in enumerate(cases):
            g = goals.get(c["key"], {}).get(side)
            if g is not None:
                ax.hlines(1e3 * g, i - 0.45, i + 0.45, colors="k", lw=1.6,
                          label="target (caught >=)" if first else None)
                top = max(top, 1e3 * g)
                first = False
        ax.set_ylabel(f"caught toward the {side} ({sign}) [mrad]")
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7, ncol=3)
    for ax in axes:
        ax.set_ylim(0.0, 1.3 * top + 1.0 if top > 0 else 1.0)
    axes[1].set_xticks(x)
    axes[1].set_xticklabels([c.get("label") or c.get("name") or c["key"] for c in cases], rotation=30, ha="right",
                            fontsize=7.5)
    res = result.get("resolution")
    what = f"{result.get('controller', 'limit-aware')} on the 3D Atlas, lean from the IMU"
    if result.get("duration") is not None:
        what += f", {result['duration']:g} s runs"
    if res is not None:
        what += f", bisection to {1e3 * res:.3g} mrad"
    axes[0].set_title(f"{what}\nlabels: share of the caught runs (at 1, 0.9 and 0.5 x the caught lean, "
                      "every seed) that come to rest", fontsize=9)
    if own:
        fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
