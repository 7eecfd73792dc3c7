"""The perturbation families of a robustness study (docs/robustness.md), one small frozen object
per factor, in :data:`FAMILIES`: its ``name`` (``param:m2``, ``delay``, ...), ``unit``,
``default_levels``, ``zero_level`` (nominal) and ``levels_key`` (``param`` sets all seven
parameters), and how a level becomes a :class:`Condition`, a sweep and a Monte Carlo draw.
All but :class:`ServoBandwidth` perturb the plant or the options, so they apply to any
controller object; that one rebuilds the controller from a spec registered with ``servo=True``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...controllers.sliding_mode import generated_gains
from ...errors import InputError

PARAM_NAMES = ("m1", "m2", "L1", "Lc1", "Lc2", "Ic1", "Ic2")


class RobustnessError(InputError):
    """A robustness setting that cannot be evaluated (names the value)."""


@dataclass(frozen=True)
class Condition:
    """One perturbed condition: plant parameter factors, simulation option overrides, and the
    controller to run (None: the nominal one)."""

    param_factors: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    controller: object = None

    def merged(self, other: "Condition") -> "Condition":
        """This condition with ``other``'s perturbations added."""
        return Condition({**self.param_factors, **other.param_factors}, {**self.options, **other.options},
                         self.controller if other.controller is None else other.controller)


@dataclass(frozen=True)
class StudyContext:
    """What a family reads of the study: the nominal model, controller (its label and
    registered spec, None for an unregistered object), base options, and the nominal peak
    torque over the recovered test states (known after the nominal run)."""

    params: object
    controller: object
    label: str
    spec: object
    options: object
    peak_tau: float = math.nan

    @property
    def base_tau(self) -> float:
        return self.options.tau_max


def first_below(levels, rates, threshold=0.5):
    """First level (in sweep order) whose success rate is below ``threshold`` (None if none)."""
    for v, r in zip(levels, rates):
        if r is not None and math.isfinite(r) and r < threshold:
            return v
    return None


class Family:
    """The common part of the families (see the module docstring). Levels must be finite and
    >= 0; ``positive``: > 0; ``infinite``: inf is a level too."""

    name: str
    unit: str
    default_levels: tuple
    zero_level: float
    positive = False
    infinite = False

    @property
    def levels_key(self) -> str:
        return self.name

    def unavailable(self, spec) -> str | None:
        """Why this family cannot perturb a controller with registered ``spec`` (None: it can)."""
        return None

    def check_levels(self, levels) -> tuple:
        out = []
        for v in levels:
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise RobustnessError(f"level {v!r} of {self.name} is not a number") from None
            if math.isnan(v) or (math.isinf(v) and not self.infinite):
                raise RobustnessError(f"level {v!r} of {self.name} is not finite")
            if self.positive and v <= 0:
                raise RobustnessError(f"level {v!r} of {self.name} must be > 0")
            if v < 0:
                raise RobustnessError(f"level {v!r} of {self.name} must be >= 0")
            out.append(v)
        if not out:
            raise RobustnessError(f"factor {self.name} has no levels")
        return tuple(out)

    def zero(self, ctx: StudyContext) -> float:
        """The level of the nominal condition in this study."""
        return self.zero_level

    def n_conditions(self, levels) -> int:
        return len(levels)

    def sweep_levels(self, levels, ctx: StudyContext) -> list:
        """The levels the sweep runs, in the report's units."""
        return list(levels)

    def condition(self, level: float, ctx: StudyContext) -> Condition:
        raise NotImplementedError

    def extras(self, values, levels, ctx: StudyContext) -> dict:
        """Family-specific entries of the sweep's report."""
        return {}

    def mc_range(self, levels, scale: float) -> tuple[float, float]:
        """Monte Carlo range: [zero level, extreme level] on each side, shrunk toward the zero
        level by ``scale``."""
        z = self.zero_level
        return (z + scale * (min(min(levels), z) - z), z + scale * (max(max(levels), z) - z))

    def mc_level(self, rng, lo: float, hi: float, ctx: StudyContext) -> float:
        """One Monte Carlo draw (uniform in the range), as a level of :meth:`condition`."""
        return float(rng.uniform(lo, hi)) if hi > lo else float(lo)

    def mc_coordinate(self, level: float, ctx: StudyContext) -> float:
        """The coordinate of a drawn level that is correlated with the success rate."""
        return level

    def below_half(self, sweep) -> float | None:
        """The first level of a sweep with success below 50 % (headline)."""
        return first_below(sweep.levels, sweep.success_rate)


