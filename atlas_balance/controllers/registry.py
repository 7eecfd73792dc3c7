"""The controller registry: each controller declares itself once, and every list, flag, tuning
space and default that names controllers is read from here (docs/extending.md).

A :class:`ControllerSpec` says what the rest of the package needs to know about a controller:
its name and class, its gains dataclass (whose fields carry unit and help text; the command
line makes a flag of each), whether it is a balance controller (every balance command offers
it) or an open-loop experiment, whether it drives the joint PD servo (its kp, kv are the
servo's; robustness varies the servo bandwidth), whether it reports the sliding variable sigma
(reaching time), whether it drives the waist at all (zero control does not: the 3D loop gives
it no gravity feed-forward), its tuning space, and its default gains for each kind of robot.

Default gains: one rule per controller and robot kind (``AcrobotParams.robot``): ``"acrobot"``
for a rigid two-link model given by its mass properties (the note's example), ``"atlas"`` for a
model identified from a whole robot by ``identify`` (docs/gains.md).

Third-party packages register their controllers by calling :func:`register` on import, or
through the entry-point group ``atlas_balance.controllers`` (each entry point names a module
that registers on import, or a callable returning a :class:`ControllerSpec`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from ..errors import InputError
from ..model.limits import WAIST_FIELDS, WaistLimits, deprecated
from ..model.params import ROBOT_KINDS, AcrobotParams
from .base import GainError, KernelController


class UnknownControllerError(InputError):
    pass


class EntryPointWarning(UserWarning):
    """An installed package's controller entry point that could not be loaded."""


#: the entry-point group through which an installed package registers its controllers
ENTRY_POINT_GROUP = "atlas_balance.controllers"


@dataclass(frozen=True)
class GainRange:
    """Search interval of one gain; ``log`` searches log10 uniformly. A name ``Q_q1`` (etc.)
    addresses one entry of a tuple gain (``Q[0]``)."""

    name: str
    low: float
    high: float
    log: bool = True
    unit: str = ""

    def __post_init__(self):
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise GainError(f"search range of {self.name} [{self.low!r}, {self.high!r}] must be finite with low < high")
        if self.log and self.low <= 0:
            raise GainError(f"search range of {self.name} low={self.low!r} must be > 0 (log scale)")

    def value(self, u: float) -> float:
        u = min(max(float(u), 0.0), 1.0)
        if self.log:
            return float(10 ** (math.log10(self.low) + u * (math.log10(self.high) - math.log10(self.low))))
        return float(self.low + u * (self.high - self.low))

    def unit_of(self, v: float) -> float:
        if self.log:
            return (math.log10(v) - math.log10(self.low)) / (math.log10(self.high) - math.log10(self.low))
        return (v - self.low) / (self.high - self.low)


@dataclass(frozen=True)
class ControllerSpec:
    """One registered controller (see the module docstring)."""

    name: str
    cls: type
    gains: type | None
    summary: str
    balance: bool = True
    servo: bool = False
    has_sigma: bool = False
    tune_space: tuple = ()
    defaults: dict = field(default_factory=dict)  # robot kind -> f(params) -> gain values
    #: WaistLimits field (tau_max, q2_max, q2d_max) -> the gain it sets by default: a controller
    #: that plans with the waist limits gets the run's own unless its gains are given
    limit_gains: dict = field(default_factory=dict)
    #: False for zero control: no waist torque at all, so the 3D loop adds no gravity
    #: feed-forward either (a controller object without a spec drives the waist)
    drives_waist: bool = True

    @property
    def compiled(self) -> bool:
        return issubclass(self.cls, KernelController)

    @property
    def gain_layout(self) -> tuple[str, ...]:
        return tuple(getattr(self.cls, "gain_layout", ()))

    @property
    def tunable(self) -> bool:
        return bool(self.tune_space)

    def gain_fields(self):
        """The gains dataclass fields that are set by the user (not derived ones such as LQR's K)."""
        if self.gains is None:
            return ()
        return tuple(f for f in fields(self.gains) if not f.metadata.get("derived"))

    def default_gains(self, params: AcrobotParams) -> dict:
        """The default gain values for this robot (its kind: ``params.robot``)."""
        rule = self.defaults.get(params.robot) or self.defaults.get("acrobot")
        return dict(rule(params)) if rule is not None else {}

    def limit_defaults(self, limits) -> dict:
        """The gains the waist ``limits`` (anything ``WaistLimits.of`` reads) set for this
        controller ({} for a controller that does not plan with them)."""
        if limits is None:
            return {}
        lim = WaistLimits.of(limits)
        return {g: getattr(lim, k) for k, g in self.limit_gains.items()}

    def make(self, params: AcrobotParams, gravity=None, limits=None, **gains):
        """The controller for ``params`` with default gains for the robot, overridden by the
        run's waist ``limits`` (for a controller with ``limit_gains``; a WaistLimits, a
        SimulationOptions, or anything else ``WaistLimits.of`` reads), overridden by ``gains``."""
        if self.gains is None:
            if gains:
                raise GainError(f"controller {self.name!r} takes no gains, got {', '.join(gains)}")
            return self.cls(params, None, gravity)
        allowed = {f.name for f in self.gain_fields()}
        unknown = set(gains) - allowed
        if unknown:
            raise GainError(f"controller {self.name!r} has no gain(s) {', '.join(sorted(unknown))} "
                            f"(its gains: {', '.join(sorted(allowed))})")
        values = {**self.default_gains(params), **self.limit_defaults(limits), **gains}
        return self.cls(params, self.gains(**values), gravity)


