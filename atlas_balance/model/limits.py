"""The waist limits under one name (docs/conventions.md, "Waist limits").

:class:`WaistLimits` (tau_max [N m], q2_max [rad], q2d_max [rad/s]; inf: no limit) is what the
simulator holds a run to (``SimulationOptions``' ``tau_max``, ``q2_limit``, ``q2d_limit``), what
the optimiser holds a motion to (``analysis.limit.Limits``, with the fall bound) and what a
controller plans with (``ControllerSpec.limit_gains``). One rule for each value
(:func:`waist_limit`): a number > 0, inf for none.

From a robot's URDF terms (:class:`~atlas_balance.model.params.RobotTerms`), one derivation:
:func:`joint_limits` is back_bkx's own limits in acrobot terms (what a plant's actuator is held
to), :func:`planning_limits` those less what the loop and the status rule take from them (what
a controller can count on).
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import ClassVar

from ..errors import InputError
from ..rules import Rule


class WaistLimitError(InputError):
    """A waist limit that is not a number > 0 (inf: none), or limits that cannot be read."""


WAIST_FIELDS = ("tau_max", "q2_max", "q2d_max")
UNITS = {"tau_max": "N m", "q2_max": "rad", "q2d_max": "rad/s"}
#: the keywords of ``SimulationOptions`` for the same three (its public spelling)
OPTION_NAMES = {"tau_max": "tau_max", "q2_max": "q2_limit", "q2d_max": "q2d_limit"}
#: what every refused limit is told
RULE = "must be a number > 0 (inf: no limit; for a waist that does nothing use the controller 'none')"
#: rad: the status rule counts back_bkx this close to a stop of its range as at the limit (the 3D
#: plant's range is a hard stop the joint rests against, so it is never passed, only reached)
JOINT_MARGIN = 1e-3


def deprecated(message: str) -> None:
    """A DeprecationWarning attributed to the first caller outside the package (so that Python
    shows it for the user's own code, wherever inside the package the old spelling is read)."""
    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    frame, level = sys._getframe(1), 2
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(package + os.sep):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, DeprecationWarning, stacklevel=level)


#: the rule of every waist limit (atlas_balance.rules.Rule: the command line's flags use it too)
WAIST_LIMIT = Rule(RULE, lambda v: v > 0)


def waist_limit(name: str, value, error: type = WaistLimitError) -> float:
    """``value`` as a float when it is a number > 0 (inf allowed: no limit); else ``error``
    naming ``name`` and the value."""
    return WAIST_LIMIT(value, name, error)


