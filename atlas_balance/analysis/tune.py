"""Gain tuning for the largest recoverable region under limits (docs/tuning.md).

Objective: the *success fraction* on a fixed grid of test states on the (q1, q1_dot) slice with
q2 = q2_dot = 0 — n_q1 x n_q1d points (default 21 x 7) on [-q1_span, q1_span] x
[-q1d_span, q1d_span]. A run
succeeds when it ends ``balanced`` under the given torque, waist-angle and waist-rate limits.
Ties are broken by the mean settle time of the successful runs (shorter is better); the scalar
minimised by the optimisers is ``-(fraction - 1e-3 * mean_settle / duration)``.

Default box: with a finite waist limit q2_limit, q1_span = 1.2 x the linear capture bound
|b4| q2_limit / Kg1 (analysis.capture) and q1d_span = omega q1_span, so the linear capture band
|q1 + q1_dot/omega| < bound crosses the whole grid diagonally; without a waist limit
q1_span = 0.2 rad.

Search (seeded, so the same seed gives the same candidates and scores):

* ``random``: candidate 0 is the controller's default gains; the rest uniform in the
  (log-scaled) box.
* ``random-local`` (default): half the budget as ``random``, the other half Gaussian steps
  around the incumbent in the unit cube, with a step shrinking from 0.15 to 0.02.
* ``de``: scipy ``differential_evolution`` (seeded, no polish, default gains in the initial
  population), stopped after ``budget`` evaluations.

Every evaluated candidate is kept in the report with its score.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..controllers import GainRange, make_controller, tune_space
from ..errors import InputError
from ..model.params import AcrobotParams
from ..simulation.simulate import SimulationOptions
from .capture import capture_constants, capture_lean_bound
from .robustness import run_states

METHODS = ("random", "random-local", "de")


class TuneError(InputError):
    """A tuning setting that cannot be used (names the value)."""


def default_space(controller_name: str) -> tuple[GainRange, ...]:
    """The controller's registered tuning space (controllers.registry)."""
    return tune_space(controller_name)


def gains_from_vector(controller_name: str, space, values) -> dict:
    """Gain keyword arguments of make_controller from the searched values."""
    named = {r.name: float(v) for r, v in zip(space, values)}
    if controller_name == "lqr":
        out = {}
        qs = [named.pop(k, None) for k in ("Q_q1", "Q_q2", "Q_q1d", "Q_q2d")]
        if any(q is not None for q in qs):
            from ..controllers import LQRGains

            dq = LQRGains().Q
            out["Q"] = tuple(dq[i] if q is None else q for i, q in enumerate(qs))
        out.update(named)
        return out
    return named


def default_values(controller_name: str, space, params: AcrobotParams) -> list[float]:
    """The controller's default gains for the robot as a vector of the space (not clipped: the
    default candidate is the true default even when it lies outside the search box)."""
    ctrl = make_controller(controller_name, params)
    g = ctrl.gains
    vals = []
    for r in space:
        if r.name.startswith("Q_"):
            idx = ("Q_q1", "Q_q2", "Q_q1d", "Q_q2d").index(r.name)
            v = g.Q[idx]
        else:
            v = getattr(g, r.name)
        vals.append(float(v))
    return vals


def _grid_shape(n) -> tuple[int, int]:
    if isinstance(n, (tuple, list)) and len(n) == 2:
        a, b = n
    else:
        a = b = n
    for v in (a, b):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise TuneError(f"grid size {n!r} must be a whole number >= 1 (or a pair of them)")
    return int(a), int(b)


def grid_states(q1_span: float, q1d_span: float, n) -> np.ndarray:
    """Grid of n_q1 x n_q1d states on [-q1_span, q1_span] x [-q1d_span, q1d_span] with
    q2 = q2_dot = 0; ``n`` is one size for both axes or a pair (n_q1, n_q1d)."""
    if not (math.isfinite(q1_span) and 0 < q1_span < math.pi / 2):
        raise TuneError(f"q1 span {q1_span!r} must be in (0, pi/2) rad")
    if not (math.isfinite(q1d_span) and q1d_span >= 0):
        raise TuneError(f"q1_dot span {q1d_span!r} must be a finite number >= 0")
    n1, n2 = _grid_shape(n)
    q1 = np.linspace(-q1_span, q1_span, n1) if n1 > 1 else np.array([q1_span])
    w = np.linspace(-q1d_span, q1d_span, n2) if n2 > 1 else np.array([0.0])
    Q1, W = np.meshgrid(q1, w, indexing="ij")
    X = np.zeros((n1 * n2, 4))
    X[:, 0] = Q1.ravel()
    X[:, 2] = W.ravel()
    return X


