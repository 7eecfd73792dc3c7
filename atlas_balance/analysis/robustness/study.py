"""The robustness study (docs/robustness.md): the test states under each family of
:mod:`.families` on its own and under all of them at random. With every factor at its zero
level the runs are the nominal runs (same options and controller, the parameters scaled by
1.0): the zero level reproduces plain :func:`atlas_balance.simulate` bit for bit."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ...controllers import get, spec_of
from ...controllers.base import describe_controller
from ...model.params import AcrobotParams
from ...simulation.batch import BatchResult, simulate_batch
from ...simulation.simulate import SimulationOptions
from ... import rules
from ...sizes import BYTES_PER_ROBUSTNESS_RUN, MAX_ROBUSTNESS_RUNS, check_size, count
from .._controller import resolve_controller
from .families import (
    FAMILIES, Condition, Family, RobustnessError, SensorNoise, StudyContext, family, first_below, levels_keys,
)


# --------------------------------------------------------------------------------------------
# running many states
# --------------------------------------------------------------------------------------------
def run_states(params: AcrobotParams, controller, states, duration: float,
               options: SimulationOptions | None = None, plant_params: AcrobotParams | None = None,
               workers: int = 1) -> BatchResult:
    """Simulate every row of ``states`` (N, 4) through :func:`simulate_batch` (run i is seeded
    ``options.seed + i``); its :class:`BatchResult` (status, success, upright, settle_time,
    max_abs_q2, max_abs_tau2, ...)."""
    options = options or SimulationOptions()
    X = np.atleast_2d(np.asarray(states, dtype=float))
    return simulate_batch(params, controller, X, duration, options, plant_params, workers=workers)


def _json(obj) -> dict:
    """The fields of a flat result dataclass, in order."""
    return {f.name: getattr(obj, f.name) for f in fields(obj)}


@dataclass(frozen=True)
class RunSummary:
    """success_rate (status balanced), upright_rate (balanced or unsettled: neither fell, hit a
    joint limit nor diverged), n_success of n runs, median/mean settle time of the successes
    [s], status_counts (status -> number of runs, in order of first appearance)."""

    success_rate: float
    upright_rate: float
    n_success: int
    n: int
    median_settle_time: float
    mean_settle_time: float
    status_counts: dict

    def to_json(self) -> dict:
        return _json(self)


def summarize_runs(runs: BatchResult) -> RunSummary:
    """The :class:`RunSummary` of a batch of runs."""
    succ = np.asarray(runs.success, bool)
    upright = np.asarray(runs.upright, bool)
    st = np.asarray(runs.settle_time, float)[succ]
    counts: dict[str, int] = {}
    for s in runs.status:
        counts[str(s)] = counts.get(str(s), 0) + 1
    return RunSummary(
        success_rate=float(succ.mean()) if succ.size else math.nan,
        upright_rate=float(upright.mean()) if upright.size else math.nan,
        n_success=int(succ.sum()),
        n=int(succ.size),
        median_settle_time=float(np.median(st)) if st.size else math.nan,
        mean_settle_time=float(np.mean(st)) if st.size else math.nan,
        status_counts=counts,
    )


@dataclass(frozen=True)
class ConditionRuns(RunSummary):
    """The summary of one condition's runs with each test state's status and settle time."""

    statuses: list
    settle_times: list

    @classmethod
    def of(cls, runs: BatchResult, **more) -> "ConditionRuns":
        return cls(**_json(summarize_runs(runs)), statuses=runs.status.tolist(),
                   settle_times=runs.settle_time.tolist(), **more)


@dataclass(frozen=True)
class NominalRuns(ConditionRuns):
    """The nominal condition's runs, with each test state's peak |tau2| [N m] and |q2| [rad]."""

    max_abs_tau2: list
    max_abs_q2: list

    @classmethod
    def of(cls, runs: BatchResult) -> "NominalRuns":
        return super().of(runs, max_abs_tau2=runs.max_abs_tau2.tolist(), max_abs_q2=runs.max_abs_q2.tolist())


@dataclass(frozen=True)
class FactorSweep:
    """One factor swept on its own: its unit, zero level, the levels run (report units) and the
    runs at each; ``extras``: what its family adds (``delay_periods``; ``peak_fraction`` of the
    torque limit; ``omega_bw``, ``kp``, ``kv``, ``nominal_omega_bw``, ``nominal_zeta``,
    ``J_eff`` of the servo bandwidth)."""

    unit: str
    zero_level: float
    levels: list
    runs: list  # of ConditionRuns, one per level
    extras: dict = field(default_factory=dict)

    @property
    def success_rate(self) -> list:
        return [r.success_rate for r in self.runs]

    @property
    def upright_rate(self) -> list:
        return [r.upright_rate for r in self.runs]

    @property
    def median_settle_time(self) -> list:
        return [r.median_settle_time for r in self.runs]

    def to_json(self) -> dict:
        return {"unit": self.unit, "zero_level": self.zero_level, "levels": self.levels,
                "success_rate": self.success_rate, "upright_rate": self.upright_rate,
                "median_settle_time": self.median_settle_time, "runs": [r.to_json() for r in self.runs],
                **self.extras}


@dataclass(frozen=True)
class MonteCarlo:
    """The Monte Carlo part: ``samples`` conditions at ``scale``, the range of each factor; with
    samples: success and upright rates over all runs, median settle time of the successes, the
    fraction of samples with every state recovered, each sample's success rate and draws
    (factor -> level), and each factor's correlation with the per-sample success rate."""

    samples: int
    scale: float
    ranges: dict
    success_rate: float | None = None
    upright_rate: float | None = None
    median_settle_time: float | None = None
    fraction_all_recovered: float | None = None
    sample_success_rate: list = field(default_factory=list)
    draws: list = field(default_factory=list)
    correlation_with_success: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        out = {"samples": self.samples, "scale": self.scale, "ranges": {k: list(v) for k, v in self.ranges.items()},
               "torque_limit_note": "range is of r = nominal peak torque / torque limit"}
        if self.samples:
            out.update({
                "success_rate": self.success_rate, "upright_rate": self.upright_rate,
                "median_settle_time": self.median_settle_time, "fraction_all_recovered": self.fraction_all_recovered,
                "sample_success_rate": self.sample_success_rate, "draws": self.draws,
                "correlation_with_success": self.correlation_with_success,
            })
        return out


