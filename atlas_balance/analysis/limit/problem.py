"""The physical-limit NLP (docs/physical-limit.md): limits and settings, the casadi model of
the dynamics, the multiple-shooting problem, its cache and one IPOPT solve.

Decision vector, constraints and objective are described at :func:`_build_nlp`, the cache
above :func:`_builder`; the search for the largest lean is in :mod:`.search`, the replay in
:mod:`.replay`.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from ...errors import InputError
from ...model.dynamics import inertia_terms
from ...model.params import AcrobotParams
from ...sizes import MAX_NLP_INTERVALS, MAX_NLP_STEPS, check_size, count


class LimitError(InputError):
    """A limit, setting or state the physical-limit problem cannot use."""


class OptionalDependencyError(InputError):
    """An optional extra (casadi for trajectory optimisation) is not installed."""


def _casadi():
    try:
        import casadi  # noqa: F401
    except ImportError:
        raise OptionalDependencyError(
            "trajectory optimisation needs casadi: pip install 'atlas-balance[optimize]'"
        ) from None
    return casadi


@dataclass(frozen=True)
class Limits:
    """Admissible motion: waist torque [N m], waist angle [rad], waist rate [rad/s] (inf: none),
    and the fall bound on |q1| [rad]."""

    tau_max: float = math.inf
    q2_max: float = math.inf
    q2d_max: float = math.inf
    q1_max: float = math.pi / 2

    def __post_init__(self):
        for name in ("tau_max", "q2_max", "q2d_max", "q1_max"):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise LimitError(f"limit {name}={v!r} is not a number") from None
            if math.isnan(v) or v <= 0:
                raise LimitError(f"limit {name}={v!r} must be > 0")
            object.__setattr__(self, name, v)
        if self.q1_max > math.pi / 2:
            raise LimitError(f"limit q1_max={self.q1_max!r} must be <= pi/2 (the robot would be lying down)")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class LimitSettings:
    """Discretisation and solver settings of the physical-limit problem.

    horizon:      s, T of the terminal condition x(T) = 0.
    n_intervals:  number of equal zero-order-hold torque intervals the horizon is cut into (the
                  coarse grid; interval T/n must be a whole number of replay control periods).
    fine_time:    s, the first ``fine_time`` seconds of the horizon (a whole number of coarse
                  intervals) are cut into intervals of ``fine_interval`` instead: the optimal
                  torque switches early (bang-bang strokes of the waist) and is smooth late,
                  so the grid is graded (0: uniform).
    fine_interval: s, interval of the fine part: a whole number of RK4 steps, or shorter than
                  ``step``, and then one RK4 step of its own length (the stroke at 100 rad/s
                  needs a finer integrator than the tail: at 2 ms steps the NLP gains 0.6 %
                  from integration error); None: one RK4 step ``step``.
    step:         s, the classical RK4 step inside the NLP *and* in the replay (the replay runs
                  the simulator's kernel with the NLP's steps), so that the replay integrates
                  exactly the NLP's equations.
    tau_cap:      N m, torque bound used when tau_max is inf (stated in the results).
    q2_cap:       rad, waist bound used when q2_max is inf (|q2| < pi: the trunk cannot pass
                  through the leg).
    q2d_cap:      rad/s, waist-rate bound used when q2d_max is inf.
    q1d_cap:      rad/s, a box on |q1_dot| (numerical only; never active in practice).
    terminal_tol: max-norm tolerance on x(T) (0: equality).
    ipopt_tol:    IPOPT convergence tolerance (1e-6: the limit agrees with 1e-9's to 1e-8 rad
                  on the note's example at a third of the CPU time; the closed-loop replay
                  certifies it); max_iter: IPOPT iteration limit.
    effort_weight: weight of the mean squared normalised torque added to the objective
                  (regularisation; small enough not to move the optimum measurably).
    replay_rate:  Hz, control rate of the replay (500 Hz with one 2 ms RK4 step per period: the
                  simulator's kernel run at the NLP's step).

    The defaults are the converged discretisation of docs/physical-limit.md ("Convergence"):
    0.5 ms intervals (one RK4 step of 0.5 ms each) for the first 0.1 s, then 20 ms intervals
    (RK4 steps of 2 ms) to T = 3 s: 345 intervals.
    """

    horizon: float = 3.0
    n_intervals: int = 150
    step: float = 2e-3
    fine_time: float = 0.1
    fine_interval: float | None = 5e-4
    tau_cap: float = 2000.0
    q2_cap: float = 3.0
    q2d_cap: float = 100.0
    q1d_cap: float = 50.0
    terminal_tol: float = 0.0
    ipopt_tol: float = 1e-6
    max_iter: int = 3000
    effort_weight: float = 1e-7
    replay_rate: float = 500.0

    def __post_init__(self):
        for name in ("horizon", "step", "tau_cap", "q2_cap", "q2d_cap", "q1d_cap", "ipopt_tol",
                     "replay_rate"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise LimitError(f"setting {name}={getattr(self, name)!r} must be a finite number > 0")
        for name in ("n_intervals", "max_iter"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and v >= 1):
                raise LimitError(f"setting {name}={v!r} must be a whole number >= 1")
        v = float(self.fine_time)
        if not (math.isfinite(v) and v >= 0):
            raise LimitError(f"setting fine_time={self.fine_time!r} must be a finite number >= 0 (0: uniform grid)")
        if self.fine_interval is not None:
            v = float(self.fine_interval)
            if not (math.isfinite(v) and v > 0):
                raise LimitError(f"setting fine_interval={self.fine_interval!r} must be a finite number > 0 "
                                 "(None: one RK4 step)")
        check_size(self.n_intervals, MAX_NLP_INTERVALS, f"n_intervals={self.n_intervals}", 0, LimitError,
                   "the NLP grows with every interval (default 150)")
        check_size(self.horizon / self.step, MAX_NLP_STEPS,
                   f"horizon/step = {self.horizon:g}/{self.step:g} = {count(self.horizon / self.step)} RK4 steps", 0,
                   LimitError, "the NLP grows with every step (default 1500)")
        for name in ("terminal_tol", "effort_weight"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise LimitError(f"setting {name}={getattr(self, name)!r} must be a finite number >= 0")
        ratio = self.interval * self.replay_rate
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise LimitError(
                f"interval horizon/n_intervals = {self.interval!r} s must be a whole number of replay "
                f"periods 1/{self.replay_rate!r} s"
            )
        r2 = 1.0 / self.replay_rate / self.step
        if abs(r2 - round(r2)) > 1e-6 or round(r2) < 1:
            raise LimitError(f"step={self.step!r} s must divide the replay period 1/{self.replay_rate!r} s")
        if self.fine_time > 0:
            k = self.fine_time / self.interval
            if abs(k - round(k)) > 1e-6 or not 1 <= round(k) <= self.n_intervals:
                raise LimitError(f"fine_time={self.fine_time!r} s must be a whole number of intervals "
                                 f"horizon/n_intervals = {self.interval!r} s within the horizon")
            hf = self.fine
            for what, v in (("fine_interval", hf), ("fine_time", self.fine_time)):
                # a fine interval is a whole number of RK4 steps, or shorter than one step (then
                # it is one RK4 step of its own length)
                k = v / hf if what == "fine_time" else (v / self.step if hf >= self.step else 1.0)
                if abs(k - round(k)) > 1e-6 or round(k) < 1:
                    raise LimitError(f"{what}={v!r} s must be a whole number of "
                                     + ("fine intervals" if what == "fine_time" else
                                        f"RK4 steps {self.step!r} s (or shorter than one)"))
            check_size(self.n_total, MAX_NLP_INTERVALS, f"{self.n_total} intervals (fine and coarse)", 0,
                       LimitError, "the NLP grows with every interval (default 345)")

    @property
    def interval(self) -> float:
        """s, the coarse (uniform) interval horizon / n_intervals."""
        return self.horizon / self.n_intervals

    @property
    def substeps(self) -> int:
        """RK4 steps per coarse torque interval."""
        return int(round(self.interval / self.step))

    @property
    def fine(self) -> float:
        """s, the fine interval (``fine_interval``, or one RK4 step)."""
        return float(self.step if self.fine_interval is None else self.fine_interval)

    @property
    def coarse(self) -> "LimitSettings":
        """The coarse stage of coarse to fine: the fine part cut into coarse intervals instead
        (still integrated at ``step``). Its grid is a sub-grid of
        this one, so every coarse torque history is one of this grid's histories."""
        if self.fine_time <= 0:
            return self
        return replace(self, fine_interval=self.interval)

    @property
    def segments(self) -> tuple:
        """The grid as ((count, interval [s], RK4 steps per interval), ...), earliest first."""
        if self.fine_time <= 0:
            return ((int(self.n_intervals), self.interval, self.substeps),)
        nf = int(round(self.fine_time / self.fine))
        nc = int(self.n_intervals) - int(round(self.fine_time / self.interval))
        fine = (nf, self.fine, max(1, int(round(self.fine / self.step))))
        return (fine,) + (((nc, self.interval, self.substeps),) if nc > 0 else ())

    @property
    def n_total(self) -> int:
        """Number of torque intervals (fine and coarse)."""
        return sum(seg[0] for seg in self.segments)

    @property
    def interval_lengths(self) -> np.ndarray:
        """s, the length of every torque interval (n_total,)."""
        return np.concatenate([np.full(n, h) for n, h, _ in self.segments])

    @property
    def node_times(self) -> np.ndarray:
        """s, the n_total + 1 node times, 0 ... horizon."""
        t = np.concatenate([[0.0], np.cumsum(self.interval_lengths)])
        t[-1] = self.horizon
        return t

    @property
    def finest_interval(self) -> float:
        return min(h for _, h, _ in self.segments)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["interval"] = self.interval
        d["substeps"] = self.substeps
        d["segments"] = [{"count": n, "interval": h, "substeps": k} for n, h, k in self.segments]
        d["n_total"] = self.n_total
        return d


