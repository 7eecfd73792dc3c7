"""Gain tuning for the largest recoverable region under limits (docs/tuning.md: the objective,
the default test box and the search methods, with measured results).

A candidate's score is its success fraction (runs that end ``balanced`` under the limits) on a
fixed grid of test states on the (q1, q1_dot) slice, ties broken by the mean settle time. The
searches are seeded (the same seed gives the same candidates and scores) and every evaluated
candidate is kept in the report."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..controllers import GainRange, get, make_controller, tune_space
from ..controllers.registry import ControllerSpec
from ..controllers.sliding_mode import generated_gains
from ..errors import InputError
from ..model.params import AcrobotParams
from ..simulation.simulate import SimulationOptions
from .. import rules
from ..sizes import BYTES_PER_TUNE_STATE, MAX_TUNE_EVALUATIONS, MAX_TUNE_STATES, check_size, count
from .capture import capture_constants, capture_lean_bound
from .robustness import run_states

METHODS = ("random", "random-local", "de")

#: suffixes of a search-range name that addresses one entry of a 4-tuple gain (``Q_q1`` is Q[0])
STATE_SUFFIXES = ("q1", "q2", "q1d", "q2d")


class TuneError(InputError):
    """A tuning setting that cannot be used (names the value)."""


def default_space(controller_name: str) -> tuple[GainRange, ...]:
    """The controller's registered tuning space (controllers.registry)."""
    return tune_space(controller_name)


def _gain_entry(spec: ControllerSpec, range_name: str) -> tuple[str, int | None]:
    """(gain field, tuple index or None) that a search range addresses: a gain of the
    controller, or ``<gain>_<state>`` for one entry of a 4-tuple gain (``Q_q1``: Q[0])."""
    own = {f.name: f for f in spec.gain_fields()}
    if range_name in own:
        return range_name, None
    head, _, tail = range_name.rpartition("_")
    f = own.get(head)
    if f is not None and f.metadata.get("length") == len(STATE_SUFFIXES) and tail in STATE_SUFFIXES:
        return head, STATE_SUFFIXES.index(tail)
    raise TuneError(f"search range {range_name!r} names no gain of {spec.name!r} "
                    f"(its gains: {', '.join(own)}; a tuple entry as e.g. Q_q1)")


def gains_from_vector(spec: ControllerSpec, space, values, defaults) -> dict:
    """Gain keyword arguments of ``spec.make`` from the searched values; the entries of a tuple
    gain that are not searched keep their value in ``defaults`` (the robot's default gains)."""
    out: dict = {}
    for r, v in zip(space, values):
        name, i = _gain_entry(spec, r.name)
        if i is None:
            out[name] = float(v)
        else:
            entries = list(out.get(name, getattr(defaults, name)))
            entries[i] = float(v)
            out[name] = tuple(entries)
    return out


def default_values(spec: ControllerSpec, space, defaults) -> list[float]:
    """The robot's default gains ``defaults`` as a vector of the space (not clipped: the default
    candidate is the true default even when it lies outside the search box)."""
    vals = []
    for r in space:
        name, i = _gain_entry(spec, r.name)
        v = getattr(defaults, name)
        vals.append(float(v if i is None else v[i]))
    return vals


def _grid_shape(n) -> tuple[int, int]:
    if isinstance(n, (tuple, list)) and len(n) == 2:
        a, b = n
    else:
        a = b = n
    for v in (a, b):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise TuneError(f"grid size {n!r} must be a whole number >= 1 (or a pair of them)")
    check_size(int(a) * int(b), MAX_TUNE_STATES, f"a test grid of {int(a)}x{int(b)} ({count(int(a) * int(b))} states)",
               BYTES_PER_TUNE_STATE, TuneError)
    return int(a), int(b)


