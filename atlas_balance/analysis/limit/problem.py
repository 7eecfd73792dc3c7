"""The physical-limit NLP (docs/physical-limit.md): limits and settings, the casadi model of the
dynamics, the multiple-shooting problem (:func:`_build_nlp`), its cache (:func:`_builder`) and
one IPOPT solve."""

from __future__ import annotations

import hashlib
import math
import os
import shutil
from collections import OrderedDict
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from ... import rules
from ...errors import InputError
from ...model.dynamics import inertia_terms
from ...model.limits import WaistLimitError, WaistLimits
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


class LimitValueError(LimitError, WaistLimitError):
    """A waist limit of :class:`Limits` that breaks the waist limits' rule."""


@dataclass(frozen=True)
class Limits(WaistLimits):
    """Admissible motion: the waist limits (:class:`~atlas_balance.model.limits.WaistLimits`:
    tau_max [N m], q2_max [rad], q2d_max [rad/s], inf: none) and the fall bound on |q1| [rad]."""

    q1_max: float = math.pi / 2

    error: ClassVar[type] = LimitValueError

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "q1_max", rules.FALL_BOUND(self.q1_max, "limit q1_max", LimitError))


@dataclass(frozen=True)
class LimitSettings:
    """Discretisation and solver settings of the physical-limit problem (SI). The defaults are
    the converged grid of docs/physical-limit.md, "Convergence": 0.5 ms intervals for the first
    0.1 s, then 20 ms intervals of 2 ms RK4 steps to T = 3 s (345 intervals)."""

    horizon: float = 3.0  # s: T of the terminal condition x(T) = 0
    #: equal zero-order-hold torque intervals of the horizon (the coarse grid; each a whole
    #: number of replay periods)
    n_intervals: int = 150
    #: s: the RK4 step inside the NLP and in the replay, so that the replay (the simulator's
    #: kernel at this step) integrates exactly the NLP's equations
    step: float = 2e-3
    #: s: the first fine_time (whole coarse intervals; 0: a uniform grid) is cut into intervals
    #: of fine_interval instead: the optimal torque switches early (bang-bang waist strokes)
    fine_time: float = 0.1
    #: s: whole RK4 steps, or shorter than ``step`` and then one RK4 step of its own length (the
    #: 100 rad/s stroke needs it: at 2 ms the NLP gains 0.6 % from integration error); None: step
    fine_interval: float | None = 5e-4
    tau_cap: float = 2000.0  # N m: the torque bound where tau_max is inf (stated in the results)
    q2_cap: float = 3.0  # rad: where q2_max is inf (|q2| < pi: the trunk cannot pass the leg)
    q2d_cap: float = 100.0  # rad/s: where q2d_max is inf
    q1d_cap: float = 50.0  # rad/s: a numerical box on |q1_dot|, never active in practice
    terminal_tol: float = 0.0  # max-norm tolerance on x(T) (0: equality)
    #: IPOPT's tolerance: 1e-6 agrees with 1e-9 to 1e-8 rad on the note's example at a third of
    #: the CPU time (the closed-loop replay certifies it)
    ipopt_tol: float = 1e-6
    max_iter: int = 3000  # IPOPT's iteration limit
    #: weight of the mean squared normalised torque in the objective (regularisation, too small
    #: to move the optimum measurably)
    effort_weight: float = 1e-7
    replay_rate: float = 500.0  # Hz: the replay's control rate (one 2 ms RK4 step a period)

    def __post_init__(self):
        for name in ("horizon", "step", "tau_cap", "q2_cap", "q2d_cap", "q1d_cap", "ipopt_tol",
                     "replay_rate"):
            rules.POSITIVE(getattr(self, name), f"setting {name}", LimitError)
        for name in ("n_intervals", "max_iter"):
            rules.whole_in(1)(getattr(self, name), f"setting {name}", LimitError)
        rules.NON_NEGATIVE(self.fine_time, "setting fine_time", LimitError)
        if self.fine_interval is not None:
            rules.POSITIVE(self.fine_interval, "setting fine_interval", LimitError)
        check_size(self.n_intervals, MAX_NLP_INTERVALS, f"n_intervals={self.n_intervals}", 0, LimitError,
                   "the NLP grows with every interval (default 150)")
        check_size(self.horizon / self.step, MAX_NLP_STEPS,
                   f"horizon/step = {self.horizon:g}/{self.step:g} = {count(self.horizon / self.step)} RK4 steps", 0,
                   LimitError, "the NLP grows with every step (default 1500)")
        for name in ("terminal_tol", "effort_weight"):
            rules.NON_NEGATIVE(getattr(self, name), f"setting {name}", LimitError)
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