def command_torque_bound(params: AcrobotParams) -> float:
    """N m, the command guard's finite bound on a feed-forward torque for this model
    (:func:`atlas_balance.model.kernels.guard_command`: 100 (|d| + |e|), 1962 N m for the note's
    example): what a torque-mode controller can command at most, whatever the limits."""
    from ...model.kernels import COMMAND_TAU_PER_G

    a, b, c, d, e = params.constants
    return float(COMMAND_TAU_PER_G * (abs(d) + abs(e)))


def effective_bounds(limits: Limits, settings: LimitSettings, params: AcrobotParams | None = None) -> dict:
    """The bounds actually imposed: the limits, with the stated caps where a limit is inf. With
    ``params`` the torque cap is also at most the command guard's bound
    (:func:`command_torque_bound`), so that the optimiser is never allowed a torque the
    simulated controllers cannot have (compare runs them under exactly these bounds)."""
    tau_cap = settings.tau_cap if params is None else min(settings.tau_cap, command_torque_bound(params))
    return {
        "tau_max": min(limits.tau_max, tau_cap),
        "q2_max": min(limits.q2_max, settings.q2_cap),
        "q2d_max": min(limits.q2d_max, settings.q2d_cap),
        "q1_max": limits.q1_max,
        "q1d_max": settings.q1d_cap,
    }