def grid_states(q1_span: float, q1d_span: float, n) -> np.ndarray:
    """Grid of n_q1 x n_q1d states on [-q1_span, q1_span] x [-q1d_span, q1d_span] with
    q2 = q2_dot = 0; ``n`` is one size for both axes or a pair (n_q1, n_q1d)."""
    rules.LEAN_SPAN(q1_span, "q1_span", TuneError)
    rules.NON_NEGATIVE(q1d_span, "q1d_span", TuneError)
    n1, n2 = _grid_shape(n)
    q1 = np.linspace(-q1_span, q1_span, n1) if n1 > 1 else np.array([q1_span])
    w = np.linspace(-q1d_span, q1d_span, n2) if n2 > 1 else np.array([0.0])
    Q1, W = np.meshgrid(q1, w, indexing="ij")
    X = np.zeros((n1 * n2, 4))
    X[:, 0] = Q1.ravel()
    X[:, 2] = W.ravel()
    return X


def default_box(params: AcrobotParams, q2_limit: float) -> tuple[float, float]:
    """(q1_span, q1d_span) of the default test grid: with a finite waist limit 1.2 x the linear
    capture bound |b4| q2_limit / Kg1 (at most 1.2 rad), else 0.2 rad; q1d_span = omega q1_span, so
    the capture band |q1 + q1_dot/omega| < bound crosses the grid diagonally."""
    k = capture_constants(params)
    if math.isfinite(q2_limit):
        span = min(1.2 * capture_lean_bound(params, q2_limit), 1.2)
    else:
        span = 0.2
    return span, k.omega * span


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Score of one gain set on the test states: the fraction balanced (n_success of them),
    the mean settle time of those [s], status counts, the objective minimised, and which test
    states balanced (``success``, not in the JSON)."""

    success_fraction: float
    n_success: int
    mean_settle_time: float
    status_counts: dict
    objective: float
    success: np.ndarray = field(repr=False)

    def to_json(self) -> dict:
        return {"success_fraction": self.success_fraction, "n_success": self.n_success,
                "mean_settle_time": self.mean_settle_time, "status_counts": self.status_counts,
                "objective": self.objective}


def evaluate(params, controller_name, gains, states, duration, options, workers=1) -> Evaluation:
    """Score of one gain set on the test states: fraction balanced, mean settle time, counts."""
    ctrl = make_controller(controller_name, params, limits=options, **gains)
    runs = run_states(params, ctrl, states, duration, options, workers=workers)
    succ = runs.success
    st = runs.settle_time[succ]
    frac = float(succ.mean())
    mean_settle = float(st.mean()) if st.size else math.nan
    counts: dict[str, int] = {}
    for s in runs.status:
        counts[str(s)] = counts.get(str(s), 0) + 1
    penalty = (mean_settle if math.isfinite(mean_settle) else duration) / duration
    return Evaluation(success_fraction=frac, n_success=int(succ.sum()), mean_settle_time=mean_settle,
                      status_counts=counts, objective=-(frac - 1e-3 * penalty), success=succ)


@dataclass(frozen=True)
class LeanAtRest:
    """Largest lean at rest recovered on each side [rad] (every lean of the scan up to it
    recovered), the smaller of the two, and the scan's step [rad]."""

    positive: float
    negative: float
    both: float
    resolution: float

    def to_json(self) -> dict:
        return {"positive": self.positive, "negative": self.negative, "both": self.both,
                "resolution": self.resolution}


def largest_lean_at_rest(params, controller_name, gains, options, duration, hi, n=60, workers=1) -> LeanAtRest:
    """Largest lean L (positive and negative side) such that every lean at rest on the grid
    k hi / n, k = 1..n, up to L is recovered. 0 when the first fails; ``hi`` when all do."""
    ctrl = make_controller(controller_name, params, limits=options, **gains)
    leans = hi * np.arange(1, n + 1) / n
    side = {}
    for sign, key in ((1.0, "positive"), (-1.0, "negative")):
        X = np.zeros((n, 4))
        X[:, 0] = sign * leans
        ok = run_states(params, ctrl, X, duration, options, workers=workers).success
        bad = np.flatnonzero(~ok)
        side[key] = float(leans[bad[0] - 1]) if bad.size and bad[0] > 0 else (0.0 if bad.size else float(hi))
    return LeanAtRest(positive=side["positive"], negative=side["negative"],
                      both=min(side["positive"], side["negative"]), resolution=hi / n)