@dataclass(frozen=True)
class ParamScale(Family):
    """``param:<name>``: the *plant* parameter is scaled by the level while the controller keeps
    its nominal model."""

    param: str
    unit = "factor on the plant parameter"
    default_levels = (0.7, 0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2, 1.3)
    zero_level = 1.0
    positive = True

    def __post_init__(self):
        if self.param not in PARAM_NAMES:
            raise RobustnessError(f"unknown parameter {self.param!r} (choose from {', '.join(PARAM_NAMES)})")

    @property
    def name(self) -> str:
        return f"param:{self.param}"

    @property
    def levels_key(self) -> str:
        return "param"

    def condition(self, level, ctx):
        return Condition(param_factors={self.param: float(level)})


@dataclass(frozen=True)
class _OptionFamily(Family):
    """A family that sets the simulation option of its name to the level."""

    def condition(self, level, ctx):
        return Condition(options={self.name: float(level)})


_NOISE = {"angle": ("rad (std)", (0.0, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2)),
          "rate": ("rad/s (std)", (0.0, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1))}


@dataclass(frozen=True)
class SensorNoise(_OptionFamily):
    """``angle_noise`` [rad], ``rate_noise`` [rad/s]: std of white measurement noise."""

    kind: str
    zero_level = 0.0

    def __post_init__(self):
        if self.kind not in _NOISE:
            raise RobustnessError(f"unknown sensor noise {self.kind!r} (choose from {', '.join(_NOISE)})")

    @property
    def name(self) -> str:
        return f"{self.kind}_noise"

    @property
    def unit(self) -> str:
        return _NOISE[self.kind][0]

    @property
    def default_levels(self) -> tuple:
        return _NOISE[self.kind][1]


@dataclass(frozen=True)
class Delay(_OptionFamily):
    """``delay`` [s]: measurement delay, rounded to whole control periods."""

    name = "delay"
    unit = "s"
    default_levels = (0.0, 0.001, 0.002, 0.003, 0.005, 0.0075, 0.010, 0.015, 0.020, 0.030, 0.040, 0.050, 0.060)
    zero_level = 0.0

    def extras(self, values, levels, ctx):
        return {"delay_periods": [int(round(v * ctx.options.control_rate)) for v in values]}


_FRICTION_UNITS = {"coulomb": "N m", "viscous": "N m s/rad"}


@dataclass(frozen=True)
class Friction(_OptionFamily):
    """``coulomb`` [N m], ``viscous`` [N m s/rad]: waist friction in the plant."""

    kind: str
    default_levels = (0.0, 0.5, 1.0, 2.0, 5.0, 10.0)
    zero_level = 0.0

    def __post_init__(self):
        if self.kind not in _FRICTION_UNITS:
            raise RobustnessError(f"unknown friction {self.kind!r} (choose from {', '.join(_FRICTION_UNITS)})")

    @property
    def name(self) -> str:
        return self.kind

    @property
    def unit(self) -> str:
        return _FRICTION_UNITS[self.kind]


