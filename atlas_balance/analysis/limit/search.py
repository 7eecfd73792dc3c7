"""The largest recoverable lean (docs/physical-limit.md): one maximisation of the scale s of
x0 = base + s * direction, warm-started from feasibility solves; whether a state is
recoverable; the lean at rest in both directions next to the linear capture bound."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ... import rules
from ...model.params import AcrobotParams
from ..capture import CaptureConstants
from .problem import LimitError, Limits, LimitSettings, LimitSolution, _check_vec, _solve, effective_bounds, prepare_nlp
from .replay import replay


def is_mirror_symmetric(params: AcrobotParams, n_states: int = 64, seed: int = 0, rtol: float = 1e-12) -> bool:
    """Whether the NLP's dynamics are odd, f(-x, -tau) = -f(x, tau), checked (not assumed) on
    ``n_states`` random states and torques with the NLP's own model (:func:`casadi_dynamics`).
    The bounds are symmetric by construction (every limit and cap is a magnitude), so then a
    solution from x0 mirrored (x -> -x, tau -> -tau) is a solution from -x0 with the same
    scale and objective. The acrobot model here has no posture offset in its gravity terms, so
    every model it can hold passes; the check is what makes mirroring safe if that changes."""
    from .problem import casadi_dynamics

    f = casadi_dynamics(params)
    rng = np.random.default_rng(seed)
    xs = rng.uniform([-1.2, -2.5, -5.0, -20.0], [1.2, 2.5, 5.0, 20.0], size=(n_states, 4))
    taus = rng.uniform(-1.0, 1.0, n_states) * 10.0 * (abs(params.constants[3]) + abs(params.constants[4]))
    for x, tau in zip(xs, taus):
        a = np.asarray(f(x, tau)).ravel()
        b = -np.asarray(f(-x, -tau)).ravel()
        if not np.allclose(a, b, rtol=rtol, atol=rtol * (1.0 + np.max(np.abs(a)))):
            return False
    return True


def mirror(solution: LimitSolution) -> LimitSolution:
    """The mirror image x -> -x, tau -> -tau of a solution (same scale; the direction it
    answers is the opposite one). ``extra["mirrored"]`` says it was not solved; valid only
    when :func:`is_mirror_symmetric` holds, and checked like any other by :func:`replay`."""
    steps = None if solution.x_steps is None else -np.asarray(solution.x_steps)
    return replace(solution, x0=-np.asarray(solution.x0), x=-np.asarray(solution.x), tau=-np.asarray(solution.tau),
                   x_steps=steps, extra={**solution.extra, "mirrored": True})


def _default_s_max(base, direction, limits):
    """Largest s keeping |q1(0)| below the fall bound and inside a generous box."""
    s_max = 1e3
    caps = (limits.q1_max * 0.999, math.inf, math.inf, math.inf)
    for i in range(4):
        if direction[i] != 0 and math.isfinite(caps[i]):
            for sign in (1, -1):
                r = (sign * caps[i] - base[i]) / direction[i]
                if r > 0:
                    s_max = min(s_max, r)
    return s_max


def _capture_hint(params, base, direction, limits) -> float:
    """0.7 x the scale at which base + s direction leaves the linear capture band (0.05 when
    that is unbounded or degenerate)."""
    from ..capture import capture_constants, unstable_mode

    if not math.isfinite(limits.q2_max):
        return 0.05
    k = capture_constants(params)
    zmax = abs(k.b4) * limits.q2_max / k.omega ** 2
    zb = float(unstable_mode(params, base))
    zd = float(unstable_mode(params, direction))
    if abs(zd) < 1e-12 or abs(zb) >= zmax:
        return 0.05
    return 0.7 * (zmax - abs(zb)) / abs(zd)


def max_recoverable_scale(
    params: AcrobotParams,
    direction,
    limits: Limits | None = None,
    settings: LimitSettings | None = None,
    base=(0.0, 0.0, 0.0, 0.0),
    s_max: float | None = None,
    s_hint: float | None = None,
    feasibility_max_iter: int = 300,
    try_s_max: bool = False,
    guess: LimitSolution | None = None,
    coarse: bool = True,
    progress=None,
) -> LimitSolution:
    """Largest s such that base + s * direction is physically recoverable: one NLP maximising s,
    warm-started from a feasible solve at ``s_hint`` (default 0.7 x the linear capture estimate
    along the ray, at most 0.05 with q2 free; divided by 3 up to four times until feasible, each
    try at most ``feasibility_max_iter`` IPOPT iterations). ``try_s_max`` first tries s_max itself
    (``extra["at_s_max"]``: the ray leaves the region of interest first); ``guess`` (e.g. a
    neighbouring ray's solution) starts the first solve. With a graded grid and ``coarse`` the
    search runs on the coarse grid and its optimum, regridded, starts one maximisation on the
    graded one. ``success`` is False (``scale`` 0) without a feasible start or convergence;
    :func:`replay` checks the torque history. ``progress(message)`` hears each stage."""
    limits = limits or Limits()
    settings = settings or LimitSettings()
    base = _check_vec("base state", base)
    direction = _check_vec("direction", direction)
    if not np.any(direction != 0):
        raise LimitError("direction must not be zero")
    if s_max is None:
        s_max = _default_s_max(base, direction, limits)
    if not (math.isfinite(s_max) and s_max > 0):
        raise LimitError(f"s_max={s_max!r} must be a finite number > 0")
    if s_hint is None:
        s_hint = min(_capture_hint(params, base, direction, limits), 0.5 * s_max)
    if progress is not None:
        prepare_nlp(settings, progress)
    if coarse and settings.fine_time > 0:
        return _coarse_to_fine(params, direction, limits, settings, base, s_max, s_hint, feasibility_max_iter,
                               try_s_max, guess, progress)
    s_try = float(s_hint)
    if not (math.isfinite(s_try) and 0 < s_try <= s_max):
        raise LimitError(f"s_hint={s_hint!r} must be in (0, s_max]")
    feas = None
    fsettings = replace(settings, max_iter=min(settings.max_iter, feasibility_max_iter))
    if try_s_max:
        edge = _solve(params, base, s_max * direction, limits,
                      replace(fsettings, max_iter=min(fsettings.max_iter, EDGE_MAX_ITER)), False, guess=guess)
        if edge.success:
            return replace(edge, scale=s_max, x0=base + s_max * direction,
                           extra={**edge.extra, "at_s_max": True})
    for attempt in range(5):
        cand = _solve(params, base, s_try * direction, limits, fsettings, False,
                      guess=guess if attempt == 0 else None)
        if cand.success:
            feas = cand
            break
        s_try /= 3.0
    if feas is None:
        return replace(cand, scale=0.0, success=False, return_status="no feasible start: " + cand.return_status)
    feas = replace(feas, scale=s_try)
    best = _solve(params, base, direction, limits, settings, True, s_max, guess=feas,
                  warm=_warm_from_feasible(limits))
    best = replace(best, extra={**best.extra, "start_scale": s_try})
    if not best.success or best.scale < s_try:
        # the maximisation ended below its own feasible start (a worse local optimum) or failed:
        # bisect on feasibility instead, from that start (each solve is a recoverability proof)
        found = _feasibility_bisection(params, base, direction, limits, fsettings, s_try, feas, s_max)
        if found is None:
            return replace(feas, x0=base + s_try * direction, success=False,
                           extra={**feas.extra, "maximisation_status": best.return_status})
        s_found, sol = found
        return replace(sol, scale=s_found, x0=base + s_found * direction, success=True,
                       extra={**sol.extra, "maximisation_status": best.return_status, "start_scale": s_try,
                              "found_by": "feasibility bisection"})
    return best


#: the feasibility bisection's steps (resolution 2^-BISECTION_STEPS of the bracket), how far it
#: first grows the bracket (factors of GROWTH until a scale is not recoverable), and the IPOPT
#: iterations of each of its solves (the recoverable ones converged in 4-15 on the Atlas
#: acrobot with |q2| <= 0.3 rad; a solve that needs more is taken as not recoverable)
BISECTION_STEPS = 12
GROWTH, GROWTH_STEPS = 1.5, 8
BISECTION_MAX_ITER = 60


def _feasibility_bisection(params, base, direction, limits, fsettings, s_lo, feas, s_max):
    """(largest recoverable scale found, its solution) by feasibility solves alone: the bracket
    grown from the feasible s_lo by GROWTH until a scale is not found recoverable (or s_max),
    then bisected BISECTION_STEPS times, each solve warm from the last feasible one. None when
    the bracket cannot be closed (every scale up to s_max recoverable: the maximisation's job)."""
    fsettings = replace(fsettings, max_iter=min(fsettings.max_iter, BISECTION_MAX_ITER))
    lo, sol = s_lo, feas
    hi = None
    s = lo
    for _ in range(GROWTH_STEPS):
        s = min(s * GROWTH, s_max)
        cand = _solve(params, base, s * direction, limits, fsettings, False, guess=sol)
        if not cand.success:
            hi = s
            break
        lo, sol = s, cand
        if s >= s_max:
            return lo, sol
    if hi is None:
        return None
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        cand = _solve(params, base, mid * direction, limits, fsettings, False, guess=sol)
        if cand.success:
            lo, sol = mid, cand
        else:
            hi = mid
    return lo, sol


# The try at s_max (a ray that may leave the region of interest still recoverable) stops after
# this many IPOPT iterations: the edges that are recoverable converged in 5-31 iterations on the
# standard slice without limits, the others ran to the 150 of a ray's feasibility solve (about
# 20 s each) and then the search found them anyway
EDGE_MAX_ITER = 40

# IPOPT's warm-start options (problem.WARM_START) for the maximisations that start from a
# feasible point: the graded one from the coarse optimum (58 iterations instead of 162 on the
# note's example, the same limit to 0.1 %), and the one from the feasibility solve (half the
# coarse stage's CPU time) when that start is informed: with the waist limited the start is 0.7 x
# the linear capture estimate, near the optimum. Without a waist limit the start is a blind
# 0.05 and the warm start's small barrier parameter holds the iterates near the bounds far from
# the optimum (on the free standard slice's q1_dot ray: 880 iterations with it, 209 without)
WARM_FINE = True
WARM_FROM_FEASIBLE = True


def _warm_from_feasible(limits: Limits) -> bool:
    return WARM_FROM_FEASIBLE and math.isfinite(limits.q2_max)


def _coarse_to_fine(params, direction, limits, settings, base, s_max, s_hint, feasibility_max_iter, try_s_max,
                    guess, progress):
    """The search of :func:`max_recoverable_scale` on the coarse grid, then one
    maximisation on the graded grid from its regridded optimum; the whole search on the
    graded grid if that fails."""
    import time

    t0 = time.perf_counter()
    c = max_recoverable_scale(params, direction, limits, settings.coarse, base, s_max, s_hint, feasibility_max_iter,
                              try_s_max, guess, coarse=False)
    if progress is not None:
        progress(f"  coarse grid ({settings.n_intervals} x {settings.interval * 1e3:g} ms): "
                 f"{c.scale:.5f} ({time.perf_counter() - t0:.1f} s)" if c.success else "  coarse grid: no solution")
    info = {"coarse_scale": c.scale if c.success else None, "coarse_status": c.return_status}
    if c.success:
        if c.extra.get("at_s_max"):
            edge = _solve(params, base, s_max * direction, limits,
                          replace(settings, max_iter=min(settings.max_iter, feasibility_max_iter)), False, guess=c)
            if edge.success:
                return replace(edge, scale=s_max, x0=base + s_max * direction,
                               extra={**edge.extra, **info, "at_s_max": True})
        else:
            t1 = time.perf_counter()
            best = _solve(params, base, direction, limits, settings, True, s_max, guess=c, warm=WARM_FINE)
            if progress is not None:
                progress(f"  graded grid ({settings.n_total} intervals, {settings.fine * 1e3:g} ms for the first "
                         f"{settings.fine_time:g} s): {best.scale:.5f}, {best.return_status} "
                         f"({best.iterations} it, {time.perf_counter() - t1:.1f} s)")
            if best.success and best.scale >= c.scale * (1 - 1e-9):
                return replace(best, extra={**best.extra, **info, "start_scale": c.scale})
    if progress is not None:
        progress("  coarse-to-fine did not finish; the whole search on the graded grid")
    sol = max_recoverable_scale(params, direction, limits, settings, base, s_max, s_hint, feasibility_max_iter,
                                try_s_max, c if c.success else guess, coarse=False)
    return replace(sol, extra={**sol.extra, **info})


@dataclass(frozen=True)
class Recoverability:
    """Answer of :func:`recoverable`: recoverable; solution, the feasibility solve (None when
    x0 is beyond the fall bound); margin, s_max - 1 (None unless asked for and found)."""

    recoverable: bool
    solution: LimitSolution | None
    margin: float | None = None

    def to_json(self) -> dict:
        return {"recoverable": self.recoverable, "margin": self.margin,
                "solver": None if self.solution is None else self.solution.to_json()}


def recoverable(
    params: AcrobotParams,
    x0,
    limits: Limits | None = None,
    settings: LimitSettings | None = None,
    margin: bool = False,
) -> Recoverability:
    """Is x0 physically recoverable? With margin=True, ``margin`` is s_max - 1, where s_max is
    the largest scale of x0 that is recoverable (> 0 inside the physical region, < 0 outside)."""
    limits = limits or Limits()
    settings = settings or LimitSettings()
    x0 = _check_vec("initial state", x0)
    if abs(x0[0]) >= limits.q1_max:
        return Recoverability(False, None)
    sol = _solve(params, np.zeros(4), x0, limits, settings, False)
    m = None
    if margin and np.any(x0 != 0):
        best = max_recoverable_scale(params, x0, limits, settings)
        m = (best.scale - 1.0) if best.success else None
    return Recoverability(bool(sol.success), sol, m)


@dataclass(frozen=True, eq=False)
class PhysicalLimit:
    """Answer of :func:`physical_limit`.

    max_lean_positive, max_lean_negative (<= 0) [rad] (None where the search failed);
    capture_bound (fitted gravity model, as the controllers use), capture_bound_tangent
    (tangent model at upright) [rad], capture_constants; limits, settings and the imposed bounds
    (caps included); solutions {"positive", "negative"}: the :class:`LimitSolution` with its
    torque history; replays: the :class:`ReplayResult` of each (None without verify).
    :meth:`to_json` is the report of ``atlas-balance limit --json`` (no trajectories).
    """

    max_lean_positive: float | None
    max_lean_negative: float | None
    capture_bound: float
    capture_bound_tangent: float
    capture_constants: CaptureConstants
    limits: Limits
    settings: LimitSettings
    bounds: dict
    solutions: dict
    replays: dict | None = None
    mirrored: bool = False

    @property
    def horizon(self) -> float:
        return self.settings.horizon

    @property
    def status(self) -> str:
        """"found", or why a direction has no lean: "no solution toward +q1 (its solver's status)"."""
        missing = [f"no solution toward {'+' if key == 'positive' else '-'}q1 ({self.solutions[key].return_status})"
                   for key, v in (("positive", self.max_lean_positive), ("negative", self.max_lean_negative))
                   if v is None]
        return "; ".join(missing) if missing else "found"

    def to_json(self) -> dict:
        st = self.settings
        out = {
            "status": self.status,
            "max_lean_positive": self.max_lean_positive,
            "max_lean_negative": self.max_lean_negative,
            "capture_bound": self.capture_bound,
            "capture_bound_tangent": self.capture_bound_tangent,
            "capture_constants": self.capture_constants.to_json(),
            "limits": self.limits.to_dict(),
            "bounds": self.bounds,
            "horizon": st.horizon,
            "n_intervals": st.n_intervals,
            "interval": st.interval,
            "substeps": st.substeps,
            "terminal_tol": st.terminal_tol,
            "ipopt_tol": st.ipopt_tol,
            "solver": {key: sol.to_json() for key, sol in self.solutions.items()},
            "negative_mirrored": self.mirrored,
        }
        if self.replays is not None:
            out["replay"] = {key: rp.to_json() for key, rp in self.replays.items()}
        out["settings"] = st.to_dict()
        return out


def _lean_search(args):
    """The largest lean at rest in one direction (a picklable call for :func:`.tasks.run_tasks`)."""
    params, sign, limits, settings, progress = args
    return max_recoverable_scale(params, (sign, 0.0, 0.0, 0.0), limits, settings, progress=progress)


def _replays(params, solutions, limits, progress):
    if progress is not None:
        progress("replaying the optimal torques in the package's simulator")
    return {key: replay(params, solutions[key], limits) for key in solutions}


def physical_limit(
    params: AcrobotParams,
    limits: Limits | None = None,
    settings: LimitSettings | None = None,
    gravity=None,
    verify: bool = True,
    progress=None,
    symmetry: bool = True,
    workers: int = 1,
) -> PhysicalLimit:
    """Largest lean at rest in each direction from which the robot can be brought to rest upright,
    beside the linear capture bound |b4| q2_max / Kg1 (``gravity``: default the fitted model; the
    tangent model's too), with the solver status and (``verify``) each direction's replay. With
    ``symmetry`` and a model :func:`is_mirror_symmetric` finds odd, the negative direction is the
    mirror image of the positive solution (``extra["mirrored"]``), replayed like a solved one;
    else the two searches run on ``workers`` local processes. ``progress(message)`` hears where
    the search is."""
    from .tasks import run_tasks
    from ..capture import capture_constants, capture_lean_bound

    limits = limits or Limits()
    settings = settings or LimitSettings()
    workers = rules.WORKERS(workers, "workers", LimitError)
    mirrored = bool(symmetry) and is_mirror_symmetric(params)
    keys = ("positive",) if mirrored else ("positive", "negative")
    prepare_nlp(settings, progress)
    if progress is not None:
        progress(f"largest lean toward {' and '.join({'positive': '+q1', 'negative': '-q1'}[k] for k in keys)} "
                 f"(NLP solves{', in worker processes' if workers > 1 else ''})")
    calls = [(_lean_search, (params, 1.0 if key == "positive" else -1.0, limits, settings,
                             progress if workers <= 1 else None)) for key in keys]
    out = dict(zip(keys, run_tasks(calls, workers)))
    for key in keys:
        if progress is not None:
            sol = out[key]
            progress(f"  {key}: {sol.scale:.5f} rad" if sol.success else f"  {key}: no solution")
    if mirrored:
        out["negative"] = mirror(out["positive"])
        if progress is not None:
            progress("  negative: the mirror image of the positive solution (the model is symmetric under "
                     "q -> -q, checked)")
    from ...model.gravity import linearized_gravity_model

    cb = capture_lean_bound(params, limits.q2_max, gravity)
    cbt = capture_lean_bound(params, limits.q2_max, linearized_gravity_model(params))
    k = capture_constants(params, gravity)
    return PhysicalLimit(
        max_lean_positive=out["positive"].scale if out["positive"].success else None,
        max_lean_negative=-out["negative"].scale if out["negative"].success else None,
        capture_bound=cb, capture_bound_tangent=cbt, capture_constants=k, limits=limits,
        settings=settings, bounds=effective_bounds(limits, settings, params), solutions=out,
        replays=_replays(params, out, limits, progress) if verify else None, mirrored=mirrored,
    )