#: the factors whose first level below 50 % success the headline reports, in its order
_HEADLINE_FACTORS = ("delay", "angle_noise", "rate_noise", "coulomb", "viscous", "torque_limit", "servo_bandwidth")


@dataclass(frozen=True, eq=False)
class RobustnessReport:
    """Answer of :func:`robustness_study`; :meth:`to_json` is the report ``atlas-balance
    robustness --out`` writes. ``factors``: factor name -> :class:`FactorSweep`, in report
    order; ``test_states_spec``: how the command line made the test states (lean, samples, seed)."""

    controller: str
    gains: dict | None
    params: AcrobotParams
    duration: float
    seed: int
    options: SimulationOptions
    test_states: np.ndarray
    nominal: NominalRuns
    nominal_peak_tau: float
    factors: dict
    monte_carlo: MonteCarlo
    test_states_spec: dict | None = None

    @property
    def headline(self) -> dict:
        """A few summary numbers: the parameter with the lowest worst-case success, the first
        delay / noise / friction / torque / bandwidth level with success below 50 %, the first
        noise level with the upright rate below 50 %, the Monte Carlo rates and its most harmful
        factor (most negative correlation)."""
        f = self.factors
        out = {"nominal_success_rate": self.nominal.success_rate}
        params = {k: v for k, v in f.items() if k.startswith("param:")}
        if params:
            worst = {k: (min(v.success_rate), float(np.mean(v.success_rate))) for k, v in params.items()}
            k = min(worst, key=lambda n: worst[n])
            out["most_sensitive_param"] = k.split(":", 1)[1]
            out["param_worst_success"] = {n.split(":", 1)[1]: w[0] for n, w in worst.items()}
        for name in _HEADLINE_FACTORS:
            if name in f:
                out[f"{name}_below_50pct"] = family(name).below_half(f[name])
        for fam in FAMILIES:
            if isinstance(fam, SensorNoise) and fam.name in f:
                out[f"{fam.name}_upright_below_50pct"] = first_below(f[fam.name].levels, f[fam.name].upright_rate)
        mc = self.monte_carlo
        if mc.samples:
            out["monte_carlo_success_rate"] = mc.success_rate
            out["monte_carlo_upright_rate"] = mc.upright_rate
            corr = {k: v for k, v in mc.correlation_with_success.items() if math.isfinite(v)}
            if corr:
                out["monte_carlo_most_harmful"] = min(corr, key=corr.get)
        return out

    def to_json(self) -> dict:
        out = {
            "controller": self.controller,
            "gains": self.gains,
            "params": self.params.to_dict(),
            "duration": self.duration,
            "seed": self.seed,
            "options": self.options.to_dict(),
            "test_states": self.test_states.tolist(),
            "nominal": self.nominal.to_json(),
            "nominal_peak_tau": self.nominal_peak_tau,
            "factors": {k: v.to_json() for k, v in self.factors.items()},
            "monte_carlo": self.monte_carlo.to_json(),
            "headline": self.headline,
        }
        if self.test_states_spec is not None:
            out["test_states_spec"] = self.test_states_spec
        return out