# --- dynamics for casadi ------------------------------------------------------------------


def casadi_dynamics(params: AcrobotParams):
    """casadi Function f(x, tau2) -> x_dot for x = (q1, q2, q1_dot, q2_dot): eqs. 1-3 with the
    errata-1 gravity sign, G1 = d sin q1 + e sin(q1 + q2), G2 = e sin(q1 + q2)."""
    ca = _casadi()
    a, b, c, d, e = params.constants
    x = ca.SX.sym("x", 4)
    tau = ca.SX.sym("tau")
    q1, q2, w1, w2 = x[0], x[1], x[2], x[3]
    c2, s2 = ca.cos(q2), ca.sin(q2)
    m11, m12, det = inertia_terms(a, b, c, c2)
    s12 = e * ca.sin(q1 + q2)
    r1 = c * s2 * (2 * w1 * w2 + w2 * w2) - (d * ca.sin(q1) + s12)
    r2 = tau - c * s2 * w1 * w1 - s12
    xdot = ca.vertcat(w1, w2, (b * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det)
    return ca.Function("f", [x, tau], [xdot], ["x", "tau2"], ["xdot"])


def _interval_function(params: AcrobotParams, interval: float, substeps: int):
    """F(x, tau) -> (x_next, X_sub (4, substeps)) : one held-torque interval of ``interval``
    seconds, ``substeps`` classical RK4 steps."""
    ca = _casadi()
    f = casadi_dynamics(params)
    x = ca.SX.sym("x", 4)
    tau = ca.SX.sym("tau")
    h = interval / substeps
    xs = x
    subs = []
    for _ in range(substeps):
        k1 = f(xs, tau)
        k2 = f(xs + 0.5 * h * k1, tau)
        k3 = f(xs + 0.5 * h * k2, tau)
        k4 = f(xs + h * k3, tau)
        xs = xs + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        subs.append(xs)
    return ca.Function("F", [x, tau], [xs, ca.horzcat(*subs)])


# --- the optimisation -------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class LimitSolution:
    """One solve of the physical-limit NLP.

    scale: the s of x0 = base + s * direction (1 for a feasibility solve); x0 (4,);
    t (n+1,) node times [s], x (n+1, 4) node states, tau (n,) held torques [N m];
    success: IPOPT converged; return_status: IPOPT's word; iterations; bounds: imposed bounds;
    settings: horizon and tolerances; terminal_error: max |x(T)| of the NLP solution;
    solve_seconds: IPOPT's wall time; extra: how the search got there (``at_s_max``,
    ``start_scale``, ``maximisation_status``). :meth:`to_json` is the ``solver`` entry of the
    JSON reports (no trajectories).
    """

    scale: float
    x0: np.ndarray
    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    success: bool
    return_status: str
    iterations: int
    bounds: dict
    settings: dict
    terminal_error: float
    solve_seconds: float = 0.0
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {
            "scale": self.scale,
            "x0": self.x0.tolist(),
            "success": self.success,
            "return_status": self.return_status,
            "iterations": self.iterations,
            "bounds": self.bounds,
            "terminal_error": self.terminal_error,
            "max_abs_tau2": float(np.max(np.abs(self.tau))) if self.tau.size else 0.0,
            "max_abs_q2": float(np.max(np.abs(self.x[:, 1]))),
            "max_abs_q2d": float(np.max(np.abs(self.x[:, 3]))),
            "solve_seconds": self.solve_seconds,
        }


_EXTRA_IPOPT: dict = {}
_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _check_vec(name, v) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (4,):
        raise LimitError(f"{name}={v!r} must have 4 entries (q1, q2, q1_dot, q2_dot)")
    if not np.all(np.isfinite(a)):
        raise LimitError(f"{name}={v!r} must be finite")
    return a


# --- the NLP and its cache --------------------------------------------------------------------
#
# Building a solver is the expensive part (5-7 s at the default 300 x 5 grid, against 0.5-4 s
# for a solve): casadi's nlpsol generates the gradient, the constraint Jacobian and the Hessian
# of the Lagrangian, symbolically, at creation, and its options (the IPOPT iteration limit among
# them) are fixed then. A search alternates between iteration limits (feasibility solves stop
# early, the maximisation does not), so the cache is two-level: per problem (what the symbolic
# NLP depends on, see _problem_key) the NLP and the three derivative functions of its first
# solver, and per IPOPT option set a solver built around those same functions (about 1 s: no
# differentiation, the same numbers). Both levels are LRU-bounded: at the default grid a problem
# with its first solver holds about 0.7 GB and each further solver about 0.1 GB, so
# _MAX_PROBLEMS problems are kept, each with up to _MAX_SOLVERS solvers.

_MAX_PROBLEMS = 2
_MAX_SOLVERS = 4
_CACHE: OrderedDict = OrderedDict()
_BUILDS = {"problems": 0, "solvers": 0}  # how often each level was built (tests, profiling)
# nlpsol options taking a derivative function, and the name of that function in a solver
_DERIVATIVES = (("grad_f", "nlp_grad_f"), ("jac_g", "nlp_jac_g"), ("hess_lag", "nlp_hess_l"))


@dataclass(eq=False)
class _Problem:
    """One symbolic NLP: the nlpsol problem dict, the derivative functions of the first solver
    built for it (shared by the others), and its solvers by IPOPT option set (LRU order)."""

    nlp: dict
    derivatives: dict = field(default_factory=dict)
    solvers: OrderedDict = field(default_factory=OrderedDict)


def _problem_key(params: AcrobotParams, settings: LimitSettings) -> tuple:
    """What the symbolic NLP depends on: the model constants, the grid (n_intervals intervals of
    horizon / n_intervals, substeps RK4 steps each), the effort weight, and the extra IPOPT
    options (they may change which derivatives IPOPT needs). Bounds, caps, terminal tolerance,
    states and the objective's kind are solve-time inputs; ipopt_tol and max_iter key the solver."""
    return (params.constants, float(settings.horizon), settings.segments,
            float(settings.effort_weight), repr(sorted(_EXTRA_IPOPT.items())))


WARM_START = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-4, "ipopt.warm_start_bound_push": 1e-6,
              "ipopt.warm_start_mult_bound_push": 1e-6}


