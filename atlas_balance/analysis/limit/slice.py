"""The boundary of the physically recoverable set on a 2-D slice of the state space, along
rays from the slice's origin, and the star polygon through it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ... import rules
from ...model.params import AcrobotParams
from .problem import LimitError, Limits, LimitSettings, prepare_nlp
from .search import _capture_hint, _default_s_max, max_recoverable_scale
from .tasks import run_tasks

STATE_NAMES = ("q1", "q2", "q1d", "q2d")


def _slice_index(axis: str) -> int:
    if axis not in STATE_NAMES:
        raise LimitError(f"slice axis {axis!r} is not one of {', '.join(STATE_NAMES)}")
    return STATE_NAMES.index(axis)


@dataclass(frozen=True, eq=False)
class SliceBoundary:
    """Answer of :func:`limit_boundary_on_slice`, one entry per ray sorted by angle.

    axes: the two slice axes; fixed: the fixed state variables; angles [rad] in the scaled
    slice; scales (sa, sb); radius: s of each ray (nan where the solve failed); points (m, 2):
    the boundary points in slice units (nan where failed); success; clipped: the ray reached
    the box edge still recoverable; mirrored: the ray is the mirror image of the opposite one
    (None: not recorded)."""

    axes: tuple
    fixed: dict
    angles: np.ndarray
    scales: tuple
    radius: np.ndarray
    points: np.ndarray
    success: np.ndarray
    clipped: np.ndarray
    mirrored: np.ndarray | None = None

    def to_json(self) -> dict:
        return {"axes": list(self.axes), "fixed": dict(self.fixed), "angles": self.angles.tolist(),
                "scales": list(self.scales), "radius": self.radius.tolist(), "points": self.points.tolist(),
                "success": self.success.tolist(), "clipped": self.clipped.tolist(),
                "mirrored": None if self.mirrored is None else self.mirrored.tolist()}


@dataclass(frozen=True)
class _Ray:
    """One boundary ray: angle theta, success, radius s, clipped, point (a, b) in slice units,
    mirrored (the mirror image of the ray at theta - pi, not solved)."""

    theta: float
    success: bool
    radius: float
    clipped: bool
    point: tuple
    mirrored: bool = False


@dataclass(frozen=True)
class RayTask:
    """One boundary ray as a picklable task (:func:`solve_ray`; the rays are independent NLPs,
    so they may run in worker processes): the ray's angle, direction and base state, its s_max
    and starting scale, whether to try s_max first, and the problem (params, limits, settings)."""

    theta: float
    direction: tuple
    base: tuple
    s_max: float
    s_hint: float
    edge_first: bool
    params: AcrobotParams
    limits: Limits
    settings: LimitSettings


def solve_ray(task: RayTask):
    """(theta, LimitSolution) of one ray: :func:`.search.max_recoverable_scale` along it."""
    sol = max_recoverable_scale(task.params, np.array(task.direction), task.limits, task.settings,
                                base=np.array(task.base), s_max=task.s_max, s_hint=task.s_hint,
                                try_s_max=task.edge_first, feasibility_max_iter=150)
    return task.theta, sol


def limit_boundary_on_slice(
    params: AcrobotParams,
    axes=("q1", "q1d"),
    fixed: dict | None = None,
    limits: Limits | None = None,
    n_rays: int = 16,
    settings: LimitSettings | None = None,
    scales=None,
    box=None,
    progress=None,
    refine: int = 0,
    refine_ratio: float = 1.6,
    workers: int = 1,
    symmetry: bool = True,
    refine_batch: int = 2,
    message=None,
) -> SliceBoundary:
    """Boundary of the physically recoverable set on a 2-D slice, along ``n_rays`` rays from the
    slice's origin (the fixed state, zeros on ``axes``): ray j at theta_j = 2 pi j / n_rays in the
    slice scaled by ``scales`` (default 0.1 rad for angles, 0.5 rad/s for rates), clipped to ``box``
    (a ray still recoverable at the edge ends there, flagged ``clipped``). ``refine`` adds up to
    that many rays, ``refine_batch`` a round, halving the angle where neighbouring radii differ
    most (ratio > ``refine_ratio``): the polygon's chords would cut thin regions. With ``symmetry``,
    an upright origin, a symmetric box, even n_rays and a mirror-symmetric model, half the rays are
    solved. Every ray is an independent NLP, so ``workers`` never changes the answer.
    ``progress(done, total)`` counts solved rays; ``message(text)`` hears the rest."""
    from .search import is_mirror_symmetric

    limits = limits or Limits()
    settings = settings or LimitSettings()
    if len(axes) != 2 or axes[0] == axes[1]:
        raise LimitError(f"axes={axes!r} must name two different state variables")
    ia, ib = _slice_index(axes[0]), _slice_index(axes[1])
    if not (isinstance(n_rays, (int, np.integer)) and n_rays >= 3):
        raise LimitError(f"n_rays={n_rays!r} must be a whole number >= 3")
    rules.WORKERS(workers, "workers", LimitError)
    if not (isinstance(refine_batch, (int, np.integer)) and refine_batch >= 1):
        raise LimitError(f"refine_batch={refine_batch!r} must be a whole number >= 1")
    fixed = dict(fixed or {})
    base = np.zeros(4)
    for k, v in fixed.items():
        i = _slice_index(k)
        if i in (ia, ib):
            raise LimitError(f"fixed value {k!r} is a slice axis")
        base[i] = float(v)
    if scales is None:
        scales = tuple(0.1 if STATE_NAMES[i] in ("q1", "q2") else 0.5 for i in (ia, ib))
    if box is not None:
        box = tuple((float(lo), float(hi)) for lo, hi in box)
        if len(box) != 2 or any(not (lo < 0 < hi) for lo, hi in box):
            raise LimitError(f"box={box!r} must be two (low, high) ranges around 0")
    mirrored = (bool(symmetry) and n_rays % 2 == 0 and not np.any(base != 0)
                and (box is None or all(lo == -hi for lo, hi in box)) and is_mirror_symmetric(params))
    prepare_nlp(settings, message)
    total = (n_rays + refine) // 2 if mirrored else n_rays + refine
    state = {"done": 0}

    def tick():
        state["done"] += 1
        if progress is not None:
            progress(state["done"], total)

    def task(th):
        d = np.zeros(4)
        d[ia] = scales[0] * math.cos(th)
        d[ib] = scales[1] * math.sin(th)
        d[np.abs(d) < 1e-15] = 0.0
        s_max = _default_s_max(base, d, limits)
        if box is not None:
            for i, (lo, hi) in zip((ia, ib), box):
                if d[i] > 0:
                    s_max = min(s_max, hi / d[i])
                elif d[i] < 0:
                    s_max = min(s_max, lo / d[i])
        hint = min(_capture_hint(params, base, d, limits), s_max)
        edge_first = (not math.isfinite(limits.q2_max)) or hint >= 0.7 * s_max
        return RayTask(float(th), tuple(d), tuple(base), float(s_max), float(min(hint, 0.5 * s_max)), bool(edge_first),
                       params, limits, settings)

    def as_ray(task_, sol, theta=None, mirror_image=False):
        th = task_.theta if theta is None else theta
        if not sol.success:
            return _Ray(th, False, math.nan, False, (math.nan, math.nan), mirror_image)
        d = np.array(task_.direction) * (-1.0 if mirror_image else 1.0)
        clip = bool(sol.extra.get("at_s_max")) or sol.scale >= task_.s_max * (1 - 1e-6)
        return _Ray(th, True, sol.scale, clip, (base[ia] + sol.scale * d[ia], base[ib] + sol.scale * d[ib]),
                    mirror_image)

    def solve(thetas):
        tasks = [task(th) for th in thetas]
        sols = run_tasks([(solve_ray, t) for t in tasks], workers, tick)
        rays = []
        for t, (_, sol) in zip(tasks, sols):
            rays.append(as_ray(t, sol))
            if mirrored:
                rays.append(as_ray(t, sol, (t.theta + math.pi) % (2 * math.pi), True))
        return rays

    thetas = 2 * np.pi * np.arange(n_rays) / n_rays
    rays = solve(thetas[: n_rays // 2] if mirrored else thetas)
    rays.sort(key=lambda r: r.theta)
    added = 0
    while added < refine:
        # split the widest radius contrasts between neighbouring rays (the chord of the star
        # polygon cuts the region there); failed rays count as radius 0
        want = min(refine_batch, refine - added)
        if mirrored:
            want = max(want // 2, 1)
        gaps = []
        for j in range(len(rays)):
            r1, r2 = rays[j], rays[(j + 1) % len(rays)]
            gap = (r2.theta - r1.theta) % (2 * np.pi)
            if gap < 2 * np.pi / (8 * n_rays):
                continue
            a1 = r1.radius if r1.success else 0.0
            a2 = r2.radius if r2.success else 0.0
            ratio = max(a1, a2) / max(min(a1, a2), 1e-12)
            if ratio > refine_ratio:
                gaps.append((-ratio, j, (r1.theta + 0.5 * gap) % (2 * np.pi)))
        gaps.sort()
        new = []
        for _, _, th in gaps:
            if mirrored:
                th = th % math.pi if th % math.pi < math.pi - 1e-12 else 0.0  # the representative in [0, pi)
            if all(abs((th - o + math.pi) % (2 * math.pi) - math.pi) > 1e-9 for o in new):
                new.append(th)
            if len(new) == want:
                break
        if not new:
            break
        rays.extend(solve(new))
        rays.sort(key=lambda r: r.theta)
        added += 2 * len(new) if mirrored else len(new)
    return SliceBoundary(
        axes=tuple(axes), fixed=fixed, angles=np.array([r.theta for r in rays]), scales=tuple(scales),
        radius=np.array([r.radius for r in rays], dtype=float),
        points=np.array([r.point for r in rays], dtype=float),
        success=np.array([r.success for r in rays], dtype=bool),
        clipped=np.array([r.clipped for r in rays], dtype=bool),
        mirrored=np.array([r.mirrored for r in rays], dtype=bool),
    )


def inside_boundary(boundary: SliceBoundary, a, b) -> np.ndarray:
    """Whether slice points (a, b) lie inside the star polygon through the boundary points of
    :func:`limit_boundary_on_slice` (straight edges between neighbouring rays; a failed ray
    counts as a vertex at the slice origin)."""
    ia, ib = (_slice_index(x) for x in boundary.axes)
    base = np.zeros(4)
    for k, v in boundary.fixed.items():
        base[_slice_index(k)] = v
    pts = np.array(boundary.points, dtype=float)
    bad = ~np.all(np.isfinite(pts), axis=1)
    pts[bad] = (base[ia], base[ib])
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    shape = np.broadcast_shapes(a.shape, b.shape)
    x = np.broadcast_to(a, shape).ravel()
    y = np.broadcast_to(b, shape).ravel()
    inside = np.zeros(x.shape, dtype=bool)
    n = len(pts)
    for i in range(n):  # even-odd ray casting
        x1, y1 = pts[i]
        x2, y2 = pts[(i + 1) % n]
        cond = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= cond & (x < xc)
    return inside.reshape(shape)
