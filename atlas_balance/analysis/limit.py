"""The physical limit of balance recovery by trajectory optimisation (docs/physical-limit.md).

A state x0 = (q1, q2, q1_dot, q2_dot) is *physically recoverable* when some admissible waist
torque history brings the acrobot to rest upright:

    find tau2(t), t in [0, T]   such that   x(0) = x0,  x(T) = 0,
    |tau2| <= tau_max,  |q2| <= q2_max,  |q2_dot| <= q2d_max,  |q1| <= q1_max (< pi/2)

with the true nonlinear dynamics (eqs. 1-3, gravity sign of errata 1). The problem is solved by
multiple shooting with casadi and IPOPT: the torque is piecewise constant (zero-order hold) on
``n_intervals`` equal intervals of the horizon T, each integrated by ``substeps`` classical
RK4 steps; the path limits are imposed at every RK4 sub-step. The largest lean is found in one
solve by making the scale s of x0 = base + s * direction a decision variable and maximising it.

Every solution can be *replayed*: :func:`replay` integrates the same held torques with the
package's compiled plant kernels (:func:`atlas_balance.model.kernels.advance`, the simulator's
RK4 at its control and physics rates) and reports the end state and the limits along the way.

casadi is an optional extra (``pip install atlas-balance[optimize]``); it is imported only
inside the functions that solve.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from ..errors import InputError
from ..model.params import AcrobotParams

STATE_NAMES = ("q1", "q2", "q1d", "q2d")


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
    n_intervals:  number of zero-order-hold torque intervals (interval T/n must be a whole
                  number of replay control periods).
    step:         s, the classical RK4 step inside the NLP *and* in the replay (the replay runs
                  the simulator's kernel at control rate ``replay_rate`` with physics step
                  ``step``), so that the replay integrates exactly the NLP's equations.
    tau_cap:      N m, torque bound used when tau_max is inf (stated in the results).
    q2_cap:       rad, waist bound used when q2_max is inf (|q2| < pi: the trunk cannot pass
                  through the leg).
    q2d_cap:      rad/s, waist-rate bound used when q2d_max is inf.
    q1d_cap:      rad/s, a box on |q1_dot| (numerical only; never active in practice).
    terminal_tol: max-norm tolerance on x(T) (0: equality).
    ipopt_tol:    IPOPT convergence tolerance; max_iter: IPOPT iteration limit.
    effort_weight: weight of the mean squared normalised torque added to the objective
                  (regularisation; small enough not to move the optimum measurably).
    replay_rate:  Hz, control rate of the replay (500 Hz with one 2 ms RK4 step per period: the
                  simulator's kernel run at the NLP's step).
    """

    horizon: float = 3.0
    n_intervals: int = 300
    step: float = 2e-3
    tau_cap: float = 2000.0
    q2_cap: float = 3.0
    q2d_cap: float = 100.0
    q1d_cap: float = 50.0
    terminal_tol: float = 0.0
    ipopt_tol: float = 1e-9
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

    @property
    def interval(self) -> float:
        return self.horizon / self.n_intervals

    @property
    def substeps(self) -> int:
        """RK4 steps per torque interval."""
        return int(round(self.interval / self.step))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["interval"] = self.interval
        d["substeps"] = self.substeps
        return d