def _solver_options(settings: LimitSettings, warm: bool = False) -> dict:
    """IPOPT's options. ``expand`` stays off: expanding the mapped intervals into one scalar
    graph made every build cost 15 s of CPU for the same iterations (0.3 s unexpanded, each
    iteration about as fast). ``warm``: a start from a near-optimal point (coarse to fine)."""
    return {"print_time": False, "expand": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
            "ipopt.tol": settings.ipopt_tol, "ipopt.max_iter": settings.max_iter,
            "ipopt.acceptable_tol": 1e-6, "ipopt.mu_strategy": "adaptive", **(WARM_START if warm else {}),
            **_EXTRA_IPOPT}


def _build_nlp(params: AcrobotParams, settings: LimitSettings) -> dict:
    """The symbolic NLP for (params, settings), as nlpsol's problem dict.

    Decision vector w = (s, X (4 x n+1, column-major), V (n)), tau_k = tau_scale V_k.
    Parameters p = (base (4), direction (4), w_max, tau_scale).
    Constraints g = (X_0 - base - s direction, X_{k+1} - F(X_k, tau_k), X_n, q2 and q2_dot at
    every RK4 sub-step). Objective -w_max s + effort_weight mean(V^2) (mean over intervals,
    weighted by their length on a graded grid). Each segment of the grid
    (:attr:`LimitSettings.segments`) maps its own interval function over its nodes.
    """
    ca = _casadi()
    n = settings.n_total
    s = ca.MX.sym("s")
    X = ca.MX.sym("X", 4, n + 1)
    V = ca.MX.sym("V", 1, n)
    P = ca.MX.sym("p", 10)
    base, direc, wmax, tau_s = P[0:4], P[4:8], P[8], P[9]
    outs, subs, k0 = [], [], 0
    for count_k, h_k, sub_k in settings.segments:
        Fm = _interval_function(params, h_k, sub_k).map(count_k, "serial")
        xn_k, xs_k = Fm(X[:, k0:k0 + count_k], tau_s * V[:, k0:k0 + count_k])
        outs.append(xn_k)
        subs.append(xs_k)
        k0 += count_k
    Xn, Xsub = ca.horzcat(*outs), ca.horzcat(*subs)
    weights = settings.interval_lengths / settings.horizon
    g = ca.vertcat(
        X[:, 0] - base - s * direc,
        ca.vec(X[:, 1:] - Xn),
        X[:, n],
        ca.vec(Xsub[1, :]),
        ca.vec(Xsub[3, :]),
    )
    w = ca.vertcat(s, ca.vec(X), ca.vec(V))
    f = -wmax * s + settings.effort_weight * ca.dot(ca.DM(weights).T, V * V)
    return {"x": w, "p": P, "f": f, "g": g}


