"""Acrobot parameters (note: "Acrobot dynamics", the seven mass properties and a…e).

Conventions: see ``docs/conventions.md``. All quantities SI.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from ..errors import InputError


class ParameterError(InputError):
    """A parameter value or parameter file that cannot describe a physical acrobot."""


_FIELD_DOCS = {
    "m1": ("kg", "mass of link 1 (lower body: stance leg to the waist joint)"),
    "m2": ("kg", "mass of link 2 (upper body above the waist joint)"),
    "L1": ("m", "distance from the stance ankle axis (joint 1) to the waist axis (joint 2)"),
    "Lc1": ("m", "distance from joint 1 to the centre of mass of link 1, along link 1"),
    "Lc2": ("m", "distance from joint 2 to the centre of mass of link 2, along link 2"),
    "Ic1": ("kg m^2", "moment of inertia of link 1 about its centre of mass (roll axis)"),
    "Ic2": ("kg m^2", "moment of inertia of link 2 about its centre of mass (roll axis)"),
    "g": ("m/s^2", "gravitational acceleration"),
    "robot": ("-", "kind of robot, which picks the default-gain rule: acrobot | atlas (docs/gains.md)"),
}

#: kinds of robot: "acrobot", a rigid two-link model given by its mass properties (the note's
#: example); "atlas", a model identified from a whole multibody robot (written by ``identify``).
#: The kind chooses the controllers' default-gain rule (controllers.registry, docs/gains.md).
ROBOT_KINDS = ("acrobot", "atlas")


@dataclass(frozen=True)
class AcrobotParams:
    """Mass properties of the planar two-link acrobot.

    Attributes (unit, meaning):
        m1:  kg, mass of link 1 (lower body: stance leg, pelvis, lifted leg).
        m2:  kg, mass of link 2 (upper body above back_bkx).
        L1:  m, joint 1 (stance ankle) to joint 2 (waist) distance.
        Lc1: m, joint 1 to the centre of mass of link 1.
        Lc2: m, joint 2 to the centre of mass of link 2.
        Ic1: kg m^2, inertia of link 1 about its own centre of mass.
        Ic2: kg m^2, inertia of link 2 about its own centre of mass.
        g:   m/s^2, gravity (default 9.81).
        robot: the kind of robot (``ROBOT_KINDS``), which picks the default-gain rule.

    The note's constants a…e (eqs. 1-3) are derived properties, never stored.
    Validation happens here, at construction: masses > 0, L1 > 0, inertias >= 0,
    everything finite.
    """

    m1: float
    m2: float
    L1: float
    Lc1: float
    Lc2: float
    Ic1: float
    Ic2: float
    g: float = 9.81
    robot: str = "acrobot"

    def __post_init__(self) -> None:
        if self.robot not in ROBOT_KINDS:
            raise ParameterError(f"parameter robot={self.robot!r} must be one of {', '.join(ROBOT_KINDS)}")
        for f in fields(self):
            if f.name == "robot":
                continue
            value = getattr(self, f.name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ParameterError(f"parameter {f.name}={value!r} is not a number") from None
            if not math.isfinite(value):
                raise ParameterError(f"parameter {f.name}={value!r} is not finite")
            object.__setattr__(self, f.name, value)
        for name in ("m1", "m2"):
            if getattr(self, name) <= 0:
                raise ParameterError(f"parameter {name}={getattr(self, name)!r} must be > 0 (a mass)")
        if self.L1 <= 0:
            raise ParameterError(f"parameter L1={self.L1!r} must be > 0 (a length)")
        for name in ("Ic1", "Ic2"):
            if getattr(self, name) < 0:
                raise ParameterError(f"parameter {name}={getattr(self, name)!r} must be >= 0 (an inertia)")
        if self.g <= 0:
            raise ParameterError(f"parameter g={self.g!r} must be > 0")
        self._check_model()

    def _check_model(self) -> None:
        """The constants must be finite and M(q) invertible for every q2: det M = a b - c^2
        cos^2 q2 is smallest at q2 = 0, where a b - c^2 = (Ic1 + m1 Lc1^2) b + m2 L1^2 Ic2."""
        names = ("m1", "m2", "L1", "Lc1", "Lc2", "Ic1", "Ic2", "g")
        derived = {"a": self.a, "b": self.b, "c": self.c, "d": self.d, "e": self.e}
        products = {"a*b": self.a * self.b, "c^2": self.c * self.c, "d^2": self.d * self.d, "e^2": self.e * self.e}
        bad = [k for k, v in {**derived, **products}.items() if not math.isfinite(v)]
        if bad:
            big = max(names, key=lambda n: abs(getattr(self, n)))
            raise ParameterError(
                f"parameter {big}={getattr(self, big)!r} makes the model's constants overflow ({', '.join(bad)} "
                "not finite): give the mass properties in SI units")
        if self.b <= 0:
            raise ParameterError(
                f"parameters Lc2={self.Lc2!r} and Ic2={self.Ic2!r} give link 2 no inertia about the waist "
                "(b = Ic2 + m2 Lc2^2 = 0): the mass matrix is singular")
        det0 = (self.Ic1 + self.m1 * self.Lc1**2) * self.b + self.m2 * self.L1**2 * self.Ic2
        if not det0 > 1e-12 * self.a * self.b:
            raise ParameterError(
                f"parameters Lc1={self.Lc1!r}, Ic1={self.Ic1!r} and Ic2={self.Ic2!r} make the mass matrix singular "
                "at q2 = 0 (det M = (Ic1 + m1 Lc1^2) b + m2 L1^2 Ic2 = 0): link 1 needs inertia about the ankle "
                "or link 2 about its centre of mass")

    # --- the note's constants (eqs. 1-3) ---------------------------------------------
    @property
    def a(self) -> float:
        """a = Ic1 + m1 Lc1^2 + m2 L1^2  [kg m^2]."""
        return self.Ic1 + self.m1 * self.Lc1**2 + self.m2 * self.L1**2

    @property
    def b(self) -> float:
        """b = Ic2 + m2 Lc2^2  [kg m^2]."""
        return self.Ic2 + self.m2 * self.Lc2**2

    @property
    def c(self) -> float:
        """c = m2 L1 Lc2  [kg m^2]."""
        return self.m2 * self.L1 * self.Lc2

    @property
    def d(self) -> float:
        """d = -m1 g Lc1 - m2 g L1  [N m]  (negative for an upright robot)."""
        return -self.m1 * self.g * self.Lc1 - self.m2 * self.g * self.L1

    @property
    def e(self) -> float:
        """e = -m2 g Lc2  [N m]."""
        return -self.m2 * self.g * self.Lc2

    @property
    def constants(self) -> tuple[float, float, float, float, float]:
        """(a, b, c, d, e)."""
        return (self.a, self.b, self.c, self.d, self.e)

    @property
    def total_mass(self) -> float:
        return self.m1 + self.m2

    # --- construction ---------------------------------------------------------------
    @classmethod
    def seed_example(cls) -> "AcrobotParams":
        """The note's illustrative example: m = 1, L1 = 1, Lc = 0.5, Ic = 1/12."""
        return cls(m1=1.0, m2=1.0, L1=1.0, Lc1=0.5, Lc2=0.5, Ic1=1.0 / 12.0, Ic2=1.0 / 12.0)

    @classmethod
    def from_mapping(cls, data: dict, source: str = "parameters") -> "AcrobotParams":
        if not isinstance(data, dict):
            raise ParameterError(f"{source}: expected a table of parameters, got {type(data).__name__}")
        if "acrobot" in data and isinstance(data["acrobot"], dict):
            data = data["acrobot"]
        elif isinstance(data.get("identification"), dict):  # RobotTerms' table, beside top-level keys
            data = {k: v for k, v in data.items() if k != "identification"}
        required = ["m1", "m2", "L1", "Lc1", "Lc2", "Ic1", "Ic2"]
        allowed = required + ["g", "robot"]
        missing = [k for k in required if k not in data]
        unknown = sorted(str(k) for k in data if k not in allowed)
        if missing or unknown:
            why = []
            if unknown:
                why.append("unknown parameter(s) " + ", ".join(
                    k + _did_you_mean(k, missing or [a for a in allowed if a not in data]) for k in unknown))
            if missing:
                why.append(f"missing parameter(s) {', '.join(missing)}")
            raise ParameterError(f"{source}: {'; '.join(why)} (the parameters: {', '.join(allowed)})")
        for k, v in data.items():
            if k == "robot":
                if not isinstance(v, str):
                    raise ParameterError(f"{source}: parameter robot={v!r} must be one of {', '.join(ROBOT_KINDS)}")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ParameterError(f"{source}: parameter {k}={v!r} is not a number")
        return cls(**{k: data[k] for k in data})

    @classmethod
    def from_file(cls, path: str | Path) -> "AcrobotParams":
        """Load from a TOML or JSON file with keys m1, m2, L1, Lc1, Lc2, Ic1, Ic2 [, g].

        The keys may sit at the top level or in an ``[acrobot]`` table.
        """
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise ParameterError(f"parameters file {str(path)!r} is not UTF-8 text: {exc.reason}") from None
        except IsADirectoryError:
            raise ParameterError(f"parameters file {str(path)!r} is a folder, not a file") from None
        except OSError as exc:
            raise ParameterError(f"cannot read parameters file {str(path)!r}: {exc.strerror}") from None
        suffix = path.suffix.lower()
        try:
            if suffix == ".json":
                data = json.loads(text)
            elif suffix == ".toml":
                import tomllib

                data = tomllib.loads(text)
            else:
                raise ParameterError(
                    f"parameters file {str(path)!r}: unknown format {suffix!r} (use .toml or .json)"
                )
        except (json.JSONDecodeError, ValueError) as exc:
            if isinstance(exc, ParameterError):
                raise
            raise ParameterError(f"parameters file {str(path)!r} is malformed: {exc}") from None
        return cls.from_mapping(data, source=f"parameters file {str(path)!r}")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def to_toml(self) -> str:
        lines = ["# atlas-balance acrobot parameters (SI units; see docs/conventions.md)", "[acrobot]"]
        for f in fields(self):
            unit, meaning = _FIELD_DOCS[f.name]
            value = getattr(self, f.name)
            text = f'"{value}"' if isinstance(value, str) else repr(value)
            lines.append(f"{f.name} = {text}  # {unit}: {meaning}")
        return "\n".join(lines) + "\n"

    def scaled(self, **factors: float) -> "AcrobotParams":
        """A copy with chosen fields multiplied by factors, e.g. ``scaled(m2=1.3)``."""
        values = self.to_dict()
        for k, f in factors.items():
            if k not in values or k == "robot":
                raise ParameterError(f"unknown parameter {k!r}")
            values[k] = values[k] * f
        return AcrobotParams(**values)