# --------------------------------------------------------------------------------------------
# test states and factors
# --------------------------------------------------------------------------------------------
def make_test_states(lean: float = 0.03, n_sample: int = 8, seed: int = 0,
                     rate_span: float | None = None) -> np.ndarray:
    """Leans at rest (+lean, -lean) and ``n_sample`` seeded states with q1 in [-lean, lean],
    q1_dot in [-rate_span, rate_span] (default: lean [rad/s]), q2 = q2_dot = 0."""
    rules.LEAN_SPAN(lean, "test lean", RobustnessError)
    rules.whole_in(0)(n_sample, "number of sampled test states", RobustnessError)
    rules.SEED(seed, "seed", RobustnessError)
    check_size(n_sample + 2, MAX_ROBUSTNESS_RUNS, f"a set of {count(n_sample + 2)} test states", BYTES_PER_ROBUSTNESS_RUN,
               RobustnessError)
    rate_span = lean if rate_span is None else rules.NON_NEGATIVE(rate_span, "test rate span", RobustnessError)
    rows = [[lean, 0.0, 0.0, 0.0], [-lean, 0.0, 0.0, 0.0]]
    rng = np.random.default_rng(seed)
    for _ in range(n_sample):
        rows.append([rng.uniform(-lean, lean), 0.0, rng.uniform(-rate_span, rate_span), 0.0])
    return np.array(rows, dtype=float)


def _spec(controller):
    return get(controller) if isinstance(controller, str) else spec_of(controller)


def factor_names(controller) -> list[str]:
    """The factor names applicable to ``controller`` (a registered name or a controller
    object), in report order: every family but ``servo_bandwidth`` applies to any controller;
    that one to a registered class that drives the servo."""
    spec = _spec(controller)
    return [f.name for f in FAMILIES if f.unavailable(spec) is None]


class _Runner:
    """Runs the test states under a condition."""

    def __init__(self, ctx: StudyContext, states, duration, workers):
        self.ctx = ctx
        self.states = states
        self.duration = duration
        self.workers = workers

    def run(self, cond: Condition, seed: int) -> BatchResult:
        ctx = self.ctx
        plant = ctx.params.scaled(**cond.param_factors) if cond.param_factors else None
        opts = replace(ctx.options, seed=int(seed), **cond.options)
        ctrl = ctx.controller if cond.controller is None else cond.controller
        return run_states(ctx.params, ctrl, self.states, self.duration, opts, plant_params=plant,
                          workers=self.workers)