def _xdot(ca, k, x, tau):
    """x_dot of eqs. 1-3 (errata-1 gravity sign) for casadi symbols or numbers: k = (a, b, c,
    d, e), x = (q1, q2, q1_dot, q2_dot); G1 = d sin q1 + e sin(q1 + q2), G2 = e sin(q1 + q2)."""
    a, b, c, d, e = (k[i] for i in range(5))
    q1, q2, w1, w2 = x[0], x[1], x[2], x[3]
    c2, s2 = ca.cos(q2), ca.sin(q2)
    m11, m12, det = inertia_terms(a, b, c, c2)
    s12 = e * ca.sin(q1 + q2)
    r1 = c * s2 * (2 * w1 * w2 + w2 * w2) - (d * ca.sin(q1) + s12)
    r2 = tau - c * s2 * w1 * w1 - s12
    return ca.vertcat(w1, w2, (b * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det)


def casadi_dynamics(params: AcrobotParams):
    """casadi Function f(x, tau2) -> x_dot for x = (q1, q2, q1_dot, q2_dot) of this model
    (:func:`_xdot` with its constants)."""
    ca = _casadi()
    x = ca.SX.sym("x", 4)
    tau = ca.SX.sym("tau")
    return ca.Function("f", [x, tau], [_xdot(ca, ca.DM(params.constants), x, tau)], ["x", "tau2"], ["xdot"])


def _step_function(h: float):
    """F(x, tau, k) -> x_next: one classical RK4 step of h seconds with the torque held, for the
    model constants k = (a, b, c, d, e) (symbolic, so that one NLP serves every model)."""
    ca = _casadi()
    x = ca.SX.sym("x", 4)
    tau = ca.SX.sym("tau")
    k = ca.SX.sym("k", 5)
    k1 = _xdot(ca, k, x, tau)
    k2 = _xdot(ca, k, x + 0.5 * h * k1, tau)
    k3 = _xdot(ca, k, x + 0.5 * h * k2, tau)
    k4 = _xdot(ca, k, x + h * k3, tau)
    return ca.Function("F", [x, tau, k], [x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)])


# --- the optimisation -------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class LimitSolution:
    """One solve of the physical-limit NLP; :meth:`to_json` is the ``solver`` entry of the JSON
    reports (no trajectories)."""

    scale: float  # the s of x0 = base + s * direction (1 for a feasibility solve)
    x0: np.ndarray  # (4,)
    t: np.ndarray  # (n+1,) interval node times [s]
    x: np.ndarray  # (n+1, 4) node states
    tau: np.ndarray  # (n,) held torques [N m]
    success: bool  # IPOPT converged
    return_status: str  # IPOPT's word
    iterations: int
    bounds: dict  # the bounds imposed
    settings: dict  # horizon and tolerances
    terminal_error: float  # max |x(T)| of the NLP solution
    solve_seconds: float = 0.0  # IPOPT's wall time
    extra: dict = field(default_factory=dict)  # how the search got there: at_s_max, start_scale, ...
    #: (N+1,), (N+1, 4): the state at every RK4 step node of the lifted NLP (what a warm start
    #: on another grid interpolates)
    t_steps: np.ndarray | None = None
    x_steps: np.ndarray | None = None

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


# --- the NLP, its compiled library and its cache ------------------------------------------
#
# Most of a solve is evaluating the NLP's functions (constraints, their Jacobian, the Hessian of
# the Lagrangian): in casadi's virtual machine about 70 % of an IPOPT iteration on the default
# grid. So each grid's NLP (symbolic in the model, see _build_nlp) is generated as C and compiled
# once per machine into the cache directory (:func:`nlp_cache_dir`), keyed by everything the
# code depends on (:func:`_library_key`); later processes load the library and skip the symbolic
# work (the same functions, the same iterations: tested against the virtual machine). Without a
# C compiler (``$CC``, else ``cc``), or with ATLAS_BALANCE_NLP_COMPILE=0, the same NLP runs in
# the virtual machine, about 2.5 times slower per iteration. In this process the problems are kept
# in an LRU cache (_MAX_PROBLEMS), each with its IPOPT solvers by option set (_MAX_SOLVERS): a
# search alternates between iteration limits (feasibility solves stop early, the maximisation
# does not) and warm-start options. In the virtual machine the solvers of a problem share the
# derivative functions of its first one (no second differentiation).