def default_box(params: AcrobotParams, q2_limit: float) -> tuple[float, float]:
    """(q1_span, q1d_span) of the default test grid (see the module docstring)."""
    k = capture_constants(params)
    if math.isfinite(q2_limit):
        span = min(1.2 * capture_lean_bound(params, q2_limit), 1.2)
    else:
        span = 0.2
    return span, k.omega * span


def evaluate(params, controller_name, gains, states, duration, options, workers=1) -> dict:
    """Score of one gain set on the test states: fraction balanced, mean settle time, counts."""
    ctrl = make_controller(controller_name, params, **gains)
    runs = run_states(params, ctrl, states, duration, options, workers=workers)
    succ = runs.success
    st = runs.settle_time[succ]
    frac = float(succ.mean())
    mean_settle = float(st.mean()) if st.size else math.nan
    counts: dict[str, int] = {}
    for s in runs.status:
        counts[str(s)] = counts.get(str(s), 0) + 1
    penalty = (mean_settle if math.isfinite(mean_settle) else duration) / duration
    return {"success_fraction": frac, "n_success": int(succ.sum()), "mean_settle_time": mean_settle,
            "status_counts": counts, "objective": -(frac - 1e-3 * penalty), "success": succ}


def largest_lean_at_rest(params, controller_name, gains, options, duration, hi, n=60, workers=1) -> dict:
    """Largest lean L (positive and negative side) such that every lean at rest on the grid
    k hi / n, k = 1..n, up to L is recovered. 0 when the first fails; ``hi`` when all do."""
    ctrl = make_controller(controller_name, params, **gains)
    leans = hi * np.arange(1, n + 1) / n
    out = {}
    for sign, key in ((1.0, "positive"), (-1.0, "negative")):
        X = np.zeros((n, 4))
        X[:, 0] = sign * leans
        ok = run_states(params, ctrl, X, duration, options, workers=workers).success
        bad = np.flatnonzero(~ok)
        out[key] = float(leans[bad[0] - 1]) if bad.size and bad[0] > 0 else (0.0 if bad.size else float(hi))
    out["both"] = min(out["positive"], out["negative"])
    out["resolution"] = hi / n
    return out


class _Budget(Exception):
    pass