@dataclass(frozen=True)
class WaistLimits:
    """The waist's torque, angle and rate limits [N m, rad, rad/s], each > 0, inf for none."""

    tau_max: float = math.inf
    q2_max: float = math.inf
    q2d_max: float = math.inf

    #: the error a value breaking the rule raises (a subclass may name its own family)
    error: ClassVar[type] = WaistLimitError

    def __post_init__(self):
        for name in WAIST_FIELDS:
            object.__setattr__(self, name, waist_limit(name, getattr(self, name), self.error))

    @staticmethod
    def of(limits) -> "WaistLimits":
        """The waist limits of ``limits``: a WaistLimits (of a subclass such as
        ``analysis.limit.Limits``: its waist part), an object whose ``limits`` is one
        (``SimulationOptions``, ``atlas.AtlasBalance``), or a mapping or an object with tau_max,
        q2_max, q2d_max (absent or None: inf). ``SimulationOptions``' spelling q2_limit,
        q2d_limit in a mapping or object is read with a DeprecationWarning."""
        if isinstance(limits, WaistLimits):
            return limits if type(limits) is WaistLimits else WaistLimits(*(getattr(limits, k) for k in WAIST_FIELDS))
        own = getattr(limits, "limits", None)
        if isinstance(own, WaistLimits):
            return WaistLimits.of(own)
        old = {k: v for k, v in OPTION_NAMES.items() if k != v}
        if isinstance(limits, Mapping):
            unknown = sorted(set(limits) - set(WAIST_FIELDS) - set(old.values()), key=str)
            if unknown:
                raise WaistLimitError(f"limits {dict(limits)!r}: no waist limit named {', '.join(map(repr, unknown))} "
                                      f"(the limits: {', '.join(WAIST_FIELDS)})")
            get = limits.get
        elif any(hasattr(limits, k) for k in (*WAIST_FIELDS, *old.values())):
            def get(k):
                return getattr(limits, k, None)
        else:
            raise WaistLimitError(f"limits={limits!r} is not a WaistLimits, nor a mapping or an object with "
                                  f"{', '.join(WAIST_FIELDS)}")
        values = {k: get(k) for k in WAIST_FIELDS}
        for new, name in old.items():
            v = get(name)
            if v is not None:
                deprecated(f"limits {name}={v!r}: the waist limit is spelt {new} (WaistLimits.{new}); "
                           f"{name} is SimulationOptions' keyword")
                if values[new] is None:
                    values[new] = v
        return WaistLimits(**{k: math.inf if v is None else v for k, v in values.items()})

    @staticmethod
    def from_options(options) -> "WaistLimits":
        """The waist limits in ``SimulationOptions``' spelling: a SimulationOptions, or the mapping
        of one (``to_dict()``, a result's recorded ``options``; absent or None: inf)."""
        get = options.get if isinstance(options, Mapping) else (lambda k: getattr(options, k, None))
        values = {k: get(name) for k, name in OPTION_NAMES.items()}
        return WaistLimits(**{k: math.inf if v is None else v for k, v in values.items()})

    def options(self) -> dict:
        """These limits as ``SimulationOptions`` keywords ({tau_max, q2_limit, q2d_limit})."""
        return {OPTION_NAMES[k]: getattr(self, k) for k in WAIST_FIELDS}

    def to_dict(self) -> dict:
        return asdict(self)

    def __getitem__(self, key):
        deprecated(f"limits[{key!r}]: WaistLimits are read as attributes, limits.{key}")
        if key not in self.__dataclass_fields__:
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key, default=None):
        deprecated(f"limits.get({key!r}): WaistLimits are read as attributes, limits.{key}")
        return getattr(self, key) if key in self.__dataclass_fields__ else default


def joint_limits(terms) -> WaistLimits:
    """back_bkx's URDF limits in acrobot terms (``terms``: a RobotTerms): its effort, the nearer
    stop of its range from the posture (q2 = -(back_bkx - posture)), its velocity; each inf where
    the URDF gives none. Nothing is subtracted: what a plant's actuator is held to."""
    post, lo, hi = terms.waist_posture, terms.waist_lower, terms.waist_upper
    if not lo < post < hi:
        raise WaistLimitError(f"back_bkx posture {post!r} rad is not inside its range [{lo!r}, {hi!r}] rad")
    return WaistLimits(terms.waist_effort, min(post - lo, hi - post), terms.waist_velocity)


def planning_limits(terms, joint_margin: float = JOINT_MARGIN) -> WaistLimits:
    """What a controller can count on toward either side, from the URDF terms: :func:`joint_limits`
    less |``waist_gravity_ff``| in torque (the loop adds that static feed-forward to the command
    before the effort clip, so toward the side the load pulls to only the effort less it is left)
    and less ``joint_margin`` in range (the status rule's joint_limit, JOINT_MARGIN before a stop);
    the velocity as it is (the command's velocity is clipped to it)."""
    joint = joint_limits(terms)
    ff = abs(terms.waist_gravity_ff)
    if not joint.tau_max > ff:
        raise WaistLimitError(f"back_bkx effort {joint.tau_max!r} N m leaves no torque beyond the static gravity "
                              f"feed-forward {ff!r} N m")
    if not joint.q2_max > joint_margin:
        raise WaistLimitError(f"back_bkx's range leaves {joint.q2_max!r} rad from the posture, not more than the "
                              f"status margin {joint_margin!r} rad")
    return WaistLimits(joint.tau_max - ff, joint.q2_max - joint_margin, joint.q2d_max)


__all__ = ["WaistLimits", "WaistLimitError", "waist_limit", "joint_limits", "planning_limits", "JOINT_MARGIN",
           "WAIST_FIELDS", "OPTION_NAMES", "UNITS", "RULE", "WAIST_LIMIT"]