_MAX_PROBLEMS = 4
_MAX_SOLVERS = 4
_CACHE: OrderedDict = OrderedDict()
_BUILDS = {"problems": 0, "solvers": 0, "compiled": 0}  # how often each was built (tests, profiling)
# nlpsol options taking a derivative function, and the name of that function in a solver
_DERIVATIVES = (("grad_f", "nlp_grad_f"), ("jac_g", "nlp_jac_g"), ("hess_lag", "nlp_hess_l"))
# the functions IPOPT calls, generated into the library next to the NLP itself ("nlp")
_LIBRARY_FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_grad", "nlp_jac_g", "nlp_hess_l")
COMPILE_ENV = "ATLAS_BALANCE_NLP_COMPILE"
CACHE_ENV = "ATLAS_BALANCE_CACHE"
COMPILE_FLAGS = ("-O1", "-fPIC", "-shared")
_NO_LIBRARY: set = set()  # keys whose compilation failed in this process (not retried)


@dataclass(eq=False)
class _Problem:
    """One NLP: the compiled library's path, or the nlpsol problem dict and the derivative
    functions of its first solver (shared by the others); its solvers by IPOPT option set
    (LRU order)."""

    library: str | None
    nlp: dict | None
    derivatives: dict = field(default_factory=dict)
    solvers: OrderedDict = field(default_factory=OrderedDict)


def _problem_key(settings: LimitSettings) -> tuple:
    """What the NLP depends on: the grid (its segments, the horizon), the effort weight, and
    the extra IPOPT options (they may change which derivatives IPOPT needs). The model, bounds,
    caps, terminal tolerance, states and the objective's kind are solve-time inputs; ipopt_tol
    and max_iter key the solver."""
    return (float(settings.horizon), settings.segments, float(settings.effort_weight),
            repr(sorted(_EXTRA_IPOPT.items())))


def nlp_cache_dir() -> Path:
    """Where compiled NLP libraries are kept: $ATLAS_BALANCE_CACHE/nlp, else
    $XDG_CACHE_HOME/atlas-balance/nlp, else ~/.cache/atlas-balance/nlp."""
    root = os.environ.get(CACHE_ENV)
    if not root:
        root = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
                            "atlas-balance")
    return Path(root) / "nlp"


def _compiler() -> str | None:
    """The C compiler for the NLP library, or None (none found, or compilation switched off)."""
    if os.environ.get(COMPILE_ENV, "1").strip().lower() in ("0", "no", "false", "off"):
        return None
    return shutil.which(os.environ.get("CC") or "cc")


def _library_key(settings: LimitSettings) -> str:
    """Hash of everything the generated code depends on: this module's source (the NLP's
    formulation), casadi's version, the problem key, the compiler flags and the platform."""
    import platform

    ca = _casadi()
    h = hashlib.sha256()
    for part in (Path(__file__).read_bytes(), ca.__version__.encode(), repr(_problem_key(settings)).encode(),
                 repr(COMPILE_FLAGS).encode(), platform.machine().encode(), platform.system().encode()):
        h.update(part)
        h.update(b"\0")
    return h.hexdigest()[:20]