def _builder(params: AcrobotParams, settings: LimitSettings, warm: bool = False):
    """The IPOPT solver of the NLP for (params, settings), from the cache (see above): the
    symbolic problem and its derivatives are built once per problem, a solver once per IPOPT
    option set."""
    key = _problem_key(params, settings)
    prob = _CACHE.get(key)
    if prob is None:
        prob = _CACHE[key] = _Problem(_build_nlp(params, settings))
        _BUILDS["problems"] += 1
        while len(_CACHE) > _MAX_PROBLEMS:
            _CACHE.popitem(last=False)
    _CACHE.move_to_end(key)
    opts = _solver_options(settings, warm)
    okey = repr(sorted(opts.items()))
    solver = prob.solvers.get(okey)
    if solver is None:
        ca = _casadi()
        solver = ca.nlpsol("physical_limit", "ipopt", prob.nlp, {**opts, **prob.derivatives})
        _BUILDS["solvers"] += 1
        if not prob.derivatives:
            try:
                prob.derivatives = {opt: solver.get_function(name) for opt, name in _DERIVATIVES}
            except RuntimeError:  # a casadi without these names: every solver differentiates
                pass
        prob.solvers[okey] = solver
        while len(prob.solvers) > _MAX_SOLVERS:
            prob.solvers.popitem(last=False)
    prob.solvers.move_to_end(okey)
    return solver


