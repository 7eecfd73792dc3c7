"""Offscreen rendering of a recorded 3D run with MuJoCo's renderer (needs an OpenGL context:
EGL works headless on many machines; ``render_run`` raises :class:`RenderUnavailable`
otherwise and the caller falls back to the stick-figure animation of
:mod:`atlas_balance.plotting.atlas_plots`). PNG strips and GIFs are written with pillow; an MP4
is encoded by :func:`atlas_balance.plotting.atlas_plots.save_frames_video` (matplotlib and
ffmpeg), imported inside :func:`render_run` only: this module never imports matplotlib.

What a frame shows: the robot lit by a bright headlight (the URDF brings no lights, and
MuJoCo's default headlight leaves it dark), a light sky and floor painted behind it (from a
segmentation pass: the model has no skybox), and in the corner the simulated time and the
playback speed. Videos play in real time by default (frames per second from the recorded
frame times); a PNG strip picks its 8 frames at equal steps of accumulated body motion, not of
time, and stamps each with its time.
"""

from __future__ import annotations

import os

import numpy as np

from ..plotting.atlas_plots import (  # numpy only
    STRIP_FRAMES, frame_rate, gif_stride, motion_spaced_indices, speed_text,
)
from .model import build_model, import_mujoco

#: headlight of the rendered scene (MuJoCo's default: ambient 0.1, diffuse 0.4)
HEADLIGHT = {"ambient": 0.45, "diffuse": 0.75, "specular": 0.15}
SKY_TOP, SKY_HORIZON = (205, 220, 240), (235, 240, 246)  # RGB of the painted background
FLOOR_NEAR, FLOOR_FAR = (176, 170, 160), (214, 210, 202)  # RGB of the painted floor


class RenderUnavailable(RuntimeError):
    pass


