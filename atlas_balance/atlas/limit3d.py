"""The 3D physical limit of the whole Atlas, estimated on the 3D simulation itself (issue 10).

The acrobot's physical limit (analysis/limit/) is the largest lean at rest from which *some*
admissible waist torque history brings the identified two-link model to rest. Whether the 3D
robot (flexible contact, the upper body's real mass distribution, the stance foot's roll) can
do as well is a separate question, answered here by searching the waist command history on
the MuJoCo run itself (docs/limit-aware.md, "The 3D physical limit"):

* :class:`StrokeController` is a controller object (controllers/base.py interface, run through
  the Atlas loop's tick, command guard and status rule): a waist **set-point stroke** of three
  moves of the set-point (a bang-bang stroke through the PD servo: each
  set-point move of constant acceleration then deceleration asks for as much of the URDF
  effort as the move's duration implies) — six parameters (:class:`Stroke`) — then, at the
  end of the stroke, a **hand-over** to limit-aware (the best stabiliser, reset there with the
  measured state). All durations zero is "no stroke": limit-aware's own run.
* :func:`search_lean` runs CMA-ES (the ``cma`` package, imported only here) on the stroke's
  parameters for one lean: ``1 + restarts`` runs sharing the evaluation budget, each candidate
  a full 3D run, with a continuous objective (:func:`objective`); the lean is *feasible* as
  soon as one candidate balances (the search stops there).
* :func:`physical_limit_3d` bisects the lean toward one side between a feasible lower bound
  (what limit-aware recovers) and the acrobot's physical limit (the ceiling), and returns a
  :class:`Limit3DResult` (to_json()): per-lean evaluations, the best objective per restart
  (convergence), the best stroke.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..controllers.base import Command
from ..errors import InputError
from .sim import largest_recovered

#: the identified Atlas v5 acrobot's physical limit [rad] (docs/physical-limit.md, analysis/limit/)
ACROBOT_LIMIT = 0.01964
#: the stroke's parameter bounds: amplitudes as fractions of the waist range toward the fall,
#: durations [s]
AMP_BOUNDS = (-1.0, 1.0)
DURATION_BOUNDS = (0.0, 0.8)
N_SEGMENTS = 3
PARAM_NAMES = ("a1", "t1", "a2", "t2", "a3", "t3")


class Limit3DError(InputError):
    pass


#: s: the shortest segment whose rate is its own (shorter ones, down to 0, move at this one's)
MIN_SEGMENT = 1e-6


@dataclass(frozen=True)
class Stroke:
    """A waist set-point stroke: set-point ``a_i`` (fraction of the waist range q2_max, positive
    toward the fall, i.e. the lean's side) held for ``t_i`` seconds, i = 1..3, then the
    hand-over at t1 + t2 + t3."""

    a1: float = 0.0
    t1: float = 0.0
    a2: float = 0.0
    t2: float = 0.0
    a3: float = 0.0
    t3: float = 0.0

    @classmethod
    def from_vector(cls, x) -> "Stroke":
        """From CMA-ES's vector (PARAM_NAMES order), clipped into the bounds (non-finite
        entries become 0: no set-point, no duration)."""
        v = [float(e) if math.isfinite(float(e)) else 0.0 for e in np.asarray(x, dtype=float).ravel()]
        if len(v) != len(PARAM_NAMES):
            raise Limit3DError(f"a stroke has {len(PARAM_NAMES)} parameters, got {len(v)}")
        out = []
        for i, e in enumerate(v):
            lo, hi = AMP_BOUNDS if i % 2 == 0 else DURATION_BOUNDS
            out.append(min(max(e, lo), hi))
        return cls(*out)

    def to_vector(self) -> np.ndarray:
        return np.array([getattr(self, n) for n in PARAM_NAMES])

    @property
    def handover_time(self) -> float:
        return self.t1 + self.t2 + self.t3

    def setpoint(self, t: float, side: float, q2_max: float, q2_start: float = 0.0) -> tuple[float, float]:
        """The waist set-point (q2_ref [rad], q2d_ref [rad/s]) at time t after the start
        (acrobot coordinates): segment i moves the set-point from the previous segment's target
        (the first from ``q2_start``) to side * a_i * q2_max in t_i seconds with constant
        acceleration for the first half and the opposite for the second (a bang-bang move, zero
        rate at both ends, peak acceleration 4 delta / t_i^2), so it stays between its end points,
        within +-q2_max; (nan, nan) from the hand-over on (t >= t1 + t2 + t3)."""
        start = min(max(float(q2_start), -q2_max), q2_max) if math.isfinite(q2_start) else 0.0
        t = max(float(t), 0.0)  # before the start: the start
        t_begin = 0.0
        for a, d in ((self.a1, self.t1), (self.a2, self.t2), (self.a3, self.t3)):
            target = min(max(side * a * q2_max, -q2_max), q2_max)
            if t < t_begin + d:
                tau = min(max((t - t_begin) / d, 0.0), 1.0)
                delta = target - start
                rd = max(d, MIN_SEGMENT)  # a segment shorter than a microsecond moves at a finite rate
                if tau < 0.5:
                    q, qd = start + 2.0 * delta * tau * tau, 4.0 * delta * tau / rd
                else:
                    q, qd = target - 2.0 * delta * (1.0 - tau) ** 2, 4.0 * delta * (1.0 - tau) / rd
                return float(min(max(q, -q2_max), q2_max)), float(qd)
            t_begin += d
            start = target
        return math.nan, math.nan

    def to_json(self) -> dict:
        return {**asdict(self), "handover_time": self.handover_time}


class StrokeController:
    """The stroke through the PD servo (tau_ff 0, q2_ref and q2d_ref the stroke's set-point
    and its rate, the servo gains ``kp``, ``kv``; the command does not depend on the measured
    state, so it is finite whatever is measured), then limit-aware from the hand-over on, reset there with
    the measured state (a stroke of zero duration hands over at t = 0: limit-aware's run)."""

    name = "stroke+limit-aware"

    def __init__(self, stroke: Stroke, side: float, q2_max: float, kp: float, kv: float, handover):
        if side not in (1.0, -1.0):
            raise Limit3DError(f"side={side!r} must be +1 or -1")
        if not (math.isfinite(q2_max) and q2_max > 0):
            raise Limit3DError(f"q2_max={q2_max!r} must be finite and > 0")
        self.stroke, self.side, self.q2_max = stroke, float(side), float(q2_max)
        self.kp, self.kv = float(kp), float(kv)
        self.handover = handover  # the stabiliser object (limit-aware)
        self.dt = 0.001
        self.handed_over_at = math.nan

    def reset(self, t0, q, qd, dt) -> None:
        self.t0, self.dt = float(t0), float(dt)
        self.q2_start = float(q[1])
        self.handed_over_at = math.nan
        # the controller is called at t0, t0 + dt, ...: hand over at the first tick at or
        # after the stroke's end (half a tick of tolerance against rounding of k * dt)
        if self.stroke.handover_time <= 0.5 * self.dt:
            self._hand_over(t0, q, qd)

    def _hand_over(self, t, q, qd) -> None:
        self.handed_over_at = float(t)
        self.handover.reset(float(t), q, qd, self.dt)

    def __call__(self, t, q, qd) -> Command:
        if math.isnan(self.handed_over_at):
            ts = t - self.t0
            if ts < self.stroke.handover_time - 0.5 * self.dt:
                q2r, q2dr = self.stroke.setpoint(ts, self.side, self.q2_max, self.q2_start)
                return Command(0.0, q2r, q2dr, self.kp, self.kv)
            self._hand_over(t, q, qd)
        return self.handover(t, q, qd)

    def describe(self) -> dict:
        return {"controller": self.name, "gains": {**self.stroke.to_json(), "side": self.side,
                                                   "kp": self.kp, "kv": self.kv}}


def stroke_controller(ab, stroke: Stroke, side: float, kp: float | None = None,
                      kv: float | None = None) -> StrokeController:
    """The stroke on ``ab`` (an AtlasBalance): the waist range and the servo gains of
    limit-aware for this robot (unless given), limit-aware as the hand-over."""
    la, g = ab.controller("limit-aware")
    return StrokeController(stroke, side, ab.limits.q2_max, g["kp"] if kp is None else kp,
                            g["kv"] if kv is None else kv, la)


# the objective: balanced < 0 <= unsettled < 1 <= failed < 2, continuous inside each class
def objective(res, duration: float, settle_hold: float = 0.5, angle_tol: float = 0.01,
              waist_tol: float = 0.05, rate_tol: float = 0.05) -> float:
    """A continuous penalty of one 3D run for CMA-ES (smaller is better):

    * balanced: settle_time / duration - 1, in [-1, 0) (done: the search stops);
    * unsettled: e / (1 + e) in [0.5, 1), e the largest excess over the settle band in the
      last ``settle_hold`` s (|q1| / angle_tol, |q2| / waist_tol, rates / rate_tol, e >= 1);
    * failed (fell, joint_limit, foot_tipped, diverged) at t_end: 2 - t_end / duration, in
      (1, 2]: the longer the robot stays up, the better."""
    if res.status == "balanced":
        st = res.settle_time if math.isfinite(res.settle_time) else 0.0
        return min(st / duration, 1.0) - 1.0
    if res.status == "unsettled":
        keep = res.t >= res.t[-1] - settle_hold
        q, qd = res.q[keep], res.qd[keep]
        e = max(float(np.max(np.abs(q[:, 0]))) / angle_tol, float(np.max(np.abs(q[:, 1]))) / waist_tol,
                float(np.max(np.abs(qd))) / rate_tol)
        return e / (1.0 + e) if math.isfinite(e) else 1.0 - 1e-9
    t_end = float(res.t[-1]) if len(res.t) else 0.0
    return 2.0 - min(max(t_end / duration, 0.0), 1.0)


@dataclass
class LeanSearch:
    """One lean's search: feasible, evaluations used, the best objective of each CMA-ES run
    (``restart_best``; index 0 is the first run), its best objective after each generation
    (``restart_history``), the best stroke and its run's status."""

    lean: float
    feasible: bool
    evaluations: int
    best_objective: float
    best_stroke: Stroke
    best_status: str
    restart_best: list
    restart_evaluations: list
    restart_history: list
    cpu_time: float
    wall_time: float

    def to_json(self) -> dict:
        from ..output import json_clean

        d = asdict(self)
        d["best_stroke"] = self.best_stroke.to_json()
        return json_clean(d)


@dataclass
class Limit3DResult:
    side: str
    lower_bound: float
    ceiling: float
    estimate: float
    resolution: float
    leans: list = field(default_factory=list)  # LeanSearch
    duration: float = 3.5
    evaluations: int = 0
    cpu_time: float = 0.0
    wall_time: float = 0.0
    best_stroke: Stroke | None = None
    budget: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        from ..output import json_clean

        return json_clean({"side": self.side, "lower_bound": self.lower_bound, "ceiling": self.ceiling,
                "estimate": self.estimate, "resolution": self.resolution, "duration": self.duration,
                "evaluations": self.evaluations, "cpu_time": self.cpu_time, "wall_time": self.wall_time,
                "fraction_of_ceiling": self.estimate / self.ceiling,
                "best_stroke": self.best_stroke.to_json() if self.best_stroke else None,
                "budget": self.budget, "leans": [s.to_json() for s in self.leans]})


#: the first candidate of every lean's first run: a stroke to the stop toward the fall, held,
#: then a partial return (about what the acrobot optimiser's bang-bang solution does)
NOMINAL = Stroke(a1=0.9, t1=0.4, a2=0.9, t2=0.45, a3=0.7, t3=0.3)
NO_STROKE = Stroke()


def _say(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def search_lean(ab, lean: float, evaluations: int = 500, restarts: int = 3, duration: float = 3.5,
                sigma0: float = 0.3, seed: int = 1, x0: Stroke | None = None, quiet: bool = False,
                extra_candidates=(NO_STROKE,)) -> LeanSearch:
    """CMA-ES on the stroke's six parameters for one lean (its sign is the side): ``1 +
    restarts`` runs of about evaluations / (1 + restarts) candidates each (the first from
    ``x0``, default NOMINAL, the others from uniform random strokes; each with its own seed),
    after ``extra_candidates`` (default: no stroke, i.e. limit-aware alone). Parameters are
    searched in a box normalised to [0, 1] (sigma0 in those units). Stops at the first
    candidate that balances."""
    import cma

    if not (math.isfinite(lean) and lean != 0.0):
        raise Limit3DError(f"lean={lean!r} must be finite and non-zero")
    if evaluations < 1 or restarts < 0:
        raise Limit3DError(f"evaluations={evaluations!r} must be >= 1 and restarts={restarts!r} >= 0")
    side = 1.0 if lean > 0 else -1.0
    lo = np.array([AMP_BOUNDS[0] if i % 2 == 0 else DURATION_BOUNDS[0] for i in range(6)])
    hi = np.array([AMP_BOUNDS[1] if i % 2 == 0 else DURATION_BOUNDS[1] for i in range(6)])

    def decode(u):
        return Stroke.from_vector(lo + np.clip(np.asarray(u, dtype=float), 0.0, 1.0) * (hi - lo))

    def encode(s: Stroke):
        return (s.to_vector() - lo) / (hi - lo)

    c0, w0 = time.process_time(), time.perf_counter()
    best = (math.inf, NO_STROKE, "")
    n_eval = 0

    def evaluate(stroke: Stroke) -> tuple[float, str]:
        nonlocal n_eval, best
        res = ab.run(stroke_controller(ab, stroke, side), lean=lean, duration=duration)
        n_eval += 1
        f = objective(res, duration)
        if f < best[0]:
            best = (f, stroke, res.status)
        return f, res.status

    runs = 1 + restarts
    per_run = [evaluations // runs + (1 if i < evaluations % runs else 0) for i in range(runs)]
    r_best, r_evals, r_hist = [], [], []
    feasible = False
    for s in extra_candidates:
        f, st = evaluate(s)
        if st == "balanced":
            feasible = True
            break
    rng = np.random.default_rng(seed)
    for r in range(runs):
        if feasible:
            break
        start = encode(x0 or NOMINAL) if r == 0 else rng.uniform(0.0, 1.0, 6)
        opts = {"bounds": [0.0, 1.0], "seed": seed + 1000 * r, "verbose": -9, "maxfevals": per_run[r],
                "tolfun": 1e-9, "tolx": 1e-6}
        es = cma.CMAEvolutionStrategy(list(np.clip(start, 0.0, 1.0)), sigma0, opts)
        used, rb, hist = 0, math.inf, []
        while used < per_run[r] and not feasible:
            xs = es.ask()
            full = len(xs) <= per_run[r] - used
            xs = xs[: per_run[r] - used]
            fs = []
            for x in xs:
                f, st = evaluate(decode(x))
                used += 1
                fs.append(f)
                rb = min(rb, f)
                if st == "balanced":
                    feasible = True
                    break
            hist.append(rb)
            if feasible or not full:
                break  # found one, or the budget ended inside a generation
            es.tell(xs, fs)
            if es.stop() and used < per_run[r]:
                # converged early: go on from its mean with the initial step size
                es = cma.CMAEvolutionStrategy(list(np.clip(es.mean, 0.0, 1.0)), sigma0,
                                              {**opts, "seed": opts["seed"] + used, "maxfevals": per_run[r] - used})
        r_best.append(rb)
        r_evals.append(used)
        r_hist.append(hist)
        _say(f"  lean {lean:+.5f} run {r}: best objective {rb:+.4f} after {used} evaluations"
             f"{' (balanced)' if feasible else ''}", quiet)
    return LeanSearch(lean=float(lean), feasible=feasible, evaluations=n_eval, best_objective=best[0],
                      best_stroke=best[1], best_status=best[2], restart_best=r_best, restart_evaluations=r_evals,
                      restart_history=r_hist, cpu_time=time.process_time() - c0, wall_time=time.perf_counter() - w0)


def physical_limit_3d(ab, side: str, lower: float, ceiling: float = ACROBOT_LIMIT, iterations: int = 4,
                      evaluations: int = 500, restarts: int = 3, duration: float = 3.5, sigma0: float = 0.3,
                      seed: int = 1, quiet: bool = False) -> Limit3DResult:
    """The 3D physical limit toward ``side`` ("left": positive leans, "right": negative) by
    bisection between ``lower`` (a lean limit-aware recovers: feasible) and ``ceiling`` (the
    acrobot's limit), ``iterations`` halvings, each lean searched by :func:`search_lean`. The
    first run at each lean starts from the best stroke found so far."""
    if side not in ("left", "right"):
        raise Limit3DError(f"side={side!r} must be 'left' or 'right'")
    if not (0 < lower < ceiling and math.isfinite(ceiling)):
        raise Limit3DError(f"need 0 < lower ({lower!r}) < ceiling ({ceiling!r})")
    if iterations < 1:
        raise Limit3DError(f"iterations={iterations!r} must be >= 1")
    sgn = 1.0 if side == "left" else -1.0
    c0, w0 = time.process_time(), time.perf_counter()
    lo_v, hi_v = float(lower), float(ceiling)
    leans, best_x = [], None
    best_feasible = None
    for i in range(iterations):
        mid = 0.5 * (lo_v + hi_v)
        _say(f"{side}: lean {sgn * mid:+.5f} rad (bracket {lo_v:.5f} .. {hi_v:.5f}), step {i + 1}/{iterations}", quiet)
        s = search_lean(ab, sgn * mid, evaluations, restarts, duration, sigma0, seed + i, x0=best_x, quiet=quiet)
        leans.append(s)
        _say(f"{side}: lean {sgn * mid:+.5f} {'feasible' if s.feasible else 'not found'} "
             f"({s.evaluations} evaluations, {s.cpu_time:.0f} s CPU)", quiet)
        if s.feasible:
            lo_v = mid
            best_feasible = s.best_stroke
            if s.best_stroke.handover_time > 0:
                best_x = s.best_stroke
        else:
            hi_v = mid
    return Limit3DResult(side=side, lower_bound=float(lower), ceiling=float(ceiling), estimate=lo_v,
                         resolution=(ceiling - lower) / 2 ** iterations, leans=leans, duration=duration,
                         evaluations=sum(s.evaluations for s in leans), cpu_time=time.process_time() - c0,
                         wall_time=time.perf_counter() - w0, best_stroke=best_feasible,
                         budget={"evaluations_per_lean": evaluations, "restarts": restarts,
                                 "runs_per_lean": 1 + restarts, "iterations": iterations, "sigma0": sigma0,
                                 "seed": seed, "candidate_duration": duration})


def limit_aware_limit(ab, side: str, hi: float = ACROBOT_LIMIT, iterations: int = 7,
                      duration: float = 6.0) -> dict:
    """Limit-aware's own largest balanced lean toward ``side`` in 3D by bisection on [0, hi]
    (the feasible lower bound of :func:`physical_limit_3d`; as atlas.sim.recovery_limits, 3D
    only)."""
    if side not in ("left", "right"):
        raise Limit3DError(f"side={side!r} must be 'left' or 'right'")
    sgn = 1.0 if side == "left" else -1.0
    lean = largest_recovered(
        lambda mag: ab.run("limit-aware", lean=sgn * mag, duration=duration).status == "balanced", float(hi), iterations)
    return {"side": side, "lean": lean, "resolution": hi / 2 ** iterations, "duration": duration}


def replay(ab, stroke: Stroke, lean: float, duration: float = 6.0):
    """(AtlasResult, hand-over time) of ``stroke`` at ``lean`` for ``duration`` s."""
    ctrl = stroke_controller(ab, stroke, 1.0 if lean > 0 else -1.0)
    res = ab.run(ctrl, lean=lean, duration=duration)
    return res, ctrl.handed_over_at


def refine(ab, result: dict, evaluations: int = 1500, restarts: int = 5, sigma0: float = 0.1,
           duration: float = 3.5, seed: int = 101, quiet: bool = False) -> dict:
    """A second, larger search at the smallest lean one side's bisection did not recover
    (``result``: a :meth:`Limit3DResult.to_json`), its first run started near the best stroke
    found at the estimate (or, when no stroke balanced, the best candidate of any lean; step size
    ``sigma0``), the others from random strokes: does more
    budget move the estimate? Returns the search (to_json) and the estimate it implies."""
    infeasible = [s for s in result["leans"] if not s["feasible"]]
    if not infeasible:
        raise Limit3DError(f"{result['side']}: every lean of the bisection was recovered: nothing to refine")
    lean = min((s["lean"] for s in infeasible), key=abs)
    # start from the best stroke that balanced (at the estimate), else from the best candidate
    # of any lean of this side that was a stroke at all
    bs = result.get("best_stroke")
    if not (bs and bs["handover_time"] > 0):
        tried = [s for s in result["leans"] if s["best_stroke"]["handover_time"] > 0 and s["best_objective"] is not None]
        bs = min(tried, key=lambda s: s["best_objective"])["best_stroke"] if tried else None
    x0 = Stroke(**{k: bs[k] for k in PARAM_NAMES}) if bs else NOMINAL
    _say(f"{result['side']}: refining lean {lean:+.5f} with {evaluations} evaluations, {restarts} restarts", quiet)
    s = search_lean(ab, lean, evaluations, restarts, duration, sigma0, seed, x0=x0, quiet=quiet)
    est = abs(lean) if s.feasible else result["estimate"]
    return {"side": result["side"], "lean": lean, "started_from": x0.to_json(), "sigma0": sigma0,
            "search": s.to_json(), "estimate": est, "estimate_before": result["estimate"]}