def effective_bounds(limits: Limits, settings: LimitSettings) -> dict:
    """The bounds actually imposed: the limits, with the stated caps where a limit is inf."""
    return {
        "tau_max": min(limits.tau_max, settings.tau_cap),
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
    m11 = a + b + 2 * c * c2
    m12 = b + c * c2
    det = m11 * b - m12 * m12
    s12 = e * ca.sin(q1 + q2)
    r1 = c * s2 * (2 * w1 * w2 + w2 * w2) - (d * ca.sin(q1) + s12)
    r2 = tau - c * s2 * w1 * w1 - s12
    xdot = ca.vertcat(w1, w2, (b * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det)
    return ca.Function("f", [x, tau], [xdot], ["x", "tau2"], ["xdot"])


def _interval_function(params: AcrobotParams, settings: LimitSettings):
    """F(x, tau) -> (x_next, X_sub (4, substeps)) : one held-torque interval, RK4 sub-steps."""
    ca = _casadi()
    f = casadi_dynamics(params)
    x = ca.SX.sym("x", 4)
    tau = ca.SX.sym("tau")
    h = settings.interval / settings.substeps
    xs = x
    subs = []
    for _ in range(settings.substeps):
        k1 = f(xs, tau)
        k2 = f(xs + 0.5 * h * k1, tau)
        k3 = f(xs + 0.5 * h * k2, tau)
        k4 = f(xs + h * k3, tau)
        xs = xs + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        subs.append(xs)
    return ca.Function("F", [x, tau], [xs, ca.horzcat(*subs)])


# --- the optimisation -------------------------------------------------------------------------


@dataclass
class LimitSolution:
    """One solve of the physical-limit NLP.

    scale: the s of x0 = base + s * direction (1 for a feasibility solve); x0 (4,);
    t (n+1,) node times [s], x (n+1, 4) node states, tau (n,) held torques [N m];
    success: IPOPT converged; return_status: IPOPT's word; iterations; bounds: imposed bounds;
    settings: horizon and tolerances; terminal_error: max |x(T)| of the NLP solution.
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

    def summary(self) -> dict:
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


_PRINT_TIME = False
_EXTRA_IPOPT: dict = {}
_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _check_vec(name, v) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (4,):
        raise LimitError(f"{name}={v!r} must have 4 entries (q1, q2, q1_dot, q2_dot)")
    if not np.all(np.isfinite(a)):
        raise LimitError(f"{name}={v!r} must be finite")
    return a


_BUILD_CACHE: dict = {}


def _builder(params: AcrobotParams, settings: LimitSettings):
    """The NLP solver for (params, settings), built once and cached (limits, states and the
    objective's kind are solve-time inputs).

    Decision vector w = (s, X (4 x n+1, column-major), V (n)), tau_k = tau_scale V_k.
    Parameters p = (base (4), direction (4), w_max, tau_scale).
    Constraints g = (X_0 - base - s direction, X_{k+1} - F(X_k, tau_k), X_n, q2 and q2_dot at
    every RK4 sub-step).
    """
    key = (params.constants, tuple(sorted(settings.to_dict().items())))
    if key in _BUILD_CACHE:
        return _BUILD_CACHE[key]
    ca = _casadi()
    n = settings.n_intervals
    F = _interval_function(params, settings)
    Fm = F.map(n, "serial")
    s = ca.MX.sym("s")
    X = ca.MX.sym("X", 4, n + 1)
    V = ca.MX.sym("V", 1, n)
    P = ca.MX.sym("p", 10)
    base, direc, wmax, tau_s = P[0:4], P[4:8], P[8], P[9]
    Xn, Xsub = Fm(X[:, :n], tau_s * V)
    g = ca.vertcat(
        X[:, 0] - base - s * direc,
        ca.vec(X[:, 1:] - Xn),
        X[:, n],
        ca.vec(Xsub[1, :]),
        ca.vec(Xsub[3, :]),
    )
    w = ca.vertcat(s, ca.vec(X), ca.vec(V))
    f = -wmax * s + settings.effort_weight * ca.sumsqr(V) / n
    solver = ca.nlpsol(
        "physical_limit", "ipopt", {"x": w, "p": P, "f": f, "g": g},
        {"print_time": _PRINT_TIME, "expand": True, "ipopt.print_level": 0, "ipopt.sb": "yes",
         "ipopt.tol": settings.ipopt_tol, "ipopt.max_iter": settings.max_iter,
         "ipopt.acceptable_tol": 1e-6, "ipopt.mu_strategy": "adaptive", **_EXTRA_IPOPT},
    )
    _BUILD_CACHE.clear()  # keep one problem in memory
    _BUILD_CACHE[key] = solver
    return solver


def _solve(params, base, direction, limits, settings, free_scale, s_max=None, guess=None):
    """Solve the NLP. With free_scale, maximise s in [0, s_max]; else s = 1 (feasibility)."""
    import time

    base = _check_vec("base state", base)
    direction = _check_vec("direction", direction)
    bnd = effective_bounds(limits, settings)
    n, ns = settings.n_intervals, settings.substeps
    solver = _builder(params, settings)
    tau_s = bnd["tau_max"]  # torque decision variables are normalised: tau = tau_s * v

    # bounds on w
    xb = np.array([bnd["q1_max"], bnd["q2_max"], bnd["q1d_max"], bnd["q2d_max"]])
    lbx = np.concatenate([[0.0 if free_scale else 1.0], np.tile(-xb, n + 1), -np.ones(n)])
    ubx = np.concatenate([[s_max if free_scale else 1.0], np.tile(xb, n + 1), np.ones(n)])
    tt = settings.terminal_tol
    nsub = n * ns
    lbg = np.concatenate([np.zeros(4 + 4 * n), -tt * np.ones(4), -bnd["q2_max"] * np.ones(nsub),
                          -bnd["q2d_max"] * np.ones(nsub)])
    ubg = -lbg
    ubg[: 4 + 4 * n] = 0.0
    p = np.concatenate([base, direction, [1.0 if free_scale else 0.0, tau_s]])

    # initial guess: the given solution, or a state decaying from x0 to rest with no torque
    if guess is not None:
        s0 = guess.scale if free_scale else 1.0
        Xg, Vg = guess.x.T, guess.tau / tau_s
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
        scale=sv, x0=base + sv * direction, t=np.linspace(0.0, settings.horizon, n + 1), x=xv,
        tau=tv, success=bool(ok), return_status=status, iterations=int(stats.get("iter_count", -1)),
        bounds=bnd, settings=settings.to_dict(), terminal_error=float(np.max(np.abs(xv[-1]))),
        solve_seconds=elapsed,
    )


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
    from .capture import capture_constants, unstable_mode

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


# --- replay with the package's simulator kernels -------------------------------------------


@dataclass
class ReplayResult:
    """The held torques integrated by the package's plant kernels at the replay rate.

    t (m,), x (m, 4): states at the replay control instants; final_state; max_abs_q1/q2/q2d and
    max_abs_tau2 along the run; ok: ends within ``tol`` of upright (max-norm) with the limits
    respected to within ``limit_tol`` (relative)."""

    t: np.ndarray
    x: np.ndarray
    final_state: np.ndarray
    final_error: float
    max_abs_q1: float
    max_abs_q2: float
    max_abs_q2d: float
    max_abs_tau2: float
    within_limits: bool
    ok: bool

    def summary(self) -> dict:
        return {
            "final_state": self.final_state.tolist(), "final_error": self.final_error,
            "max_abs_q1": self.max_abs_q1, "max_abs_q2": self.max_abs_q2,
            "max_abs_q2d": self.max_abs_q2d, "max_abs_tau2": self.max_abs_tau2,
            "within_limits": self.within_limits, "ok": self.ok,
        }


def replay(
    params: AcrobotParams,
    solution: LimitSolution,
    limits: Limits | None = None,
    tol: float = 1e-2,
    limit_tol: float = 1e-3,
    plant_params: AcrobotParams | None = None,
) -> ReplayResult:
    """Replay ``solution.tau`` (zero-order hold on its intervals) from ``solution.x0`` with the
    simulator's compiled RK4 (:func:`atlas_balance.model.kernels.advance`) at the simulator's
    control rate and physics step, using the plant vector of :class:`SimulationOptions`.

    Upright is unstable, so an open-loop replay drifts from the NLP's nodes as exp(omega t)
    times the integration mismatch; over the default 3 s horizon that stays far below ``tol``.
    """
    from ..model.kernels import advance, command_vector
    from ..simulation import SimulationOptions

    limits = limits or Limits()
    st = solution.settings
    rate = float(st.get("replay_rate", 1000.0))
    step = float(st.get("step", 1e-3))
    nsub = int(round(1.0 / rate / step))
    opts = SimulationOptions(control_rate=rate, physics_dt=step,
                             tau_max=min(limits.tau_max, float(np.max(np.abs(solution.tau))) * 1.01 + 1e-9))
    plant = opts.plant(plant_params or params)
    per = int(round(float(st["interval"]) * rate))
    n = solution.tau.size
    m = n * per
    xs = np.zeros((m + 1, 4))
    s = np.array(solution.x0, dtype=float)
    xs[0] = s
    cmd = command_vector()
    max_tau = 0.0
    k = 0
    for i in range(n):
        cmd[0] = solution.tau[i]
        for _ in range(per):
            max_tau = max(max_tau, advance(plant, cmd, s, opts.step, nsub))
            k += 1
            xs[k] = s
    fin = xs[-1].copy()
    mq1, mq2, mq2d = (float(np.max(np.abs(xs[:, i]))) for i in (0, 1, 3))

    def within(v, lim):
        return (not math.isfinite(lim)) or v <= lim * (1 + limit_tol) + 1e-12

    wl = (within(mq2, limits.q2_max) and within(mq2d, limits.q2d_max) and within(max_tau, limits.tau_max)
          and mq1 < limits.q1_max)
    err = float(np.max(np.abs(fin))) if np.all(np.isfinite(fin)) else math.inf
    return ReplayResult(
        t=np.arange(m + 1) / rate, x=xs, final_state=fin, final_error=err, max_abs_q1=mq1,
        max_abs_q2=mq2, max_abs_q2d=mq2d, max_abs_tau2=max_tau, within_limits=bool(wl),
        ok=bool(wl and err <= tol),
    )


# --- the lean at rest and the boundary on a slice ------------------------------------------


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
    from .capture import capture_constants, capture_lean_bound

    limits = limits or Limits()
    settings = settings or LimitSettings()
    out = {}
    for key, sign in (("positive", 1.0), ("negative", -1.0)):
        sol = max_recoverable_scale(params, (sign, 0.0, 0.0, 0.0), limits, settings)
        out[key] = sol
    from ..model.gravity import linearized_gravity_model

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


def _slice_index(axis: str) -> int:
    if axis not in STATE_NAMES:
        raise LimitError(f"slice axis {axis!r} is not one of {', '.join(STATE_NAMES)}")
    return STATE_NAMES.index(axis)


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
) -> dict:
    """Boundary of the physically recoverable set on a 2-D slice, along ``n_rays`` rays from the
    slice's origin (the fixed state with zeros on ``axes``).

    Ray j has angle theta_j = 2 pi j / n_rays in the slice scaled by ``scales`` = (sa, sb)
    (default: 0.1 rad for angles, 0.5 rad/s for rates), i.e. direction (sa cos, sb sin).
    ``box`` = ((a_lo, a_hi), (b_lo, b_hi)) clips the rays to a region of interest (e.g. the
    plotted slice): a ray that is still recoverable at the box edge ends there, flagged in
    ``clipped``.  Returns {"axes", "fixed", "angles", "scales", "radius" (s of each ray, nan
    where the solve failed), "points" (n_rays, 2) in slice units, "success", "clipped"}.
    With ``refine`` > 0, up to that many extra rays are added, each halving the angle between
    the two neighbouring rays whose radii differ most (ratio > ``refine_ratio``): thin regions
    such as the capture strip of a limited waist are otherwise cut by the polygon's chords.
    About one to three NLP solves per ray.
    """
    limits = limits or Limits()
    settings = settings or LimitSettings()
    if len(axes) != 2 or axes[0] == axes[1]:
        raise LimitError(f"axes={axes!r} must name two different state variables")
    ia, ib = _slice_index(axes[0]), _slice_index(axes[1])
    if not (isinstance(n_rays, (int, np.integer)) and n_rays >= 3):
        raise LimitError(f"n_rays={n_rays!r} must be a whole number >= 3")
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
    state = {"prev": None, "done": 0}
    total = n_rays + refine

    def ray(th):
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
        sol = max_recoverable_scale(params, d, limits, settings, base=base, s_max=s_max,
                                    s_hint=min(hint, 0.5 * s_max), try_s_max=edge_first,
                                    feasibility_max_iter=150, guess=state["prev"])
        state["done"] += 1
        if progress is not None:
            progress(state["done"], total)
        if not sol.success:
            return (th, False, math.nan, False, (math.nan, math.nan))
        state["prev"] = sol
        clip = bool(sol.extra.get("at_s_max")) or sol.scale >= s_max * (1 - 1e-6)
        return (th, True, sol.scale, clip, (base[ia] + sol.scale * d[ia], base[ib] + sol.scale * d[ib]))

    rays = [ray(th) for th in 2 * np.pi * np.arange(n_rays) / n_rays]
    for _ in range(refine):
        # split the widest radius contrast between neighbouring rays (the chord of the star
        # polygon cuts the region there); failed rays count as radius 0
        best, worst = None, refine_ratio
        for j in range(len(rays)):
            r1, r2 = rays[j], rays[(j + 1) % len(rays)]
            gap = (r2[0] - r1[0]) % (2 * np.pi)
            if gap < 2 * np.pi / (8 * n_rays):
                continue
            a1 = r1[2] if r1[1] else 0.0
            a2 = r2[2] if r2[1] else 0.0
            ratio = max(a1, a2) / max(min(a1, a2), 1e-12)
            if ratio > worst:
                best, worst = j, ratio
        if best is None:
            break
        r1 = rays[best]
        th = r1[0] + 0.5 * ((rays[(best + 1) % len(rays)][0] - r1[0]) % (2 * np.pi))
        rays.insert(best + 1, ray(th % (2 * np.pi)))
        rays.sort(key=lambda r: r[0])
    theta = np.array([r[0] for r in rays])
    ok = np.array([r[1] for r in rays], dtype=bool)
    radius = np.array([r[2] for r in rays], dtype=float)
    clipped = np.array([r[3] for r in rays], dtype=bool)
    pts = np.array([r[4] for r in rays], dtype=float)
    return {"axes": tuple(axes), "fixed": fixed, "angles": theta, "scales": tuple(scales),
            "radius": radius, "points": pts, "success": ok, "clipped": clipped}


def inside_boundary(boundary: dict, a, b) -> np.ndarray:
    """Whether slice points (a, b) lie inside the star polygon through the boundary points of
    :func:`limit_boundary_on_slice` (straight edges between neighbouring rays; a failed ray
    counts as a vertex at the slice origin)."""
    ia, ib = (_slice_index(x) for x in boundary["axes"])
    base = np.zeros(4)
    for k, v in boundary["fixed"].items():
        base[_slice_index(k)] = v
    pts = np.array(boundary["points"], dtype=float)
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