def compiled_library(settings: LimitSettings, progress=None) -> str | None:
    """Path of the compiled NLP library of this grid, compiling it first if it is not in the
    cache (``progress(message)`` is told, since that takes some seconds); None when the NLP
    runs in casadi's virtual machine (no compiler, ATLAS_BALANCE_NLP_COMPILE=0, or the
    compilation failed: then ``progress`` hears why)."""
    cc = _compiler()
    if cc is None:
        return None
    key = _library_key(settings)
    if key in _NO_LIBRARY:
        return None
    folder = nlp_cache_dir()
    path = folder / f"nlp_{key}.so"
    if path.is_file():
        return str(path)
    import subprocess
    import tempfile
    import time

    ca = _casadi()
    t0 = time.perf_counter()
    if progress is not None:
        progress(f"compiling the NLP of this grid ({settings.n_total} intervals) with {cc} into {folder} "
                 "(once per machine and grid)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        solver = ca.nlpsol("physical_limit", "ipopt", _build_nlp(settings), _solver_options(settings))
        cg = ca.CodeGenerator("nlp_library", {"with_header": False})
        cg.add(solver.oracle())
        for name in _LIBRARY_FUNCTIONS:
            cg.add(solver.get_function(name))
        with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
            src, out = os.path.join(tmp, "nlp.c"), os.path.join(tmp, "nlp.so")
            with open(src, "w") as fh:
                fh.write(cg.dump())
            r = subprocess.run([cc, *COMPILE_FLAGS, src, "-o", out, "-lm"], capture_output=True, text=True)
            if r.returncode != 0:
                raise OSError(f"{cc} exited with {r.returncode}: {r.stderr.strip()[-300:]}")
            os.replace(out, path)  # atomic: a concurrent process sees the whole library or none
    except (OSError, RuntimeError) as exc:
        _NO_LIBRARY.add(key)
        if progress is not None:
            progress(f"could not compile the NLP ({exc}); it runs in casadi's virtual machine, about 2.5 times "
                     "slower")
        return None
    _BUILDS["compiled"] += 1
    if progress is not None:
        progress(f"  compiled in {time.perf_counter() - t0:.1f} s")
    return str(path)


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


def step_index(settings: LimitSettings) -> np.ndarray:
    """For every RK4 step of the grid, the torque interval it belongs to (N,)."""
    return np.concatenate([np.repeat(np.arange(count_k), sub_k) + k0 for (count_k, _, sub_k), k0 in
                           zip(settings.segments, np.cumsum([0] + [c for c, _, _ in settings.segments])[:-1])])


def step_times(settings: LimitSettings) -> np.ndarray:
    """s, the N + 1 RK4 step nodes 0 ... horizon."""
    h = np.concatenate([np.full(count_k * sub_k, h_k / sub_k) for count_k, h_k, sub_k in settings.segments])
    t = np.concatenate([[0.0], np.cumsum(h)])
    t[-1] = settings.horizon
    return t


def interval_nodes(settings: LimitSettings) -> np.ndarray:
    """Index of every torque-interval node among the step nodes (n + 1,)."""
    return np.concatenate([[0], np.cumsum(np.concatenate([np.full(c, k) for c, _, k in settings.segments]))])


def _build_nlp(settings: LimitSettings) -> dict:
    """The symbolic NLP for a grid as nlpsol's problem dict; the model is a parameter, so one NLP
    (and one compiled library) serves every model. Every RK4 step is a shooting node (the lifted
    form: each generated function is one step, quick to compile, :func:`compiled_library`).
    w = (s, X (4 x N+1, column-major), V (n)), tau_k = tau_scale V_k held over interval k's steps;
    p = (base (4), direction (4), w_max, tau_scale, a, b, c, d, e); g = (X_0 - base - s direction,
    X_{j+1} - f_h(X_j, tau_k(j)), X_N); the waist limits bound the node states. Objective
    -w_max s + effort_weight mean(V^2) (weighted by interval length on a graded grid)."""
    ca = _casadi()
    n = settings.n_total
    idx = step_index(settings)
    N = idx.size
    s = ca.MX.sym("s")
    X = ca.MX.sym("X", 4, N + 1)
    V = ca.MX.sym("V", 1, n)
    P = ca.MX.sym("p", 15)
    base, direc, wmax, tau_s, consts = P[0:4], P[4:8], P[8], P[9], P[10:15]
    E = ca.DM.zeros(n, N)
    for j, k in enumerate(idx):
        E[int(k), j] = 1.0
    E = ca.sparsify(E)
    T = tau_s * ca.mtimes(V, E)
    outs, j0 = [], 0
    for count_k, h_k, sub_k in settings.segments:
        m = count_k * sub_k
        Fm = _step_function(h_k / sub_k).map(m, "serial")
        outs.append(Fm(X[:, j0:j0 + m], T[:, j0:j0 + m], ca.repmat(consts, 1, m)))
        j0 += m
    Xn = ca.horzcat(*outs)
    weights = settings.interval_lengths / settings.horizon
    g = ca.vertcat(
        X[:, 0] - base - s * direc,
        ca.vec(X[:, 1:] - Xn),
        X[:, N],
    )
    w = ca.vertcat(s, ca.vec(X), ca.vec(V))
    f = -wmax * s + settings.effort_weight * ca.dot(ca.DM(weights).T, V * V)
    return {"x": w, "p": P, "f": f, "g": g}


def prepare_nlp(settings: LimitSettings, progress=None) -> None:
    """Compile (or find in the cache) the libraries a search on ``settings`` uses: its grid
    and, coarse to fine, its coarse grid. Called in the parent before worker processes start,
    so that they load the libraries instead of compiling them, and so that ``progress`` hears
    of the compilation."""
    grids = [settings.coarse, settings] if settings.fine_time > 0 else [settings]
    for grid in grids:
        compiled_library(grid, progress)


def _builder(settings: LimitSettings, warm: bool = False, progress=None):
    """The IPOPT solver of the NLP for ``settings``, from the cache (see above): the compiled
    library (or the symbolic problem) once per problem, a solver once per IPOPT option set."""
    key = _problem_key(settings)
    prob = _CACHE.get(key)
    if prob is None:
        lib = compiled_library(settings, progress)
        prob = _CACHE[key] = _Problem(lib, None if lib else _build_nlp(settings))
        _BUILDS["problems"] += 1
        while len(_CACHE) > _MAX_PROBLEMS:
            _CACHE.popitem(last=False)
    _CACHE.move_to_end(key)
    opts = _solver_options(settings, warm)
    okey = repr(sorted(opts.items()))
    solver = prob.solvers.get(okey)
    if solver is None:
        ca = _casadi()
        if prob.library is not None:
            solver = ca.nlpsol("physical_limit", "ipopt", prob.library, opts)
        else:
            solver = ca.nlpsol("physical_limit", "ipopt", prob.nlp, {**opts, **prob.derivatives})
            if not prob.derivatives:
                try:
                    prob.derivatives = {opt: solver.get_function(name) for opt, name in _DERIVATIVES}
                except RuntimeError:  # a casadi without these names: every solver differentiates
                    pass
        _BUILDS["solvers"] += 1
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
    solver = _builder(settings, warm)
    tau_s = bnd["tau_max"]  # torque decision variables are normalised: tau = tau_s * v

    # bounds on w: every step node is boxed (the waist limits at every RK4 step)
    N = step_index(settings).size
    xb = np.array([bnd["q1_max"], bnd["q2_max"], bnd["q1d_max"], bnd["q2d_max"]])
    lbx = np.concatenate([[0.0 if free_scale else 1.0], np.tile(-xb, N + 1), -np.ones(n)])
    ubx = np.concatenate([[s_max if free_scale else 1.0], np.tile(xb, N + 1), np.ones(n)])
    tt = settings.terminal_tol
    lbg = np.concatenate([np.zeros(4 + 4 * N), -tt * np.ones(4)])
    ubg = -lbg
    p = np.concatenate([base, direction, [1.0 if free_scale else 0.0, tau_s], params.constants])

    # initial guess: the given solution, or a state decaying from x0 to rest with no torque
    ts = step_times(settings)
    if guess is not None:
        s0 = guess.scale if free_scale else 1.0
        _, taug = regrid(guess, settings)
        tg, xgs = (guess.t_steps, guess.x_steps) if guess.x_steps is not None else (guess.t, guess.x)
        tn = ts * (tg[-1] / ts[-1])
        Xg = np.vstack([np.interp(tn, tg, xgs[:, i]) for i in range(4)])
        Vg = taug / tau_s
    else:
        s0 = 0.5 * s_max if free_scale else 1.0
        Xg = np.outer(base + s0 * direction, np.linspace(1.0, 0.0, N + 1))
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
    xs = wv[1 : 1 + 4 * (N + 1)].reshape(4, N + 1, order="F").T
    xv = xs[interval_nodes(settings)]
    tv = wv[1 + 4 * (N + 1) :] * tau_s
    return LimitSolution(
        scale=sv, x0=base + sv * direction, t=settings.node_times, x=xv,
        tau=tv, success=bool(ok), return_status=status, iterations=int(stats.get("iter_count", -1)),
        bounds=bnd, settings=settings.to_dict(), terminal_error=float(np.max(np.abs(xv[-1]))),
        solve_seconds=elapsed, t_steps=ts, x_steps=xs,
    )