@dataclass(frozen=True)
class ServoBandwidth(Family):
    """``servo_bandwidth`` [ratio to nominal]: PD servo bandwidth omega_bw, with kp = J omega_bw^2,
    kv = 2 zeta J omega_bw, J = b (M22) and zeta at its nominal value; so ratio r gives
    kp = r^2 kp0, kv = r kv0. The controller is rebuilt from its registered spec (which must
    drive the servo: ``servo=True``) with the controller's model, gravity model and gains
    (attributes ``params``, ``gravity``, ``gains``), kp and kv scaled."""

    name = "servo_bandwidth"
    unit = "ratio to nominal omega_bw"
    default_levels = (0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0)
    zero_level = 1.0
    positive = True

    def unavailable(self, spec):
        if spec is None:
            return ("it rebuilds the controller with scaled kp, kv from its registered spec, and the "
                    "controller's class is not registered (docs/extending.md)")
        if not spec.servo:
            return f"controller {spec.name!r} does not drive the PD servo: it has no servo gains kp, kv to vary"
        return None

    def condition(self, level, ctx):
        r = float(level)
        if r == 1.0:
            return Condition()
        ctrl = ctx.controller
        g = ctrl.gains
        gains = {f.name: getattr(g, f.name) for f in ctx.spec.gain_fields()}
        gains.update(kp=g.kp * r**2, kv=g.kv * r)
        with generated_gains():  # the sweep's own kp, kv: far from the defaults on purpose
            return Condition(controller=ctx.spec.make(ctrl.params, gravity=ctrl.gravity, **gains))

    def extras(self, values, levels, ctx):
        b = ctx.controller.params.b
        kp0, kv0 = ctx.controller.gains.kp, ctx.controller.gains.kv
        w0 = math.sqrt(kp0 / b) if kp0 > 0 else math.nan
        return {
            "nominal_omega_bw": w0,
            "nominal_zeta": kv0 / (2 * b * w0) if w0 and math.isfinite(w0) else math.nan,
            "J_eff": b,
            "omega_bw": [w0 * r for r in values],
            "kp": [kp0 * r**2 for r in values],
            "kv": [kv0 * r for r in values],
        }

    def mc_range(self, levels, scale):  # log-uniform around 1
        return (math.exp(scale * math.log(min(min(levels), 1.0))), math.exp(scale * math.log(max(max(levels), 1.0))))

    def mc_level(self, rng, lo, hi, ctx):
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi)))) if hi > lo else 1.0

    def below_half(self, sweep):
        order = np.argsort(sweep.levels)[::-1]  # from high bandwidth down
        return first_below([sweep.levels[i] for i in order], [sweep.success_rate[i] for i in order])


@dataclass(frozen=True)
class TorqueLimit(Family):
    """``torque_limit`` [N m]: waist torque limit. Levels are fractions of the nominal peak
    torque over the successfully recovered test states; the sweep also runs the base limit
    (``options.tau_max``, default none: the zero level), and no level exceeds it. Monte Carlo
    draws r = peak / limit uniformly in [0, scale / min fraction]."""

    name = "torque_limit"
    unit = "N m (null: no limit)"
    default_levels = (1.5, 1.0, 0.8, 0.6, 0.4, 0.2)  # fractions of the nominal peak torque
    zero_level = math.inf
    positive = True
    infinite = True

    def zero(self, ctx):
        return ctx.base_tau

    def n_conditions(self, levels):
        return len(levels) + 1

    def sweep_levels(self, levels, ctx):
        return [ctx.base_tau] + [frac * ctx.peak_tau for frac in levels]

    def condition(self, level, ctx):
        return Condition(options={"tau_max": min(float(level), ctx.base_tau)})

    def extras(self, values, levels, ctx):
        base, peak = ctx.base_tau, ctx.peak_tau
        return {"peak_fraction": [base / peak if math.isfinite(base) else math.inf] + list(levels)}

    def mc_range(self, levels, scale):  # of r = peak / limit
        return (0.0, scale * 1.0 / min(levels))

    def mc_level(self, rng, lo, hi, ctx):
        r = super().mc_level(rng, lo, hi, ctx)
        tau = ctx.peak_tau / r if r > 0 else math.inf
        return min(tau, ctx.base_tau)

    def mc_coordinate(self, level, ctx):  # r, finite
        return ctx.peak_tau / level if math.isfinite(level) else 0.0


#: Every family, in report order.
FAMILIES = (
    *(ParamScale(p) for p in PARAM_NAMES),
    SensorNoise("angle"), SensorNoise("rate"), Delay(), Friction("coulomb"), Friction("viscous"),
    ServoBandwidth(), TorqueLimit(),
)

_BY_NAME = {f.name: f for f in FAMILIES}


def family(name: str) -> Family:
    """The family of a factor name; RobustnessError listing the names when there is none."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise RobustnessError(f"unknown robustness factor {name!r} (choose from {', '.join(_BY_NAME)})") from None


def levels_keys() -> set[str]:
    """The keys ``levels`` may have: factor names and family keys (``param``)."""
    return set(_BY_NAME) | {f.levels_key for f in FAMILIES}