# --------------------------------------------------------------------------------------------
# the study
# --------------------------------------------------------------------------------------------
def robustness_study(
    params: AcrobotParams,
    controller,
    gains: dict | None = None,
    *,
    options: SimulationOptions | None = None,
    states=None,
    duration: float = 5.0,
    factors: list[str] | None = None,
    levels: dict | None = None,
    mc_samples: int = 100,
    mc_scale: float = 1.0,
    seed: int = 0,
    workers: int = 1,
    progress=None,
) -> RobustnessReport:
    """Sweep each factor on its own, then Monte Carlo over all together.

    ``controller``: a registered name (default gains for ``params``, ``gains`` overriding them) or
    any controller object. ``factors`` (default :func:`factor_names`) are family names; ``levels``
    overrides sweep levels by factor or family (``"param"``: all seven; ``torque_limit``: fractions
    of the nominal peak torque). Monte Carlo draws each chosen factor within [zero level, extreme
    level] shrunk by ``mc_scale`` (0: nominal, 1: the sweep's range): uniformly, the servo ratio
    log-uniformly, the torque limit as peak / r, r uniform in [0, mc_scale peak / min level].
    ``progress(done, total, text)`` after each condition."""
    options = options or SimulationOptions()
    rules.SEED(seed, "seed", RobustnessError)
    if states is None:
        states = make_test_states(seed=seed)
    states = np.atleast_2d(np.asarray(states, dtype=float))
    if states.shape[1] != 4 or states.shape[0] < 1:
        raise RobustnessError(f"test states must be an (N, 4) array, got shape {states.shape}")
    rules.whole_in(0)(mc_samples, "Monte Carlo sample count", RobustnessError)
    rules.FRACTION(mc_scale, "Monte Carlo scale", RobustnessError)
    label, ctrl, spec = resolve_controller(params, controller, gains)
    if factors is None:
        chosen = [f for f in FAMILIES if f.unavailable(spec) is None]
    else:
        chosen = [family(name) for name in factors]
        for f in chosen:
            why = f.unavailable(spec)
            if why is not None:
                raise RobustnessError(f"robustness factor {f.name!r} is not available for {label!r} "
                                      f"({type(ctrl).__name__}): {why}")
    levels = dict(levels or {})
    known = levels_keys()
    for k in levels:
        if k not in known:
            raise RobustnessError(f"levels given for unknown factor {k!r}")
    ctx = StudyContext(params=params, controller=ctrl, label=label, spec=spec, options=options)
    runner = _Runner(ctx, states, duration, workers)

    def levels_of(f: Family) -> tuple:
        return f.check_levels(levels.get(f.name, levels.get(f.levels_key, f.default_levels)))

    total = 1 + sum(f.n_conditions(levels_of(f)) for f in chosen) + mc_samples
    check_size(total * states.shape[0], MAX_ROBUSTNESS_RUNS,  # before any run (atlas_balance.sizes)
               f"a study of {count(states.shape[0])} test states x {count(total)} conditions", BYTES_PER_ROBUSTNESS_RUN,
               RobustnessError, "use fewer test states, levels or Monte Carlo samples")
    done = 0

    def tick(text):
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total, text)

    nominal_runs = runner.run(Condition(), seed)
    nominal = NominalRuns.of(nominal_runs)
    tick("nominal")
    taus = np.asarray(nominal_runs.max_abs_tau2, float)
    ok = np.asarray(nominal_runs.success, bool) & np.isfinite(taus)
    finite_tau = taus[ok] if ok.any() else taus[np.isfinite(taus)]  # peak of the recovered runs
    peak_tau = float(np.max(finite_tau)) if finite_tau.size else math.nan
    if not math.isfinite(peak_tau) or peak_tau <= 0:  # e.g. no control: no torque at all
        peak_tau = float(params.total_mass * params.g)  # a torque scale of the robot
    ctx = replace(ctx, peak_tau=peak_tau)

    sweeps = {}
    for f in chosen:
        lv = levels_of(f)
        values = f.sweep_levels(lv, ctx)
        rows = []
        for v in values:
            row = ConditionRuns.of(runner.run(f.condition(v, ctx), seed))
            rows.append(row)
            tick(f"{f.name}={v:.4g}: success {row.success_rate:.2f}")
        sweeps[f.name] = FactorSweep(unit=f.unit, zero_level=f.zero(ctx), levels=values, runs=rows,
                                     extras=f.extras(values, lv, ctx))

    mc = _monte_carlo(runner, ctx, chosen, levels_of, mc_samples, mc_scale, seed, tick)
    return RobustnessReport(
        controller=label, gains=describe_controller(ctrl).get("gains"), params=params, duration=duration,
        seed=seed, options=options, test_states=states, nominal=nominal, nominal_peak_tau=peak_tau,
        factors=sweeps, monte_carlo=mc,
    )


def _monte_carlo(runner: _Runner, ctx: StudyContext, chosen, levels_of, n, scale, seed, tick) -> MonteCarlo:
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EED]))
    ranges = {f.name: f.mc_range(levels_of(f), scale) for f in chosen}
    draws = []
    rates = []
    all_success = []
    all_upright = []
    all_settle = []
    for i in range(n):
        cond = Condition()
        drawn = {}
        for f in chosen:
            lo, hi = ranges[f.name]
            v = f.mc_level(rng, lo, hi, ctx)
            cond = cond.merged(f.condition(v, ctx))
            drawn[f.name] = v
        runs = runner.run(cond, seed + 100003 * (i + 1))
        s = summarize_runs(runs)
        draws.append(drawn)
        rates.append(s.success_rate)
        all_success.append(runs.success)
        all_upright.append(runs.upright)
        all_settle.append(runs.settle_time)
        tick(f"monte carlo {i + 1}/{n}: success {s.success_rate:.2f}")
    if n == 0:
        return MonteCarlo(samples=n, scale=scale, ranges=ranges)
    succ = np.concatenate(all_success)
    st = np.concatenate(all_settle)[succ]
    rates = np.asarray(rates)
    corr = {}
    for f in chosen:
        x = np.array([f.mc_coordinate(d[f.name], ctx) for d in draws], dtype=float)
        if np.ptp(x) > 0 and np.ptp(rates) > 0:
            corr[f.name] = float(np.corrcoef(x, rates)[0, 1])
        else:
            corr[f.name] = math.nan
    return MonteCarlo(
        samples=n, scale=scale, ranges=ranges,
        success_rate=float(succ.mean()),
        upright_rate=float(np.concatenate(all_upright).mean()),
        median_settle_time=float(np.median(st)) if st.size else math.nan,
        fraction_all_recovered=float(np.mean(rates == 1.0)),
        sample_success_rate=rates.tolist(),
        draws=draws,
        correlation_with_success=corr,
    )