@dataclass(frozen=True, eq=False)
class Candidate:
    """One evaluated gain set: its index in the order evaluated (None: the default evaluated
    apart from the search), search phase (default, global, local, de), gains, point in the unit
    cube of the space, and score."""

    index: int | None
    phase: str
    gains: dict
    unit_vector: list
    score: Evaluation

    def to_json(self) -> dict:
        return {"index": self.index, "phase": self.phase, "gains": self.gains, **self.score.to_json()}


@dataclass(frozen=True)
class StateGrid:
    """The default test grid: half-widths in q1 [rad] and q1_dot [rad/s], shape (n_q1, n_q1d)."""

    q1_span: float
    q1d_span: float
    shape: tuple

    def to_json(self) -> dict:
        return {"q1_span": self.q1_span, "q1d_span": self.q1d_span, "shape": list(self.shape)}


@dataclass(frozen=True, eq=False)
class SuccessMaps:
    """The default's and the best's recovered test states on the grid (n_q1 x n_q1d booleans),
    the grid's q1 [rad] and q1_dot [rad/s] values, and omega [1/s] of the capture band
    |q1 + q1_dot/omega| < bound."""

    q1: np.ndarray
    q1d: np.ndarray
    default_success: np.ndarray
    best_success: np.ndarray
    omega: float

    def to_json(self) -> dict:
        return {"q1": self.q1.tolist(), "q1d": self.q1d.tolist(), "default_success": self.default_success.tolist(),
                "best_success": self.best_success.tolist(), "omega": self.omega}


OBJECTIVE = ("success fraction on the test grid of (q1, q1_dot) with q2 = q2_dot = 0; "
             "ties broken by mean settle time")


@dataclass(frozen=True, eq=False)
class TuneReport:
    """Answer of :func:`tune`; :meth:`to_json` is the report ``atlas-balance tune --out`` writes.
    ``limits``: tau_max, q2_limit, q2d_limit; ``test_grid`` and ``maps``: on the default grid
    only (None for given states); ``lean_at_rest``: ``default`` and ``best`` (None without the
    scan); ``capture_bound``: None without a waist limit; ``elapsed_s``: wall time [s]."""

    controller: str
    params: AcrobotParams
    limits: dict
    test_grid: StateGrid | None
    n_test_states: int
    duration: float
    method: str
    seed: int
    budget: int
    space: tuple
    default: Candidate
    best: Candidate
    capture_bound: float | None
    candidates: list
    elapsed_s: float
    maps: SuccessMaps | None = None
    lean_at_rest: dict | None = None
    objective: str = OBJECTIVE

    def to_json(self) -> dict:
        d, b = self.default, self.best
        out = {
            "controller": self.controller,
            "params": self.params.to_dict(),
            "limits": self.limits,
            "objective": self.objective,
            "test_grid": None if self.test_grid is None else self.test_grid.to_json(),
            "n_test_states": self.n_test_states,
            "duration": self.duration,
            "method": self.method,
            "seed": self.seed,
            "budget": self.budget,
            "space": [{"name": r.name, "low": r.low, "high": r.high, "log": r.log, "unit": r.unit} for r in self.space],
            "default": {"gains": d.gains, "success_fraction": d.score.success_fraction,
                        "mean_settle_time": d.score.mean_settle_time},
            "best": {"index": b.index, "gains": b.gains, "success_fraction": b.score.success_fraction,
                     "mean_settle_time": b.score.mean_settle_time, "status_counts": b.score.status_counts},
            "capture_bound": self.capture_bound,
            "candidates": [c.to_json() for c in self.candidates],
            "elapsed_s": self.elapsed_s,
        }
        if self.maps is not None:
            out["maps"] = self.maps.to_json()
        if self.lean_at_rest is not None:
            out["lean_at_rest"] = {k: v.to_json() for k, v in self.lean_at_rest.items()}
        return out


def _check_search_size(n_states: int, budget: int) -> None:
    """Test states and, kept per candidate, one byte per state (atlas_balance.sizes)."""
    check_size(n_states, MAX_TUNE_STATES, f"a set of {count(n_states)} test states", BYTES_PER_TUNE_STATE, TuneError)
    check_size(n_states * budget, MAX_TUNE_EVALUATIONS,
               f"a search of {count(budget)} candidates x {count(n_states)} test states", 1, TuneError,
               "lower the budget or the grid")