def waist_limits(limits) -> dict:
    """{tau_max, q2_max, q2d_max} of ``limits``; deprecated: ``WaistLimits.of(limits)``."""
    deprecated("controllers.waist_limits(limits) is WaistLimits.of(limits) (atlas_balance.WaistLimits)")
    return WaistLimits.of(limits).to_dict()


_REGISTRY: dict[str, ControllerSpec] = {}
_ENTRY_POINTS_LOADED = False


def register(spec: ControllerSpec) -> ControllerSpec:
    """Add ``spec`` to the registry (a name may be registered once)."""
    if not isinstance(spec, ControllerSpec):
        raise TypeError(f"register() takes a ControllerSpec, got {type(spec).__name__}")
    if spec.name in _REGISTRY and _REGISTRY[spec.name] != spec:
        raise ValueError(f"controller {spec.name!r} is already registered")
    unknown = set(spec.defaults) - set(ROBOT_KINDS)
    if unknown:
        raise ValueError(f"controller {spec.name!r}: default gains for unknown robot kind(s) {sorted(unknown)}")
    gain_names = {f.name for f in spec.gain_fields()}
    bad = {k: g for k, g in spec.limit_gains.items() if k not in WAIST_FIELDS or g not in gain_names}
    if bad:
        raise ValueError(f"controller {spec.name!r}: limit_gains {bad} must map waist limits ({', '.join(WAIST_FIELDS)}) "
                         f"to its gains")
    _REGISTRY[spec.name] = spec
    return spec


def _load_entry_points() -> None:
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            obj = ep.load()  # a module registers as it is imported
            if callable(obj) and not isinstance(obj, type):
                spec = obj()
                if not isinstance(spec, ControllerSpec):
                    raise TypeError(f"it returned {type(spec).__name__}, not a ControllerSpec")
                register(spec)
        except Exception as exc:  # one broken plug-in must not stop every command
            import warnings

            warnings.warn(f"the controller entry point {ep.name} = {ep.value} ({ENTRY_POINT_GROUP}) failed to "
                          f"load ({type(exc).__name__}: {exc}); its controllers are not offered", EntryPointWarning,
                          stacklevel=2)


def specs() -> list[ControllerSpec]:
    """Every registered controller, in registration order."""
    _load_entry_points()
    return list(_REGISTRY.values())


def names(*, balance: bool | None = True, tunable: bool | None = None, servo: bool | None = None,
          compiled: bool | None = None) -> tuple[str, ...]:
    """Registered names filtered by the spec's properties (None: either)."""
    out = []
    for s in specs():
        if balance is not None and s.balance != balance:
            continue
        if tunable is not None and s.tunable != tunable:
            continue
        if servo is not None and s.servo != servo:
            continue
        if compiled is not None and s.compiled != compiled:
            continue
        out.append(s.name)
    return tuple(out)


def get(name: str, choices: tuple[str, ...] | None = None) -> ControllerSpec:
    """The spec of ``name``; UnknownControllerError listing the choices (default: every
    registered name) when it is not one of them."""
    _load_entry_points()
    allowed = choices if choices is not None else tuple(_REGISTRY)
    if name not in _REGISTRY or name not in allowed:
        raise UnknownControllerError(f"unknown controller {name!r} (choose from {', '.join(allowed)})")
    return _REGISTRY[name]


def make_controller(name: str, params: AcrobotParams, gravity=None, limits=None, **gains):
    """Build a registered controller by name with its default gains for the robot
    (``params.robot``), the run's waist ``limits`` for a controller that plans with them
    (:meth:`ControllerSpec.make`) and optional gain overrides."""
    return get(name).make(params, gravity, limits, **gains)


def default_gains(name: str, params: AcrobotParams) -> dict:
    return get(name).default_gains(params)


def spec_of(controller) -> ControllerSpec | None:
    """The registered spec whose class ``controller`` is exactly, if any."""
    for s in specs():
        if type(controller) is s.cls:
            return s
    return None


def drives_waist(controller) -> bool:
    """Whether ``controller`` (a registered name or a controller object) drives the waist:
    its spec's ``drives_waist``; True for an object of no registered class."""
    spec = get(controller) if isinstance(controller, str) else spec_of(controller)
    return spec.drives_waist if spec is not None else True


def tune_space(name: str) -> tuple[GainRange, ...]:
    """The registered tuning space of ``name``; UnknownControllerError naming the tunable
    controllers when it has none (or is not registered)."""
    _load_entry_points()
    spec = _REGISTRY.get(name)
    if spec is None or not spec.tunable:
        why = "is not registered" if spec is None else "has no tuning space"
        hint = (": an import path module:factory gives no gains to search; register the controller with a "
                "tune_space (docs/extending.md)") if ":" in name else ""
        raise UnknownControllerError(f"controller {name!r} {why} and cannot be tuned "
                                     f"(choose from {', '.join(names(tunable=True))}){hint}")
    return spec.tune_space


__all__ = ["ControllerSpec", "GainRange", "register", "specs", "names", "get", "make_controller",
           "default_gains", "spec_of", "drives_waist", "tune_space", "UnknownControllerError"]
