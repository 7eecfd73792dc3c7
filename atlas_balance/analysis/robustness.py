"""Robustness of a balance controller (docs/robustness.md).

A fixed set of *test states* (leans at rest of one magnitude in both directions, plus a small
seeded sample) is simulated under one perturbation at a time, each swept over levels, and under
all perturbations together at random (Monte Carlo). Every condition reports the success rate
(status ``balanced``) and the median settle time of the successful runs.

Factors (name: what varies; the "zero" level is the nominal condition):

* ``param:<name>`` for each of the seven mass properties: the *plant* parameter is scaled by a
  factor (0.7 ... 1.3) while the controller keeps its nominal model; zero level 1.0.
* ``angle_noise`` [rad], ``rate_noise`` [rad/s]: std of white measurement noise; zero 0.
* ``delay`` [s]: measurement delay, rounded to whole control periods; zero 0.
* ``coulomb`` [N m], ``viscous`` [N m s/rad]: waist friction in the plant; zero 0.
* ``servo_bandwidth`` [ratio to nominal]: PD servo bandwidth omega_bw of ``sliding-pd``, with
  kp = J omega_bw^2, kv = 2 zeta J omega_bw, J = b (the waist inertia constant M22) and zeta
  kept at its nominal value; so ratio r gives kp = r^2 kp0, kv = r kv0; zero 1.0. Only for
  controllers that use the servo gains (``sliding-pd``).
* ``torque_limit`` [N m]: waist torque limit, levels as fractions of the nominal peak torque
  over the successfully recovered test states; zero = the base limit (default none).

With every factor at its zero level the runs are exactly the nominal runs (same options, same
controller, a parameter copy scaled by 1.0), so the zero level reproduces plain
:func:`atlas_balance.simulate` bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..controllers import get as get_controller, make_controller
from ..errors import InputError
from ..model.params import AcrobotParams
from ..simulation.batch import simulate_batch
from ..simulation.simulate import SimulationOptions
from ..sizes import BYTES_PER_ROBUSTNESS_RUN, MAX_ROBUSTNESS_RUNS, check_size, count

PARAM_NAMES = ("m1", "m2", "L1", "Lc1", "Lc2", "Ic1", "Ic2")

#: Default sweep levels per factor family (documented in docs/robustness.md).
DEFAULT_LEVELS = {
    "param": (0.7, 0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2, 1.3),
    "angle_noise": (0.0, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2),
    "rate_noise": (0.0, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1),
    "delay": (0.0, 0.001, 0.002, 0.003, 0.005, 0.0075, 0.010, 0.015, 0.020, 0.030, 0.040, 0.050, 0.060),
    "coulomb": (0.0, 0.5, 1.0, 2.0, 5.0, 10.0),
    "viscous": (0.0, 0.5, 1.0, 2.0, 5.0, 10.0),
    "servo_bandwidth": (0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0),
    "torque_limit": (1.5, 1.0, 0.8, 0.6, 0.4, 0.2),  # fractions of the nominal peak torque
}

UNITS = {
    "param": "factor on the plant parameter", "angle_noise": "rad (std)",
    "rate_noise": "rad/s (std)", "delay": "s", "coulomb": "N m", "viscous": "N m s/rad",
    "servo_bandwidth": "ratio to nominal omega_bw", "torque_limit": "N m (null: no limit)",
}

ZERO_LEVEL = {"param": 1.0, "angle_noise": 0.0, "rate_noise": 0.0, "delay": 0.0, "coulomb": 0.0,
              "viscous": 0.0, "servo_bandwidth": 1.0}


class RobustnessError(InputError):
    """A robustness setting that cannot be evaluated (names the value)."""


def factor_names(controller_name: str) -> list[str]:
    """All factor names applicable to a controller, in report order."""
    names = [f"param:{p}" for p in PARAM_NAMES]
    names += ["angle_noise", "rate_noise", "delay", "coulomb", "viscous"]
    if get_controller(controller_name).servo:
        names.append("servo_bandwidth")
    names.append("torque_limit")
    return names


def _family(name: str) -> str:
    return "param" if name.startswith("param:") else name


# --------------------------------------------------------------------------------------------
# running many states
# --------------------------------------------------------------------------------------------
def run_states(params: AcrobotParams, controller, states, duration: float,
               options: SimulationOptions | None = None, plant_params: AcrobotParams | None = None,
               workers: int = 1) -> dict:
    """Simulate every row of ``states`` (N, 4); dict of arrays status, success, settle_time,
    max_abs_q2, max_abs_tau2.

    Through :func:`simulate_batch`: run i is seeded ``options.seed + i``.
    """
    options = options or SimulationOptions()
    X = np.atleast_2d(np.asarray(states, dtype=float))
    r = simulate_batch(params, controller, X, duration, options, plant_params, workers=workers)
    return {
        "status": np.asarray(r.status).astype(str), "success": np.asarray(r.success, bool),
        "upright": np.asarray(r.upright, bool),
        "settle_time": np.asarray(r.settle_time, float),
        "max_abs_q2": np.asarray(r.max_abs_q2, float),
        "max_abs_tau2": np.asarray(r.max_abs_tau2, float),
    }


def summarize_runs(runs: dict) -> dict:
    """success_rate (status balanced), upright_rate (balanced or unsettled: neither fell, hit a
    joint limit nor diverged), median/mean settle time of the successes, status counts."""
    succ = np.asarray(runs["success"], bool)
    upright = np.asarray(runs["upright"], bool)
    st = np.asarray(runs["settle_time"], float)[succ]
    counts: dict[str, int] = {}
    for s in runs["status"]:
        counts[str(s)] = counts.get(str(s), 0) + 1
    return {
        "success_rate": float(succ.mean()) if succ.size else math.nan,
        "upright_rate": float(upright.mean()) if upright.size else math.nan,
        "n_success": int(succ.sum()),
        "n": int(succ.size),
        "median_settle_time": float(np.median(st)) if st.size else math.nan,
        "mean_settle_time": float(np.mean(st)) if st.size else math.nan,
        "status_counts": counts,
    }


# --------------------------------------------------------------------------------------------
# test states and conditions
# --------------------------------------------------------------------------------------------
def make_test_states(lean: float = 0.03, n_sample: int = 8, seed: int = 0,
                rate_span: float | None = None) -> np.ndarray:
    """Leans at rest (+lean, -lean) and ``n_sample`` seeded states with q1 in [-lean, lean],
    q1_dot in [-rate_span, rate_span] (default: lean [rad/s]), q2 = q2_dot = 0."""
    if not (math.isfinite(lean) and 0 < lean < math.pi / 2):
        raise RobustnessError(f"test lean {lean!r} must be in (0, pi/2) rad")
    if n_sample < 0:
        raise RobustnessError(f"number of sampled test states {n_sample!r} must be >= 0")
    check_size(n_sample + 2, MAX_ROBUSTNESS_RUNS, f"a set of {count(n_sample + 2)} test states",
               BYTES_PER_ROBUSTNESS_RUN, RobustnessError)
    rate_span = lean if rate_span is None else float(rate_span)
    if not (math.isfinite(rate_span) and rate_span >= 0):
        raise RobustnessError(f"test rate span {rate_span!r} must be a finite number >= 0")
    rows = [[lean, 0.0, 0.0, 0.0], [-lean, 0.0, 0.0, 0.0]]
    rng = np.random.default_rng(seed)
    for _ in range(n_sample):
        rows.append([rng.uniform(-lean, lean), 0.0, rng.uniform(-rate_span, rate_span), 0.0])
    return np.array(rows, dtype=float)


@dataclass
class Condition:
    """One perturbed condition: plant parameter factors, option overrides, servo ratio."""

    param_factors: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    servo_ratio: float = 1.0

    def describe(self) -> dict:
        d = {f"param:{k}": v for k, v in self.param_factors.items()}
        d.update(self.options)
        if self.servo_ratio != 1.0:
            d["servo_bandwidth"] = self.servo_ratio
        return d


class _Evaluator:
    """Runs the test states under a condition for one nominal controller."""

    def __init__(self, params, controller_name, gains, states, duration, options, workers):
        self.params = params
        self.name = controller_name
        self.gains = dict(gains or {})
        self.controller = make_controller(controller_name, params, **self.gains)
        self.gravity = self.controller.gravity
        self.states = states
        self.duration = duration
        self.options = options
        self.workers = workers

    def servo_gains(self, ratio: float) -> dict:
        g = self.controller.gains
        return {"kp": g.kp * ratio**2, "kv": g.kv * ratio}

    def controller_for(self, ratio: float):
        if ratio == 1.0:
            return self.controller
        if not get_controller(self.name).servo:
            raise RobustnessError(f"controller {self.name!r} has no servo gains to vary (servo_bandwidth)")
        gains = {**self.gains, **self.servo_gains(ratio)}
        return make_controller(self.name, self.params, gravity=self.gravity, **gains)

    def run(self, cond: Condition, seed: int) -> dict:
        plant = self.params.scaled(**cond.param_factors) if cond.param_factors else None
        opts = replace(self.options, seed=int(seed), **cond.options)
        ctrl = self.controller_for(cond.servo_ratio)
        return run_states(self.params, ctrl, self.states, self.duration, opts, plant_params=plant,
                          workers=self.workers)


def _condition(factor: str, level: float, base_tau: float) -> Condition:
    fam = _family(factor)
    if fam == "param":
        return Condition(param_factors={factor.split(":", 1)[1]: float(level)})
    if fam in ("angle_noise", "rate_noise", "delay", "coulomb", "viscous"):
        return Condition(options={fam: float(level)})
    if fam == "servo_bandwidth":
        return Condition(servo_ratio=float(level))
    if fam == "torque_limit":
        return Condition(options={"tau_max": min(float(level), base_tau)})
    raise RobustnessError(f"unknown robustness factor {factor!r}")


def _check_levels(factor: str, levels) -> tuple:
    fam = _family(factor)
    out = []
    for v in levels:
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise RobustnessError(f"level {v!r} of {factor} is not a number") from None
        if math.isnan(v) or (math.isinf(v) and fam != "torque_limit"):
            raise RobustnessError(f"level {v!r} of {factor} is not finite")
        if fam in ("param", "servo_bandwidth", "torque_limit") and v <= 0:
            raise RobustnessError(f"level {v!r} of {factor} must be > 0")
        if v < 0:
            raise RobustnessError(f"level {v!r} of {factor} must be >= 0")
        out.append(v)
    if not out:
        raise RobustnessError(f"factor {factor} has no levels")
    return tuple(out)


# --------------------------------------------------------------------------------------------
# the study
# --------------------------------------------------------------------------------------------
def robustness_study(
    params: AcrobotParams,
    controller_name: str,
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
) -> dict:
    """Sweep each factor on its own, then Monte Carlo over all together; a JSON-ready dict.

    ``levels`` overrides sweep levels per factor name or family (``"param"`` for all seven;
    ``torque_limit`` levels are fractions of the nominal peak torque). Monte Carlo draws every
    applicable factor independently within [zero level, extreme level] on each side, shrunk
    toward the zero level by ``mc_scale`` (0 = nominal, 1 = full sweep range): parameters and
    friction/noise/delay uniformly, the servo ratio log-uniformly, the torque limit as
    tau = peak / r with r uniform in [0, mc_scale * peak / min level].
    ``progress(done, total, text)`` is called after each condition.
    """
    options = options or SimulationOptions()
    if states is None:
        states = make_test_states(seed=seed)
    states = np.atleast_2d(np.asarray(states, dtype=float))
    if states.shape[1] != 4 or states.shape[0] < 1:
        raise RobustnessError(f"test states must be an (N, 4) array, got shape {states.shape}")
    if not (isinstance(mc_samples, int) and mc_samples >= 0):
        raise RobustnessError(f"Monte Carlo sample count {mc_samples!r} must be a whole number >= 0")
    if not (math.isfinite(mc_scale) and 0 <= mc_scale <= 1):
        raise RobustnessError(f"Monte Carlo scale {mc_scale!r} must be in [0, 1]")
    all_factors = factor_names(controller_name)
    factors = list(all_factors if factors is None else factors)
    for f in factors:
        if f not in all_factors:
            raise RobustnessError(
                f"unknown or inapplicable robustness factor {f!r} for {controller_name!r} "
                f"(choose from {', '.join(all_factors)})")
    levels = dict(levels or {})
    for k in levels:
        if k not in all_factors and k not in DEFAULT_LEVELS:
            raise RobustnessError(f"levels given for unknown factor {k!r}")
    ev = _Evaluator(params, controller_name, gains, states, duration, options, workers)

    def levels_of(f):
        lv = levels.get(f, levels.get(_family(f), DEFAULT_LEVELS[_family(f)]))
        return _check_levels(f, lv)

    total = 1 + sum(len(levels_of(f)) + (1 if _family(f) == "torque_limit" else 0) for f in factors) + mc_samples
    check_size(total * states.shape[0], MAX_ROBUSTNESS_RUNS,  # before any run (atlas_balance.sizes)
               f"a study of {count(states.shape[0])} test states x {count(total)} conditions", BYTES_PER_ROBUSTNESS_RUN,
               RobustnessError, "use fewer test states, levels or Monte Carlo samples")
    done = 0

    def tick(text):
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total, text)

    nominal_runs = ev.run(Condition(), seed)
    nominal = {**summarize_runs(nominal_runs), "statuses": nominal_runs["status"].tolist(),
               "settle_times": nominal_runs["settle_time"].tolist(),
               "max_abs_tau2": nominal_runs["max_abs_tau2"].tolist(),
               "max_abs_q2": nominal_runs["max_abs_q2"].tolist()}
    tick("nominal")
    taus = np.asarray(nominal_runs["max_abs_tau2"], float)
    ok = np.asarray(nominal_runs["success"], bool) & np.isfinite(taus)
    finite_tau = taus[ok] if ok.any() else taus[np.isfinite(taus)]  # peak of the recovered runs
    peak_tau = float(np.max(finite_tau)) if finite_tau.size else math.nan
    if not math.isfinite(peak_tau) or peak_tau <= 0:
        peak_tau = float(ev.controller.params.total_mass * params.g)  # fallback scale
    base_tau = options.tau_max

    sweeps = {}
    for f in factors:
        fam = _family(f)
        lv = levels_of(f)
        if fam == "torque_limit":
            values = [base_tau] + [frac * peak_tau for frac in lv]
            fractions = [base_tau / peak_tau if math.isfinite(base_tau) else math.inf] + list(lv)
        else:
            values = list(lv)
            fractions = None
        rows = []
        for v in values:
            runs = ev.run(_condition(f, v, base_tau), seed)
            s = summarize_runs(runs)
            s["statuses"] = runs["status"].tolist()
            s["settle_times"] = runs["settle_time"].tolist()
            rows.append(s)
            tick(f"{f}={v:.4g}: success {s['success_rate']:.2f}")
        entry = {
            "unit": UNITS[fam],
            "zero_level": base_tau if fam == "torque_limit" else ZERO_LEVEL[fam],
            "levels": values,
            "success_rate": [r["success_rate"] for r in rows],
            "upright_rate": [r["upright_rate"] for r in rows],
            "median_settle_time": [r["median_settle_time"] for r in rows],
            "runs": rows,
        }
        if fractions is not None:
            entry["peak_fraction"] = fractions
        if fam == "delay":
            entry["delay_periods"] = [int(round(v * options.control_rate)) for v in values]
        if fam == "servo_bandwidth":
            b = ev.controller.params.b
            kp0, kv0 = ev.controller.gains.kp, ev.controller.gains.kv
            w0 = math.sqrt(kp0 / b) if kp0 > 0 else math.nan
            entry["nominal_omega_bw"] = w0
            entry["nominal_zeta"] = kv0 / (2 * b * w0) if w0 and math.isfinite(w0) else math.nan
            entry["J_eff"] = b
            entry["omega_bw"] = [w0 * r for r in values]
            entry["kp"] = [kp0 * r**2 for r in values]
            entry["kv"] = [kv0 * r for r in values]
        sweeps[f] = entry

    mc = _monte_carlo(ev, factors, levels_of, mc_samples, mc_scale, seed, base_tau, peak_tau,
                      options, tick)
    report = {
        "controller": controller_name,
        "gains": ev.controller.describe()["gains"],
        "params": params.to_dict(),
        "duration": duration,
        "seed": seed,
        "options": options.to_dict(),
        "test_states": states.tolist(),
        "nominal": nominal,
        "nominal_peak_tau": peak_tau,
        "factors": sweeps,
        "monte_carlo": mc,
    }
    report["headline"] = headline(report)
    return report


def _monte_carlo(ev, factors, levels_of, n, scale, seed, base_tau, peak_tau, options, tick) -> dict:
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EED]))
    draws = []
    rates = []
    all_success = []
    all_upright = []
    all_settle = []
    ranges = {}
    for f in factors:
        lv = levels_of(f)
        fam = _family(f)
        if fam == "torque_limit":
            ranges[f] = (0.0, scale * 1.0 / min(lv))  # r = peak / tau
        elif fam == "servo_bandwidth":
            ranges[f] = (math.exp(scale * math.log(min(min(lv), 1.0))), math.exp(scale * math.log(max(max(lv), 1.0))))
        else:
            z = ZERO_LEVEL[fam]
            ranges[f] = (z + scale * (min(min(lv), z) - z), z + scale * (max(max(lv), z) - z))
    for i in range(n):
        cond = Condition()
        drawn = {}
        for f in factors:
            lo, hi = ranges[f]
            fam = _family(f)
            if fam == "servo_bandwidth":
                v = float(math.exp(rng.uniform(math.log(lo), math.log(hi)))) if hi > lo else 1.0
                cond.servo_ratio = v
            else:
                v = float(rng.uniform(lo, hi)) if hi > lo else float(lo)
                if fam == "param":
                    cond.param_factors[f.split(":", 1)[1]] = v
                elif fam == "torque_limit":
                    tau = peak_tau / v if v > 0 else math.inf
                    cond.options["tau_max"] = min(tau, base_tau)
                    v = cond.options["tau_max"]
                else:
                    cond.options[fam] = v
            drawn[f] = v
        runs = ev.run(cond, seed + 100003 * (i + 1))
        s = summarize_runs(runs)
        draws.append(drawn)
        rates.append(s["success_rate"])
        all_success.append(runs["success"])
        all_upright.append(np.isin(runs["status"], ("balanced", "unsettled")))
        all_settle.append(runs["settle_time"])
        tick(f"monte carlo {i + 1}/{n}: success {s['success_rate']:.2f}")
    out = {"samples": n, "scale": scale, "ranges": {k: list(v) for k, v in ranges.items()},
           "torque_limit_note": "range is of r = nominal peak torque / torque limit"}
    if n == 0:
        return out
    succ = np.concatenate(all_success)
    st = np.concatenate(all_settle)[succ]
    rates = np.asarray(rates)
    corr = {}
    for f in factors:
        x = np.array([d[f] for d in draws], dtype=float)
        if f.startswith("torque_limit"):
            x = np.array([peak_tau / v if math.isfinite(v) else 0.0 for v in x])  # r, finite
        if np.ptp(x) > 0 and np.ptp(rates) > 0:
            corr[f] = float(np.corrcoef(x, rates)[0, 1])
        else:
            corr[f] = math.nan
    out.update({
        "success_rate": float(succ.mean()),
        "upright_rate": float(np.concatenate(all_upright).mean()),
        "median_settle_time": float(np.median(st)) if st.size else math.nan,
        "fraction_all_recovered": float(np.mean(rates == 1.0)),
        "sample_success_rate": rates.tolist(),
        "draws": draws,
        "correlation_with_success": corr,
    })
    return out


def first_below(levels, rates, threshold=0.5):
    """First level (in sweep order) whose success rate is below ``threshold`` (None if none)."""
    for v, r in zip(levels, rates):
        if r is not None and math.isfinite(r) and r < threshold:
            return v
    return None


def headline(report: dict) -> dict:
    """A few summary numbers: the parameter with the lowest worst-case success, the first
    delay / noise / friction / bandwidth / torque level with success below 50%."""
    f = report["factors"]
    out = {"nominal_success_rate": report["nominal"]["success_rate"]}
    params = {k: v for k, v in f.items() if k.startswith("param:")}
    if params:
        worst = {k: (min(v["success_rate"]), float(np.mean(v["success_rate"]))) for k, v in params.items()}
        k = min(worst, key=lambda n: worst[n])
        out["most_sensitive_param"] = k.split(":", 1)[1]
        out["param_worst_success"] = {n.split(":", 1)[1]: w[0] for n, w in worst.items()}
    for name in ("delay", "angle_noise", "rate_noise", "coulomb", "viscous", "torque_limit"):
        if name in f:
            out[f"{name}_below_50pct"] = first_below(f[name]["levels"], f[name]["success_rate"])
    if "servo_bandwidth" in f:
        e = f["servo_bandwidth"]
        order = np.argsort(e["levels"])[::-1]  # from high bandwidth down
        out["servo_bandwidth_below_50pct"] = first_below([e["levels"][i] for i in order],
                                                         [e["success_rate"][i] for i in order])
    mc = report.get("monte_carlo", {})
    for name in ("angle_noise", "rate_noise"):
        if name in f:
            out[f"{name}_upright_below_50pct"] = first_below(f[name]["levels"], f[name]["upright_rate"])
    if mc.get("samples"):
        out["monte_carlo_success_rate"] = mc["success_rate"]
        out["monte_carlo_upright_rate"] = mc["upright_rate"]
        corr = {k: v for k, v in mc["correlation_with_success"].items() if math.isfinite(v)}
        if corr:
            out["monte_carlo_most_harmful"] = min(corr, key=corr.get)
    return out