class _Budget(Exception):
    pass


@generated_gains()  # the search's candidates are far from the defaults on purpose: not reported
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
) -> TuneReport:
    """Search the gains of the registered controller ``controller_name`` for the largest
    recoverable region; a :class:`TuneReport` with every candidate. The default candidate is the
    controller's default gains for the robot (``params.robot``). ``progress(done, total,
    text)`` is called per candidate."""
    tune_space(controller_name)  # a tunable controller, or an error naming the tunable ones
    if method not in METHODS:
        raise TuneError(f"search method {method!r} is unknown (choose from {', '.join(METHODS)})")
    rules.whole_in(1)(budget, "budget", TuneError)
    rules.SEED(seed, "seed", TuneError)
    options = options or SimulationOptions()
    spec = get(controller_name)
    space = tuple(space or default_space(controller_name))
    defaults = spec.make(params).gains  # the robot's default gains
    box = None
    if states is None:
        d1, d2 = default_box(params, options.q2_limit)
        box = (q1_span if q1_span is not None else d1, q1d_span if q1d_span is not None else d2)
        states = grid_states(box[0], box[1], grid)
    states = np.atleast_2d(np.asarray(states, dtype=float))
    _check_search_size(states.shape[0], budget)
    t_start = time.perf_counter()
    candidates: list[Candidate] = []
    best: Candidate | None = None  # the incumbent

    def score(u, phase, vals=None):
        nonlocal best
        if len(candidates) >= budget:
            raise _Budget
        if vals is None:
            vals = [r.value(x) for r, x in zip(space, u)]
        gains = gains_from_vector(spec, space, vals, defaults)
        ev = evaluate(params, controller_name, gains, states, duration, options, workers)
        cand = Candidate(index=len(candidates), phase=phase, gains=gains, unit_vector=[float(x) for x in u], score=ev)
        candidates.append(cand)
        if best is None or ev.objective < best.score.objective:
            best = cand
        if progress is not None:
            progress(len(candidates), budget,
                     f"candidate {cand.index}: {ev.success_fraction:.3f}  best {best.score.success_fraction:.3f}")
        return ev.objective

    v0 = default_values(spec, space, defaults)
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
                inc = np.array(best.unit_vector)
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
    b = best
    if candidates[0].phase == "default":
        d = candidates[0]
    else:  # de: its first member is the default clipped to the box; evaluate the true default
        g0 = gains_from_vector(spec, space, v0, defaults)
        d = Candidate(index=None, phase="default", gains=g0, unit_vector=u0.tolist(),
                      score=evaluate(params, controller_name, g0, states, duration, options, workers))
    maps = None
    if box is not None:  # the default's and the best's recovered states, as maps on the grid
        n1, n2 = _grid_shape(grid)
        maps = SuccessMaps(
            q1=np.unique(states[:, 0]) if n1 > 1 else np.array([box[0]]),
            q1d=np.unique(states[:, 2]) if n2 > 1 else np.array([0.0]),
            default_success=d.score.success.reshape(n1, n2),
            best_success=b.score.success.reshape(n1, n2),
            omega=capture_constants(params).omega,
        )
    lean = None
    if lean_scan:
        hi = box[0] if box else float(np.max(np.abs(states[:, 0])))
        lean = {key: largest_lean_at_rest(params, controller_name, c.gains, options, duration, hi, workers=workers)
                for key, c in (("default", d), ("best", b))}
    return TuneReport(
        controller=controller_name, params=params,
        limits=options.limits.options(),
        test_grid=StateGrid(box[0], box[1], _grid_shape(grid)) if box else None,
        n_test_states=int(states.shape[0]), duration=duration, method=method, seed=seed, budget=budget,
        space=space, default=d, best=b,
        capture_bound=capture_lean_bound(params, options.q2_limit) if math.isfinite(options.q2_limit) else None,
        candidates=candidates, elapsed_s=time.perf_counter() - t_start, maps=maps, lean_at_rest=lean,
    )
