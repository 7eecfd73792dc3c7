"""The calibration's measurements against its fits (atlas_balance.atlas.calibration)."""

from __future__ import annotations

import numpy as np

from . import _mpl


def plot_calibration(cal, path=None, *, fig=None):
    """Three panels: the static poses' measured joint torques against the fitted gravity load
    (ankle and waist, with y = x), each pose's fit residual over its waist angle, and for the
    slow waist moves both sides of the fitted momentum equations over time (the gravity and
    torque impulses measured, the fitted inertia times the measured rates). Saved to ``path``
    if given; returns the figure."""
    own = fig is None
    fig = _mpl.figure(fig, figsize=(15, 4.4))
    ax = fig.subplots(1, 3)
    P = {k: np.asarray(v, float) for k, v in cal.poses.items()}
    E = cal.estimates
    for key, label, marker in (("tau1", "ankle (g(1))", "o"), ("tau2", "waist (g(2))", "s")):
        ax[0].plot(P[f"{key}_fit"], P[key], marker, ls="", label=label)
    lim = [min(P["tau1"].min(), P["tau2"].min()), max(P["tau1"].max(), P["tau2"].max())]
    ax[0].plot(lim, lim, "k:", lw=1)
    ax[0].set_xlabel("fitted gravity load [N m]")
    ax[0].set_ylabel("measured joint torque [N m]")
    ax[0].legend(fontsize=8)
    ax[0].set_title(f"static poses ({len(P['q1'])})\nKg1 {E['Kg1'].value:.0f} (URDF {E['Kg1'].urdf:.0f}), "
                    f"Kg2 {E['Kg2'].value:.0f} ({E['Kg2'].urdf:.0f})", fontsize=9)
    ax[1].plot(P["q2"], P["tau1"] - P["tau1_fit"], "o", label="ankle")
    ax[1].plot(P["q2"], P["tau2"] - P["tau2_fit"], "s", label="waist")
    ax[1].axhline(0.0, color="k", lw=0.8)
    ax[1].set_xlabel("q2 [rad]")
    ax[1].set_ylabel("measured - fitted [N m]")
    ax[1].legend(fontsize=8)
    off = E["posture_offset"]
    ax[1].set_title(f"residuals\nbalanced pose {off.value:+.4f} rad (URDF {off.urdf:+.4f}), "
                    f"waist ff {E['waist_gravity_ff'].value:.1f} N m ({E['waist_gravity_ff'].urdf:.1f})", fontsize=9)
    for i, mv in enumerate(cal.moves):
        t = np.asarray(mv["t"])
        ls = "-" if i == 0 else "--"
        ax[2].plot(t, mv["p1_impulse"], ls, color="C0", lw=1.2, label="ankle: -integral of g(1)" if i == 0 else None)
        ax[2].plot(t, mv["p1_fit"], ls, color="C1", lw=0.8, label="fitted M11 q1d + M12 q2d" if i == 0 else None)
        ax[2].plot(t, mv["p2_impulse"], ls, color="C2", lw=1.2, label="waist: integral of tau2 - g(2) - ..." if i == 0 else None)
        ax[2].plot(t, mv["p2_fit"], ls, color="C3", lw=0.8, label="fitted M12 q1d + b q2d" if i == 0 else None)
    ax[2].set_xlabel("t [s] (dashed: the second move, opposite sign)")
    ax[2].set_ylabel("momentum [kg m^2/s]")
    ax[2].legend(fontsize=7)
    r = E["M12_M11"]
    ax[2].set_title(f"waist moves, ankle free\nM12/M11 {r.value:.4f} (URDF {r.urdf:.4f}), "
                    f"b4 {E['b4'].value:.0f} ({E['b4'].urdf:.0f}) N m/rad", fontsize=9)
    if own:
        fig.tight_layout()
    if path is not None:
        fig.savefig(path)
    return fig
