"""Offscreen rendering of a recorded 3D run with MuJoCo's renderer (needs an OpenGL context:
EGL works headless on many machines; ``render_run`` raises :class:`RenderUnavailable`
otherwise and the caller falls back to the stick-figure animation of
:mod:`atlas_balance.plotting.atlas_plots`). PNG strips and GIFs are written with pillow; an MP4
is encoded by :func:`atlas_balance.plotting.atlas_plots.save_frames_video` (matplotlib and
ffmpeg), imported inside :func:`render_run` only: this module never imports matplotlib."""

from __future__ import annotations

import os

import numpy as np

from .model import build_model, import_mujoco


class RenderUnavailable(RuntimeError):
    pass


def render_run(ab, qpos_frames, path, width: int = 320, height: int = 400, fps: int = 20) -> str:
    """Render ``qpos_frames`` [(t, qpos)] of ``ab``'s robot, front view, to a GIF (pillow) or
    MP4 (ffmpeg). Returns a sentence saying what was written."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    mujoco = import_mujoco()
    am = ab.am
    try:
        vis = build_model(None, am.stance, am.posture, 0.0, float(am.model.opt.timestep),
                          robot=am.robot, keep_visual=True)
        m = vis.model
        if m.nq != am.model.nq:
            raise RenderUnavailable("render model differs from the simulated one")
        d = mujoco.MjData(m)
        renderer = mujoco.Renderer(m, height, width)
    except RenderUnavailable:
        raise
    except Exception as exc:  # no GL context, no EGL/OSMesa library...
        raise RenderUnavailable(f"MuJoCo rendering unavailable: {str(exc).splitlines()[0]}") from None
    cam = mujoco.MjvCamera()
    cam.azimuth, cam.elevation, cam.distance = 180.0, -5.0, 3.6  # from the front, looking back
    images = []
    for t, qpos in qpos_frames:
        d.qpos[:] = qpos
        mujoco.mj_forward(m, d)
        cam.lookat[:] = (0.0, 0.0, 0.9)
        renderer.update_scene(d, cam)
        images.append(renderer.render().copy())
    renderer.close()
    from pathlib import Path

    path = Path(path)
    if path.suffix.lower() == ".png":
        strip = np.concatenate(images[:: max(1, len(images) // 8)][:8], axis=1)
        from PIL import Image

        Image.fromarray(strip).save(path, format="PNG")
        return f"MuJoCo-rendered strip {path} (PNG)"
    if path.suffix.lower() == ".mp4":
        import shutil

        if shutil.which("ffmpeg") is None:
            raise RenderUnavailable("ffmpeg not found for MP4")
        from ..plotting.atlas_plots import save_frames_video  # matplotlib lives in plotting/

        save_frames_video(images, path, fps)
        return f"MuJoCo-rendered video {path} (MP4, {len(images)} frames)"
    from PIL import Image

    frames = [Image.fromarray(im) for im in images]
    frames[0].save(path, format="GIF", save_all=True, append_images=frames[1:],
                   duration=int(1000 / fps), loop=0)
    return f"MuJoCo-rendered animation {path} (GIF, {len(images)} frames, front view)"
