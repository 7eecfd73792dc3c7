"""The largest recoverable lean (docs/physical-limit.md): one maximisation of the scale s of
x0 = base + s * direction, warm-started from feasibility solves; whether a state is
recoverable; the lean at rest in both directions next to the linear capture bound."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ...model.params import AcrobotParams
from ..capture import CaptureConstants
from .problem import LimitError, Limits, LimitSettings, LimitSolution, _check_vec, _solve, effective_bounds
from .replay import replay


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
) -> LimitSolution:
    """Largest s such that base + s * direction is physically recoverable.

    One NLP maximising s, warm-started from a feasible solve at ``s_hint`` (default: 0.7 times
    the linear capture estimate along the ray, at most 0.05 when q2 is unlimited; divided by 3 up
    to four times until feasible; those feasibility solves stop after ``feasibility_max_iter``
    IPOPT iterations). With ``try_s_max`` a feasibility solve at s_max comes first, and if it
    succeeds that is the answer (``extra["at_s_max"]``: the ray leaves the region of interest
    before it leaves the recoverable set). ``guess`` (e.g. the solution of a neighbouring ray)
    initialises the first feasibility solve. The solution carries the
    torque history; check it with :func:`replay`. ``success`` is False when no feasible start
    was found (then ``scale`` is 0) or the maximisation did not converge.
    """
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
    s_try = float(s_hint)
    if not (math.isfinite(s_try) and 0 < s_try <= s_max):
        raise LimitError(f"s_hint={s_hint!r} must be in (0, s_max]")
    feas = None
    fsettings = replace(settings, max_iter=min(settings.max_iter, feasibility_max_iter))
    if try_s_max:
        edge = _solve(params, base, s_max * direction, limits, fsettings, False, guess=guess)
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
    best = _solve(params, base, direction, limits, settings, True, s_max, guess=feas)
    best = replace(best, extra={**best.extra, "start_scale": s_try})
    if not best.success or best.scale < s_try:
        # keep the verified feasible start rather than a failed maximisation
        return replace(feas, x0=base + s_try * direction, success=False,
                       extra={**feas.extra, "maximisation_status": best.return_status})
    return best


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

    @property
    def horizon(self) -> float:
        return self.settings.horizon

    def to_json(self) -> dict:
        st = self.settings
        out = {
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
        }
        if self.replays is not None:
            out["replay"] = {key: rp.to_json() for key, rp in self.replays.items()}
        out["settings"] = st.to_dict()
        return out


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
) -> PhysicalLimit:
    """Largest lean at rest in each direction (q1 with q2 = q1_dot = q2_dot = 0) from which the
    robot can be brought to rest upright, next to the linear capture bound |b4| q2_max / Kg1
    (with ``gravity``, default the fitted model; the tangent model's bound too), with the solver
    status and (verify=True) the replay check of each direction. ``progress(message)`` is
    told where the search is (the command line prints it on stderr).
    """
    from ..capture import capture_constants, capture_lean_bound

    limits = limits or Limits()
    settings = settings or LimitSettings()
    out = {}
    for key, sign in (("positive", 1.0), ("negative", -1.0)):
        if progress is not None:
            progress(f"largest lean toward {'+' if sign > 0 else '-'}q1 (NLP solves, ~10-60 s)")
        sol = max_recoverable_scale(params, (sign, 0.0, 0.0, 0.0), limits, settings)
        out[key] = sol
        if progress is not None:
            progress(f"  {key}: {sol.scale:.5f} rad" if sol.success else f"  {key}: no solution")
    from ...model.gravity import linearized_gravity_model

    cb = capture_lean_bound(params, limits.q2_max, gravity)
    cbt = capture_lean_bound(params, limits.q2_max, linearized_gravity_model(params))
    k = capture_constants(params, gravity)
    return PhysicalLimit(
        max_lean_positive=out["positive"].scale if out["positive"].success else None,
        max_lean_negative=-out["negative"].scale if out["negative"].success else None,
        capture_bound=cb, capture_bound_tangent=cbt, capture_constants=k, limits=limits,
        settings=settings, bounds=effective_bounds(limits, settings), solutions=out,
        replays=_replays(params, out, limits, progress) if verify else None,
    )
