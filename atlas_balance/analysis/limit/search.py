"""The largest recoverable lean (docs/physical-limit.md): one maximisation of the scale s of
x0 = base + s * direction, warm-started from feasibility solves; whether a state is
recoverable; the lean at rest in both directions next to the linear capture bound."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ...model.params import AcrobotParams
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
    zmax = abs(k["b4"]) * limits.q2_max / k["omega"] ** 2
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
            edge.scale = s_max
            edge.x0 = base + s_max * direction
            edge.extra["at_s_max"] = True
            return edge
    for attempt in range(5):
        cand = _solve(params, base, s_try * direction, limits, fsettings, False,
                      guess=guess if attempt == 0 else None)
        if cand.success:
            feas = cand
            break
        s_try /= 3.0
    if feas is None:
        cand.scale, cand.success = 0.0, False
        cand.return_status = "no feasible start: " + cand.return_status
        return cand
    feas.scale = s_try
    best = _solve(params, base, direction, limits, settings, True, s_max, guess=feas)
    best.extra["start_scale"] = s_try
    if not best.success or best.scale < s_try:
        # keep the verified feasible start rather than a failed maximisation
        feas.x0 = base + s_try * direction
        feas.extra["maximisation_status"] = best.return_status
        feas.success = False
        return feas
    return best


def recoverable(
    params: AcrobotParams,
    x0,
    limits: Limits | None = None,
    settings: LimitSettings | None = None,
    margin: bool = False,
) -> dict:
    """Is x0 physically recoverable? Returns {"recoverable": bool, "solution": LimitSolution,
    "margin": s_max - 1 or None}, where (with margin=True) s_max is the largest scale of x0 that
    is recoverable (> 0 inside the physical region, < 0 outside)."""
    limits = limits or Limits()
    settings = settings or LimitSettings()
    x0 = _check_vec("initial state", x0)
    if abs(x0[0]) >= limits.q1_max:
        return {"recoverable": False, "solution": None, "margin": None}
    sol = _solve(params, np.zeros(4), x0, limits, settings, False)
    out = {"recoverable": bool(sol.success), "solution": sol, "margin": None}
    if margin and np.any(x0 != 0):
        m = max_recoverable_scale(params, x0, limits, settings)
        out["margin"] = (m.scale - 1.0) if m.success else None
    return out


def physical_limit(
    params: AcrobotParams,
    limits: Limits | None = None,
    settings: LimitSettings | None = None,
    gravity=None,
    verify: bool = True,
) -> dict:
    """Largest lean at rest in each direction (q1 with q2 = q1_dot = q2_dot = 0) from which the
    robot can be brought to rest upright, next to the linear capture bound |b4| q2_max / Kg1.

    Returns a dict with max_lean_positive, max_lean_negative (<= 0), capture_bound [rad] (with
    the fitted gravity model, as the controllers use; capture_bound_tangent with the tangent
    model at upright), the
    horizon and tolerances, the imposed bounds, solver status and (verify=True) the replay check.
    """
    from ..capture import capture_constants, capture_lean_bound

    limits = limits or Limits()
    settings = settings or LimitSettings()
    out = {}
    for key, sign in (("positive", 1.0), ("negative", -1.0)):
        sol = max_recoverable_scale(params, (sign, 0.0, 0.0, 0.0), limits, settings)
        out[key] = sol
    from ...model.gravity import linearized_gravity_model

    cb = capture_lean_bound(params, limits.q2_max, gravity)
    cbt = capture_lean_bound(params, limits.q2_max, linearized_gravity_model(params))
    k = capture_constants(params, gravity)
    res = {
        "max_lean_positive": out["positive"].scale if out["positive"].success else None,
        "max_lean_negative": -out["negative"].scale if out["negative"].success else None,
        "capture_bound": cb,
        "capture_bound_tangent": cbt,
        "capture_constants": k,
        "limits": limits.to_dict(),
        "bounds": effective_bounds(limits, settings),
        "horizon": settings.horizon,
        "n_intervals": settings.n_intervals,
        "interval": settings.interval,
        "substeps": settings.substeps,
        "terminal_tol": settings.terminal_tol,
        "ipopt_tol": settings.ipopt_tol,
        "solver": {key: out[key].summary() for key in out},
        "solutions": out,
    }
    if verify:
        res["replay"] = {key: replay(params, out[key], limits).summary() for key in out}
    return res