def regrid(solution: LimitSolution, settings: LimitSettings):
    """A solution's node states and held torques on the grid of ``settings`` (a warm start from
    another discretisation, e.g. coarse-to-fine): states interpolated linearly in time, each
    new interval's torque the old held torque at its midpoint. Returns (x (n+1, 4), tau (n,));
    the solution's own arrays when the grids agree."""
    t_new = settings.node_times
    t_old = np.asarray(solution.t, dtype=float)
    if t_old.shape == t_new.shape and np.allclose(t_old, t_new, rtol=0, atol=1e-12):
        return solution.x, solution.tau
    tn = t_new * (t_old[-1] / t_new[-1])  # a different horizon is stretched onto this one
    x = np.column_stack([np.interp(tn, t_old, solution.x[:, i]) for i in range(4)])
    mid = 0.5 * (tn[1:] + tn[:-1])
    idx = np.clip(np.searchsorted(t_old, mid, side="right") - 1, 0, solution.tau.size - 1)
    return x, solution.tau[idx]


def _solve(params, base, direction, limits, settings, free_scale, s_max=None, guess=None, warm=False):
    """Solve the NLP. With free_scale, maximise s in [0, s_max]; else s = 1 (feasibility).
    ``warm``: IPOPT's warm-start options (:data:`WARM_START`) for a start near the optimum."""
    import time

    base = _check_vec("base state", base)
    direction = _check_vec("direction", direction)
    bnd = effective_bounds(limits, settings, params)
    n = settings.n_total
    solver = _builder(params, settings, warm)
    tau_s = bnd["tau_max"]  # torque decision variables are normalised: tau = tau_s * v

    # bounds on w
    xb = np.array([bnd["q1_max"], bnd["q2_max"], bnd["q1d_max"], bnd["q2d_max"]])
    lbx = np.concatenate([[0.0 if free_scale else 1.0], np.tile(-xb, n + 1), -np.ones(n)])
    ubx = np.concatenate([[s_max if free_scale else 1.0], np.tile(xb, n + 1), np.ones(n)])
    tt = settings.terminal_tol
    nsub = sum(count_k * sub_k for count_k, _, sub_k in settings.segments)
    lbg = np.concatenate([np.zeros(4 + 4 * n), -tt * np.ones(4), -bnd["q2_max"] * np.ones(nsub),
                          -bnd["q2d_max"] * np.ones(nsub)])
    ubg = -lbg
    ubg[: 4 + 4 * n] = 0.0
    p = np.concatenate([base, direction, [1.0 if free_scale else 0.0, tau_s]])

    # initial guess: the given solution, or a state decaying from x0 to rest with no torque
    if guess is not None:
        s0 = guess.scale if free_scale else 1.0
        xg, taug = regrid(guess, settings)
        Xg, Vg = xg.T, taug / tau_s
    else:
        s0 = 0.5 * s_max if free_scale else 1.0
        Xg = np.outer(base + s0 * direction, np.linspace(1.0, 0.0, n + 1))
        Vg = np.zeros(n)
    w0 = np.concatenate([[s0], Xg.reshape(-1, order="F"), np.clip(Vg, -1, 1)])
    w0 = np.clip(w0, lbx, ubx)
    t0 = time.perf_counter()
    sol = solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    elapsed = time.perf_counter() - t0
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    ok = bool(stats.get("success", False)) or status in _SUCCESS
    wv = np.asarray(sol["x"]).reshape(-1)
    sv = float(wv[0])
    xv = wv[1 : 1 + 4 * (n + 1)].reshape(4, n + 1, order="F").T
    tv = wv[1 + 4 * (n + 1) :] * tau_s
    return LimitSolution(
        scale=sv, x0=base + sv * direction, t=settings.node_times, x=xv,
        tau=tv, success=bool(ok), return_status=status, iterations=int(stats.get("iter_count", -1)),
        bounds=bnd, settings=settings.to_dict(), terminal_error=float(np.max(np.abs(xv[-1]))),
        solve_seconds=elapsed,
    )