def _did_you_mean(name: str, candidates) -> str:
    """' (did you mean X?)' for the candidate closest to ``name`` (case and '_' aside), or ''."""
    import difflib

    key = lambda k: k.lower().replace("_", "")  # noqa: E731
    by_key = {key(c): c for c in candidates}
    close = difflib.get_close_matches(key(name), list(by_key), n=1, cutoff=0.6)
    return f" (did you mean {by_key[close[0]]}?)" if close else ""


def load_params(spec: str) -> AcrobotParams:
    """``seed-example`` or a path to a TOML/JSON file."""
    if spec in ("seed-example", "seed_example", "seed"):
        return AcrobotParams.seed_example()
    p = Path(spec)
    if p.is_dir():
        raise ParameterError(f"parameters {spec!r} is a folder, not a .toml/.json file")
    if p.suffix.lower() not in (".toml", ".json"):
        raise ParameterError(
            f"unknown parameters preset {spec!r} (use 'seed-example' or a .toml/.json file)"
        )
    return AcrobotParams.from_file(p)


FIELD_DOCS = _FIELD_DOCS


@dataclass(frozen=True)
class RobotTerms:
    """What a params file written by ``identify`` knows beyond the seven mass properties, for
    driving the real robot's joints (its ``[identification]`` table; every entry takes its
    neutral value when absent, so the note's example and a hand-written file work too):

    stance: the stance foot (right | left); posture: {joint: rad}, the frozen posture's joint
    angles (the zero of back_bkx and of the ankle roll); posture_offset: theta0 [rad], the lean of
    the balanced pose from the posture (errata 11); waist_gravity_ff: N m, the static waist
    gravity torque at the balanced pose in the acrobot's tau2 sense (34.3 for Atlas v5);
    waist_limits: back_bkx's URDF range [rad] (lower, upper), effort [N m], velocity [rad/s]
    (inf: none); imu_link, imu_reference: the IMU's link and its world orientation (w, x, y, z)
    at the posture with the foot flat (the zero of the IMU lean).
    """

    stance: str = "right"
    posture: dict = field(default_factory=dict)
    posture_offset: float = 0.0
    waist_gravity_ff: float = 0.0
    waist_lower: float = -math.inf
    waist_upper: float = math.inf
    waist_effort: float = math.inf
    waist_velocity: float = math.inf
    imu_link: str = "pelvis"
    imu_reference: tuple = (1.0, 0.0, 0.0, 0.0)

    def __post_init__(self):
        if self.stance not in ("right", "left"):
            raise ParameterError(f"identification stance={self.stance!r} must be right or left")
        for name in ("posture_offset", "waist_gravity_ff"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(f"identification {name}={v!r} must be a finite number")
        for k, v in self.posture.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(f"identification posture {k}={v!r} must be a finite angle")
        if not self.waist_lower < self.waist_upper:
            raise ParameterError(f"identification waist_limits lower={self.waist_lower!r} must be below "
                                 f"upper={self.waist_upper!r}")
        for name in ("waist_effort", "waist_velocity"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"identification waist_limits {name[6:]}={getattr(self, name)!r} must be > 0")
        q = self.imu_reference
        try:
            q = tuple(float(v) for v in q)
        except (TypeError, ValueError):
            raise ParameterError(f"identification imu_reference={self.imu_reference!r} must be 4 numbers") from None
        if len(q) != 4 or not all(math.isfinite(v) for v in q) or abs(math.sqrt(sum(v * v for v in q)) - 1) > 1e-6:
            raise ParameterError(f"identification imu_reference={self.imu_reference!r} must be a unit quaternion "
                                 "(w, x, y, z)")
        object.__setattr__(self, "imu_reference", q)

    @property
    def ankle_joint(self) -> str:
        return ("r" if self.stance == "right" else "l") + "_leg_akx"

    @property
    def ankle_posture(self) -> float:
        return float(self.posture.get(self.ankle_joint, 0.0))

    @property
    def waist_posture(self) -> float:
        return float(self.posture.get("back_bkx", 0.0))

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_mapping(cls, data: dict, source: str = "parameters") -> "RobotTerms":
        ident = data.get("identification", {}) if isinstance(data, dict) else {}
        if not isinstance(ident, dict):
            raise ParameterError(f"{source}: [identification] must be a table")
        kw = {}
        for k in ("stance", "posture_offset", "waist_gravity_ff", "imu_link", "imu_reference"):
            if k in ident:
                kw[k] = ident[k]
        if "posture" in ident:
            if not isinstance(ident["posture"], dict):
                raise ParameterError(f"{source}: identification posture must be a table of joint angles")
            kw["posture"] = dict(ident["posture"])
        lim = ident.get("waist_limits", {})
        if not isinstance(lim, dict):
            raise ParameterError(f"{source}: identification waist_limits must be a table")
        for k in ("lower", "upper", "effort", "velocity"):
            if k in lim:
                v = lim[k]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                    raise ParameterError(f"{source}: identification waist_limits {k}={v!r} is not a number")
                kw[f"waist_{k}"] = float(v)
        try:
            return cls(**kw)
        except ParameterError as exc:
            raise ParameterError(f"{source}: {exc}") from None


def load_robot_terms(spec: str) -> RobotTerms:
    """The :class:`RobotTerms` of ``seed-example`` (all neutral) or of a TOML/JSON params file."""
    if spec in ("seed-example", "seed_example", "seed"):
        return RobotTerms()
    p = Path(spec)
    AcrobotParams.from_file(p)  # the same checks (and messages) as --params everywhere
    text = p.read_text(encoding="utf-8")
    if p.suffix.lower() == ".json":
        data = json.loads(text)
    else:
        import tomllib

        data = tomllib.loads(text)
    return RobotTerms.from_mapping(data, source=f"parameters file {str(p)!r}")
