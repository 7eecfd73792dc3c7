"""Figures of the Atlas work: a 3D balance run, the identification experiments, a
stick-figure animation of a run (the fallback when there is no OpenGL for MuJoCo's renderer),
and the MP4 encoding of MuJoCo-rendered frames (:func:`save_frames_video`, used by
:func:`atlas_balance.atlas.render.render_run`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import _mpl

STRIP_FRAMES = 8


def frame_rate(times, fps: float | None = None, speed: float = 1.0) -> tuple[float, float]:
    """(fps, speed): frames per second of the playback and its speed relative to real time.
    With ``fps`` None the video plays at ``speed`` x real time (fps = speed / median frame
    interval); with a given ``fps`` the speed follows from it."""
    t = np.asarray(times, dtype=float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    if not (dt > 0 and np.isfinite(dt)):
        return (float(fps) if fps else 20.0), 1.0
    if fps is None:
        return speed / dt, float(speed)
    return float(fps), float(fps) * dt


#: shortest GIF frame delay that players honour [s] (shorter delays are slowed or clamped)
GIF_MIN_DELAY = 0.02


def gif_stride(times, fps: float | None = None, speed: float = 1.0) -> int:
    """Every how many frames a GIF keeps, so that its frame delay is at least GIF_MIN_DELAY
    at the playback speed (1 unless the frames are closer than 20 ms of playback)."""
    fps_out, _ = frame_rate(times, fps, speed)
    return max(1, int(np.ceil(GIF_MIN_DELAY * fps_out - 1e-9)))


def speed_text(speed: float) -> str:
    """"real time" or "played at 2x real time"."""
    return "real time" if abs(speed - 1.0) < 0.01 else f"played at {speed:.3g}x real time"


def motion_spaced_indices(samples, n: int) -> np.ndarray:
    """Indices of ``n`` of the frames ``samples`` (one array per frame, e.g. body positions),
    spaced at equal increments of the accumulated motion sum |x_k+1 - x_k| (first and last
    frame included; evenly in frame number when nothing moves). Sorted, distinct."""
    X = np.asarray([np.asarray(s, dtype=float).ravel() for s in samples])
    m = len(X)
    if m <= n:
        return np.arange(m)
    step = np.linalg.norm(np.diff(X, axis=0), axis=1)
    step[~np.isfinite(step)] = 0.0
    s = np.concatenate([[0.0], np.cumsum(step)])
    if s[-1] <= 0:
        return np.unique(np.linspace(0, m - 1, n).round().astype(int))
    idx = np.searchsorted(s, np.linspace(0.0, s[-1], n), side="left").clip(0, m - 1)
    idx[0], idx[-1] = 0, m - 1
    idx = list(np.unique(idx))
    while len(idx) < n:  # motion concentrated in fewer frames than n: split the widest gap
        gaps = np.diff(idx)
        j = int(np.argmax(gaps))
        idx.insert(j + 1, idx[j] + gaps[j] // 2)
    return np.asarray(idx, dtype=int)


def plot_atlas_run(result, path=None, prediction=None, *, fig=None, torque_limit: float | None = None):
    """Angles, torques and the COM against the foot edges of one 3D run (three panels); saved
    to ``path`` if given. ``torque_limit`` [N m]: the back_bkx effort limit, drawn at +-limit on
    the torque panel (the URDF's; ``atlas`` passes it). Returns the figure."""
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
    if torque_limit is not None and np.isfinite(torque_limit):
        ax[1].axhline(torque_limit, color="k", ls=":", lw=0.8, label=f"back_bkx effort limit +-{torque_limit:g} N m")
        ax[1].axhline(-torque_limit, color="k", ls=":", lw=0.8)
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
    # diverging colours centred on g = 0 (white: balanced), the same range each side
    gmax = float(np.nanmax(np.abs(gm))) if gm.size and np.isfinite(gm).any() else 1.0
    gmax = gmax if gmax > 0 else 1.0
    sc = ax[0].scatter(q2, q1, c=gm, cmap="RdBu_r", vmin=-gmax, vmax=gmax, edgecolors="0.3", linewidths=0.4)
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


def strip_frame_indices(frames, n: int = STRIP_FRAMES) -> np.ndarray:
    """The frames of a PNG strip of a run [(t, xpos, ...)]: ``n`` at equal steps of the
    accumulated body motion (:func:`motion_spaced_indices` of the body positions; the world
    body 0 left out), so that a run that moves for 0.5 s and then stands still is not shown as
    six identical stills."""
    return motion_spaced_indices([np.asarray(f[1])[1:] for f in frames], n)


def stick_animation(frames, parents, path, foot_edges=None, fps: float | None = None, speed: float = 1.0) -> str:
    """Front view (y, z) stick figure of recorded body positions. ``frames``: [(t, xpos)];
    ``parents``: body parent ids. Writes a GIF (pillow), an MP4 only if ffmpeg exists, else a
    PNG strip of STRIP_FRAMES frames picked where the robot moves (:func:`strip_frame_indices`),
    each titled with its time. An animation plays at ``speed`` x real time (frame rate from the
    frame times) unless ``fps`` is given; each frame shows its time and the playback speed.
    Returns a sentence saying what was written."""
    plt = _mpl.pyplot()
    import shutil

    from matplotlib import animation

    path = Path(path)
    suffix = path.suffix.lower()
    strip_frames = frames
    if suffix in (".gif", ".mp4"):
        frames = frames[:: gif_stride([f[0] for f in frames], fps, speed)]
    fps_out, speed_out = frame_rate([f[0] for f in frames], fps, speed)
    fig, ax = plt.subplots(figsize=(4, 5))
    allp = np.concatenate([f[1][1:] for f in frames])
    ax.set_xlim(allp[:, 1].min() - 0.3, allp[:, 1].max() + 0.3)
    ax.set_ylim(-0.05, allp[:, 2].max() + 0.1)
    ax.set_aspect("equal")
    ax.axhline(0.0, color="k", lw=1)
    ax.set_xlabel("y [m] (+ = robot's left)", fontsize=8)
    ax.set_ylabel("z [m]", fontsize=8)
    lines = [ax.plot([], [], "b-", lw=2)[0] for _ in range(1, len(parents))]
    title = ax.set_title("")
    ax.text(0.02, 0.98, speed_text(speed_out), transform=ax.transAxes, ha="left", va="top", fontsize=8,
            color="0.25")

    def draw(i):
        t, xp = frames[i][0], frames[i][1]
        for b in range(1, len(parents)):
            p = parents[b]
            if p == 0:
                lines[b - 1].set_data([], [])
                continue
            lines[b - 1].set_data([xp[p, 1], xp[b, 1]], [xp[p, 2], xp[b, 2]])
        title.set_text(f"t = {t:.2f} s (front view)")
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
            anim.save(str(path), writer=animation.PillowWriter(fps=fps_out))
            plt.close(fig)
            return (f"stick-figure animation {path} ({len(frames)} frames, {speed_text(speed_out)}"
                    f"{'; ' + note if note else ''})")
        except Exception:  # pillow missing: fall through to a strip
            path = path.with_suffix(".png")
            suffix = ".png"
    if suffix == ".mp4":
        anim = animation.FuncAnimation(fig, draw, frames=len(frames), blit=False)
        anim.save(str(path), writer=animation.FFMpegWriter(fps=fps_out))
        plt.close(fig)
        return f"stick-figure animation {path} (MP4, {speed_text(speed_out)})"
    plt.close(fig)
    frames = strip_frames
    idx = strip_frame_indices(frames)
    n = len(idx)
    fig, axs = plt.subplots(1, n, figsize=(2 * n, 3), sharex=True, sharey=True)
    xlim = (allp[:, 1].min() - 0.1, allp[:, 1].max() + 0.1)
    ylim = (-0.05, allp[:, 2].max() + 0.1)
    for a, i in zip(np.atleast_1d(axs), idx):
        t, xp = frames[i][0], frames[i][1]
        for b in range(1, len(parents)):
            p = parents[b]
            if p:
                a.plot([xp[p, 1], xp[b, 1]], [xp[p, 2], xp[b, 2]], "b-")
        a.axhline(0, color="k")
        a.set_xlim(*xlim)
        a.set_ylim(*ylim)
        a.set_aspect("equal")
        a.set_title(f"t = {t:.2f} s", fontsize=8)
        a.tick_params(labelsize=6)
    fig.suptitle("front view; frames at equal steps of body motion, not of time", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return f"stick-figure strip {path} (PNG, {n} frames)"


def save_frames_video(images, path, fps: float = 20) -> None:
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