def _stamp(img: np.ndarray, lines) -> np.ndarray:
    """``img`` with ``lines`` of text in its top-left corner (pillow), dark on a light box."""
    from PIL import Image, ImageDraw, ImageFont

    h = img.shape[0]
    size = max(12, h // 24)
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # pillow < 10.1: the fixed bitmap font
        font = ImageFont.load_default()
    im = Image.fromarray(img)
    draw = ImageDraw.Draw(im)
    text = "\n".join(lines)
    x0, y0, x1, y1 = draw.multiline_textbbox((8, 6), text, font=font)
    draw.rectangle((x0 - 4, y0 - 3, x1 + 4, y1 + 3), fill=(255, 255, 255))
    draw.multiline_text((8, 6), text, fill=(20, 20, 20), font=font)
    return np.array(im)


def _backdrop(shape, horizon_row: int) -> np.ndarray:
    """A sky gradient above ``horizon_row`` and a floor gradient below, RGB uint8 of ``shape``."""
    h, w = shape[:2]
    rows = np.arange(h, dtype=float)
    out = np.empty((h, w, 3))
    hr = int(np.clip(horizon_row, 1, h - 1))
    a = (rows[:hr] / hr)[:, None]
    out[:hr] = (np.array(SKY_TOP) * (1 - a) + np.array(SKY_HORIZON) * a)[:, None, :]
    b = ((rows[hr:] - hr) / max(1, h - hr))[:, None]
    out[hr:] = (np.array(FLOOR_FAR) * (1 - b) + np.array(FLOOR_NEAR) * b)[:, None, :]
    return out.astype(np.uint8)


def render_run(ab, qpos_frames, path, width: int = 640, height: int = 480, fps: float | None = None,
               speed: float = 1.0) -> str:
    """Render ``qpos_frames`` [(t, qpos)] of ``ab``'s robot, front view, to a GIF (pillow), an
    MP4 (ffmpeg) or a PNG strip of STRIP_FRAMES frames chosen where the robot moves
    (:func:`motion_spaced_indices` of the body positions). Videos play at ``speed`` x real time
    unless ``fps`` is given (:func:`frame_rate`); each frame shows its time and the speed.
    Returns a sentence saying what was written."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    mujoco = import_mujoco()
    am = ab.am
    try:
        vis = build_model(None, am.stance, am.posture, 0.0, float(am.model.opt.timestep),
                          robot=am.robot, keep_visual=True)
        m = vis.model
        if m.nq != am.model.nq:
            raise RenderUnavailable("render model differs from the simulated one")
        for k, v in HEADLIGHT.items():
            getattr(m.vis.headlight, k)[:] = v
        m.vis.headlight.active = 1
        d = mujoco.MjData(m)
        renderer = mujoco.Renderer(m, height, width)
    except RenderUnavailable:
        raise
    except Exception as exc:  # no GL context, no EGL/OSMesa library...
        raise RenderUnavailable(f"MuJoCo rendering unavailable: {str(exc).splitlines()[0]}") from None
    floor = vis.ids.get("floor_geom", -1)
    cam = mujoco.MjvCamera()
    cam.azimuth, cam.elevation, cam.distance = 180.0, -5.0, 3.6  # from the front, looking back
    from pathlib import Path

    path = Path(path)
    if path.suffix.lower() != ".png":  # a video: frames no closer than a player honours
        qpos_frames = list(qpos_frames)[:: gif_stride([t for t, _ in qpos_frames], fps, speed)]
    times = [float(t) for t, _ in qpos_frames]
    fps_out, speed_out = frame_rate(times, fps, speed)
    images, bodies = [], []
    backdrop = None
    for t, qpos in qpos_frames:
        d.qpos[:] = qpos
        mujoco.mj_forward(m, d)
        bodies.append(d.xpos[1:].copy())
        cam.lookat[:] = (0.0, 0.0, 0.9)
        renderer.update_scene(d, cam)
        img = renderer.render().copy()
        renderer.enable_segmentation_rendering()
        renderer.update_scene(d, cam)
        seg = renderer.render()[..., 0].copy()
        renderer.disable_segmentation_rendering()
        if backdrop is None:
            floor_rows = np.flatnonzero(np.any(seg == floor, axis=1))
            horizon = int(floor_rows.min()) if floor_rows.size else height // 2
            backdrop = _backdrop(img.shape, horizon)
        paint = (seg < 0) | (seg == floor)
        img[paint] = backdrop[paint]
        images.append(img)
    renderer.close()
    if path.suffix.lower() == ".png":
        idx = motion_spaced_indices(bodies, STRIP_FRAMES)
        tiles = [_stamp(images[i], [f"t = {times[i]:.2f} s"]) for i in idx]
        for tile in tiles[1:]:
            tile[:, :2] = 60  # a dark seam between frames
        strip = np.concatenate(tiles, axis=1)
        from PIL import Image

        Image.fromarray(strip).save(path, format="PNG")
        return (f"MuJoCo-rendered strip {path} (PNG, {len(idx)} frames at equal steps of body motion, "
                f"times on each)")
    stamped = [_stamp(im, [f"t = {t:.2f} s", speed_text(speed_out)]) for im, t in zip(images, times)]
    if path.suffix.lower() == ".mp4":
        import shutil

        if shutil.which("ffmpeg") is None:
            raise RenderUnavailable("ffmpeg not found for MP4")
        from ..plotting.atlas_plots import save_frames_video  # matplotlib lives in plotting/

        save_frames_video(stamped, path, fps_out)
        return f"MuJoCo-rendered video {path} (MP4, {len(images)} frames, {speed_text(speed_out)})"
    from PIL import Image

    frames = [Image.fromarray(im) for im in stamped]
    frames[0].save(path, format="GIF", save_all=True, append_images=frames[1:],
                   duration=int(round(1000 / fps_out)), loop=0)
    return (f"MuJoCo-rendered animation {path} (GIF, {len(images)} frames, front view, "
            f"{speed_text(speed_out)})")