def tune(
    params: AcrobotParams,
    controller_name: str,
    *,
    options: SimulationOptions | None = None,
    states=None,
    grid=(21, 7),
    q1_span: float | None = None,
    q1d_span: float | None = None,
    duration: float = 5.0,
    budget: int = 40,
    seed: int = 0,
    method: str = "random-local",
    space=None,
    workers: int = 1,
    lean_scan: bool = True,
    progress=None,
) -> dict:
    """Search the gains of ``controller_name`` for the largest recoverable region; a JSON-ready
    report with every candidate. ``progress(done, total, text)`` is called per candidate."""
    tune_space(controller_name)  # a tunable controller, or an error naming the tunable ones
    if method not in METHODS:
        raise TuneError(f"search method {method!r} is unknown (choose from {', '.join(METHODS)})")
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise TuneError(f"budget {budget!r} must be a whole number >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise TuneError(f"seed {seed!r} must be a whole number >= 0")
    options = options or SimulationOptions()
    space = tuple(space or default_space(controller_name))
    box = None
    if states is None:
        d1, d2 = default_box(params, options.q2_limit)
        box = (q1_span if q1_span is not None else d1, q1d_span if q1d_span is not None else d2)
        states = grid_states(box[0], box[1], grid)
    states = np.atleast_2d(np.asarray(states, dtype=float))
    t_start = time.perf_counter()
    candidates: list[dict] = []
    success: dict[int, np.ndarray] = {}  # per candidate: which test states it recovered
    best = {"i": None}

    def score(u, phase, vals=None):
        if len(candidates) >= budget:
            raise _Budget
        if vals is None:
            vals = [r.value(x) for r, x in zip(space, u)]
        gains = gains_from_vector(controller_name, space, vals)
        ev = evaluate(params, controller_name, gains, states, duration, options, workers)
        success[len(candidates)] = ev.pop("success")
        cand = {"index": len(candidates), "phase": phase, "gains": gains,
                "unit_vector": [float(x) for x in u], **ev}
        candidates.append(cand)
        if best["i"] is None or ev["objective"] < candidates[best["i"]]["objective"]:
            best["i"] = cand["index"]
        if progress is not None:
            b = candidates[best["i"]]
            progress(len(candidates), budget,
                     f"candidate {cand['index']}: {ev['success_fraction']:.3f}  best {b['success_fraction']:.3f}")
        return ev["objective"]

    v0 = default_values(controller_name, space, params)
    u0 = np.clip([r.unit_of(v) for r, v in zip(space, v0)], 0.0, 1.0)
    rng = np.random.default_rng(seed)
    dim = len(space)
    try:
        if method in ("random", "random-local"):
            score(u0, "default", v0)
            n_global = budget if method == "random" else max(1, (budget + 1) // 2)
            while len(candidates) < n_global:
                score(rng.uniform(0, 1, dim), "global")
            n_local = budget - len(candidates)
            for k in range(n_local):
                step = 0.15 + (0.02 - 0.15) * (k / max(1, n_local - 1))
                inc = np.array(candidates[best["i"]]["unit_vector"])
                score(np.clip(inc + step * rng.standard_normal(dim), 0, 1), "local")
        else:
            from scipy.optimize import differential_evolution

            popsize = max(2, min(10, budget // (4 * dim) or 2))
            init = rng.uniform(0, 1, (popsize * dim, dim))
            init[0] = u0
            differential_evolution(
                lambda u: score(u, "de"), [(0.0, 1.0)] * dim, seed=seed, maxiter=10**6, popsize=popsize,
                init=init, polish=False, tol=0.0, atol=0.0, updating="immediate",
            )
    except _Budget:
        pass
    b = candidates[best["i"]]
    d = candidates[0] if candidates[0]["phase"] == "default" else None
    if d is None:
        g0 = gains_from_vector(controller_name, space, v0)
        d_ev = evaluate(params, controller_name, g0, states, duration, options, workers)
        d_success = d_ev.pop("success")
        d = {"gains": g0, **d_ev}
    else:
        d_success = success[0]
    report = {
        "controller": controller_name,
        "params": params.to_dict(),
        "limits": {"tau_max": options.tau_max, "q2_limit": options.q2_limit, "q2d_limit": options.q2d_limit},
        "objective": ("success fraction on the test grid of (q1, q1_dot) with q2 = q2_dot = 0; "
                      "ties broken by mean settle time"),
        "test_grid": ({"q1_span": box[0], "q1d_span": box[1], "shape": list(_grid_shape(grid))} if box else None),
        "n_test_states": int(states.shape[0]),
        "duration": duration,
        "method": method,
        "seed": seed,
        "budget": budget,
        "space": [{"name": r.name, "low": r.low, "high": r.high, "log": r.log, "unit": r.unit} for r in space],
        "default": {"gains": d["gains"], "success_fraction": d["success_fraction"],
                    "mean_settle_time": d["mean_settle_time"]},
        "best": {"index": b["index"], "gains": b["gains"], "success_fraction": b["success_fraction"],
                 "mean_settle_time": b["mean_settle_time"], "status_counts": b["status_counts"]},
        "capture_bound": (capture_lean_bound(params, options.q2_limit) if math.isfinite(options.q2_limit) else None),
        "candidates": [{k: v for k, v in c.items() if k != "unit_vector"} for c in candidates],
        "elapsed_s": None,
    }
    if box is not None:  # the default's and the best's recovered states, as maps on the grid
        n1, n2 = _grid_shape(grid)
        report["maps"] = {
            "q1": np.unique(states[:, 0]).tolist() if n1 > 1 else [box[0]],
            "q1d": np.unique(states[:, 2]).tolist() if n2 > 1 else [0.0],
            "default_success": d_success.reshape(n1, n2).tolist(),
            "best_success": success[b["index"]].reshape(n1, n2).tolist(),
            "omega": capture_constants(params).omega,  # of the capture band |q1 + q1_dot/omega| < bound
        }
    if lean_scan:
        hi = box[0] if box else float(np.max(np.abs(states[:, 0])))
        report["lean_at_rest"] = {
            "default": largest_lean_at_rest(params, controller_name, d["gains"], options, duration, hi, workers=workers),
            "best": largest_lean_at_rest(params, controller_name, b["gains"], options, duration, hi, workers=workers),
        }
    report["elapsed_s"] = time.perf_counter() - t_start
    return report
