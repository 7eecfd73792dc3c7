"""Figures of the Atlas work: a 3D balance run, the identification experiments, a
stick-figure animation of a run (the fallback when there is no OpenGL for MuJoCo's renderer),
and the MP4 encoding of MuJoCo-rendered frames (:func:`save_frames_video`, used by
:func:`atlas_balance.atlas.render.render_run`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import _mpl


def plot_atlas_run(result, path=None, prediction=None, *, fig=None):
    """Angles, torques and the COM against the foot edges of one 3D run (three panels); saved
    to ``path`` if given. Returns the figure."""
    own = fig is None
    fig = _mpl.figure(fig, figsize=(8, 9))
    ax = fig.subplots(3, 1, sharex=True)
    t = result.t
    ax[0].plot(t, result.q[:, 0], label="q1 (lean from balanced pose)")
    ax[0].plot(t, result.q[:, 1], label="q2 (waist)")
    lo, hi = result.waist_limits
    ax[0].axhline(hi, color="k", ls=":", lw=0.8, label="back_bkx limits (as q2)")
    ax[0].axhline(lo, color="k", ls=":", lw=0.8)
    ax[0].set_ylabel("rad")
    ax[0].legend(loc="best", fontsize=8)
    ax[0].set_title(f"{result.controller}: lean {result.lean:+.4f} rad, push {result.push:+.1f} N s "
                    f"-> {result.status}" + (f" (acrobot: {prediction['status']})" if prediction else ""))
    ax[1].plot(t, result.back_torque, label="back_bkx torque")
    ax[1].plot(t, result.ankle_torque, label="stance ankle roll torque")
    ax[1].set_ylabel("N m")
    ax[1].legend(loc="best", fontsize=8)
    ax[2].plot(t, result.com_y, label="COM lateral, from ankle axis")
    ax[2].axhline(result.foot_edges[0], color="r", ls="--", lw=0.8, label="foot edges")
    ax[2].axhline(result.foot_edges[1], color="r", ls="--", lw=0.8)
    ax[2].set_ylabel("m (+ = left)")
    ax[2].set_xlabel("t [s]")
    ax[2].legend(loc="best", fontsize=8)
    if own:
        fig.tight_layout()
    if path is not None:
        fig.savefig(path)
    return fig


def plot_identification(static: dict, moves: dict, path=None, *, fig=None):
    """Measured vs computed gravity loads with the equilibrium line (Figs 4-5), and q1 against
    q2 for fast waist moves (Figs 6-7): three panels; saved to ``path`` if given. Returns the
    figure."""
    own = fig is None
    fig = _mpl.figure(fig, figsize=(14, 4.2))
    ax = fig.subplots(1, 3)
    q1, q2 = np.array(static["q1"]), np.array(static["q2"])
    gm, gc = np.array(static["g_measured"]), np.array(static["g_computed"])
    sc = ax[0].scatter(q2, q1, c=gm, cmap="coolwarm")
    fig.colorbar(sc, ax=ax[0], label="measured g = -g(1) [N m]")
    qq = np.linspace(q2.min(), q2.max(), 50)
    ax[0].plot(qq, -static["Kg2"] / static["Kg1"] * qq, "k-", label="equilibrium, measured fit")
    cm = static["computed_multibody"]
    ax[0].plot(qq, -cm["Kg2"] / cm["Kg1"] * qq, "g--", label="equilibrium, computed")
    ax[0].set_xlabel("q2 [rad]")
    ax[0].set_ylabel("q1 [rad]")
    ax[0].legend(fontsize=8)
    ax[0].set_title("static poses (Fig 4)")
    ax[1].plot(gc, gm, "o")
    lim = [min(gc.min(), gm.min()), max(gc.max(), gm.max())]
    ax[1].plot(lim, lim, "k:")
    ax[1].set_xlabel("computed g [N m]")
    ax[1].set_ylabel("measured g [N m]")
    ax[1].set_title(f"Kg1 {static['Kg1']:.0f} vs {cm['Kg1']:.0f}, Kg2 {static['Kg2']:.0f} vs {cm['Kg2']:.0f}")
    ax[2].plot(moves["q2"], moves["q1"], "-")
    ax[2].set_xlabel("q2 [rad]")
    ax[2].set_ylabel("q1 [rad]")
    ax[2].set_title(f"fast moves: slope {moves['slope']:.3f} (-M12/M11 {moves['expected']:.3f})")
    if own:
        fig.tight_layout()
    if path is not None:
        fig.savefig(path)
    return fig


def stick_animation(frames, parents, path, foot_edges=None, fps: int = 20) -> str:
    """Front view (y, z) stick figure of recorded body positions. ``frames``: [(t, xpos)];
    ``parents``: body parent ids. Writes a GIF (pillow), an MP4 only if ffmpeg exists, else a
    PNG strip. Returns a sentence saying what was written."""
    plt = _mpl.pyplot()
    import shutil

    from matplotlib import animation

    path = Path(path)
    suffix = path.suffix.lower()
    fig, ax = plt.subplots(figsize=(4, 5))
    allp = np.concatenate([f[1][1:] for f in frames])
    ax.set_xlim(allp[:, 1].min() - 0.3, allp[:, 1].max() + 0.3)
    ax.set_ylim(-0.05, allp[:, 2].max() + 0.1)
    ax.set_aspect("equal")
    ax.axhline(0.0, color="k", lw=1)
    lines = [ax.plot([], [], "b-", lw=2)[0] for _ in range(1, len(parents))]
    title = ax.set_title("")

    def draw(i):
        t, xp = frames[i]
        for b in range(1, len(parents)):
            p = parents[b]
            if p == 0:
                lines[b - 1].set_data([], [])
                continue
            lines[b - 1].set_data([xp[p, 1], xp[b, 1]], [xp[p, 2], xp[b, 2]])
        title.set_text(f"t = {t:.2f} s (front view, y left)")
        return lines

    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        path = path.with_suffix(".gif")
        suffix = ".gif"
        note = "ffmpeg not found: wrote a GIF instead of MP4"
    else:
        note = ""
    if suffix == ".gif":
        try:
            anim = animation.FuncAnimation(fig, draw, frames=len(frames), blit=False)
            anim.save(str(path), writer=animation.PillowWriter(fps=fps))
            plt.close(fig)
            return f"stick-figure animation {path} ({len(frames)} frames{'; ' + note if note else ''})"
        except Exception:  # pillow missing: fall through to a strip
            path = path.with_suffix(".png")
            suffix = ".png"
    if suffix == ".mp4":
        anim = animation.FuncAnimation(fig, draw, frames=len(frames), blit=False)
        anim.save(str(path), writer=animation.FFMpegWriter(fps=fps))
        plt.close(fig)
        return f"stick-figure animation {path} (MP4)"
    plt.close(fig)
    n = min(8, len(frames))
    idx = np.linspace(0, len(frames) - 1, n).astype(int)
    fig, axs = plt.subplots(1, n, figsize=(2 * n, 3), sharey=True)
    for a, i in zip(np.atleast_1d(axs), idx):
        t, xp = frames[i]
        for b in range(1, len(parents)):
            p = parents[b]
            if p:
                a.plot([xp[p, 1], xp[b, 1]], [xp[p, 2], xp[b, 2]], "b-")
        a.axhline(0, color="k")
        a.set_aspect("equal")
        a.set_title(f"{t:.2f} s", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return f"stick-figure strip {path} (PNG, {n} frames)"


def save_frames_video(images, path, fps: int = 20) -> None:
    """Encode rendered RGB frames (``images``: equal-size height x width x 3 arrays, as from
    :func:`atlas_balance.atlas.render.render_run`) into an MP4 at ``path`` with ffmpeg; one
    figure pixel per image pixel, no axes."""
    plt = _mpl.pyplot()
    from matplotlib import animation

    height, width = images[0].shape[:2]
    fig = plt.figure(figsize=(width / 100, height / 100), dpi=100)
    im = plt.imshow(images[0])
    plt.axis("off")
    anim = animation.FuncAnimation(fig, lambda i: im.set_data(images[i]), frames=len(images))
    anim.save(str(path), writer=animation.FFMpegWriter(fps=fps))
    plt.close(fig)
