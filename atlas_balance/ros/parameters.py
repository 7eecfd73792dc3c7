"""The controller node's ROS parameters, as plain code testable without rclpy.

Every setting of :class:`~atlas_balance.ros.logic.ControllerConfig` and every gain of the
running controller is a parameter of the node ``atlas_balance_controller``. The command line's
flags give their initial values; ``--ros-args -p NAME:=VALUE`` and ``--params-file`` override
those, as for any rclpy node; a parameter YAML is keyed by the node's name (or ``/**``).

* **live** settings (:data:`LIVE`) and the gains are applied while the node runs: a setting at
  the next state, a gain by building the controller anew with it and handing over at the next
  state (the new controller reset from the measured state, as after a watchdog hold);
* the others are **read-only** (:attr:`Setting.live` False: the subscriptions, the clock, the
  controller's structure are made when the node starts) and refused by rclpy's read-only check;
  their description says to restart the node with ``-p NAME:=VALUE``.

An optional number (``rate``, ``period``, ``max_age``, ``duration``) is ``0.0`` for "not given"
(a ROS parameter has a type, not None). Each value is held to the same rule as its flag
(:mod:`atlas_balance.rules`), in the same words.
"""

from __future__ import annotations

import array
import re
from dataclasses import dataclass, fields, replace

from .. import rules
from ..errors import InputError
from .logic import COMMAND_INTERFACES, ControllerConfig


class ParameterRefused(InputError):
    """A parameter value that breaks its setting's rule (at start: exit 2 with this line)."""


TOPIC = re.compile(r"/?[A-Za-z~][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*")


@dataclass(frozen=True)
class Setting:
    """One setting of the node as a parameter: its name (the ControllerConfig field), whether
    it applies live, the words of its description, and what a value must be."""

    name: str
    live: bool
    description: str
    rule: rules.Rule | None = None  # a number's rule (None: a bool, a choice or a topic)
    choices: tuple[str, ...] = ()
    optional: bool = False  # 0.0 means "not given" (None in ControllerConfig)
    topic: bool = False

    def refusal(self, value) -> str | None:
        """Why ``value`` is not a value of this setting (None: it is)."""
        if self.choices:
            return None if value in self.choices else f"{self.name}={value!r} must be one of {', '.join(self.choices)}"
        if self.topic:
            ok = isinstance(value, str) and TOPIC.fullmatch(value)
            return None if ok else f"{self.name}={value!r} is not a ROS topic name"
        if self.rule is None:  # a switch
            return None if isinstance(value, bool) else f"{self.name}={value!r} must be true or false"
        if self.optional and isinstance(value, (int, float)) and not isinstance(value, bool) and value == 0:
            return None
        try:
            self.rule(value, self.name, ParameterRefused)
        except ParameterRefused as exc:
            return str(exc) + (" (0: not given)" if self.optional else "")
        return None


_S = "read when the node starts; restart the node with -p {name}:=VALUE to change it"

SETTINGS: tuple[Setting, ...] = (
    Setting("lean_source", False, "q1 from the pelvis IMU (imu) or the stance ankle angle, foot flat (ankle)",
            choices=("imu", "ankle")),
    Setting("rate", False, "Hz: command the latest state on a timer at this rate; 0: once per state",
            rules.POSITIVE & rules.at_most(10000, "Hz"), optional=True),
    Setting("period", False, "s: the control period the controller is reset with; 0: the median interval of "
                             "the first state stamps", rules.POSITIVE & rules.at_most(1, "s"), optional=True),
    Setting("timeout", True, "s: watchdog, hold when no fresh state for this long (steady clock)",
            rules.POSITIVE & rules.at_most(10, "s")),
    Setting("max_age", True, "s: a state older than this by the node clock is stale; 0: the timeout",
            rules.POSITIVE, optional=True),
    Setting("pair_tolerance", True, "s: /joint_states and /imu/data stamps this close make a pair",
            rules.between(0, 1, unit="s")),
    Setting("hold_damping", True, "N m s/rad: the damping of a hold", rules.between(0, 1e9)),
    Setting("feed_forward", True, "add the params file's waist gravity feed-forward to the effort"),
    Setting("inactive", False, "start configured and inactive, for a lifecycle manager to activate"),
    Setting("duration", False, "s: stop after this long; 0: run until stopped", rules.POSITIVE, optional=True),
    Setting("joint_states_topic", False, "the robot's sensor_msgs/JointState (relative: in the node's namespace)",
            topic=True),
    Setting("imu_topic", False, "the pelvis sensor_msgs/Imu (relative: in the node's namespace)", topic=True),
    Setting("command_interface", False, "what back_bkx's ros2_control controller takes: pd (five interfaces), "
                                        "effort (JointGroupEffortController) or position (JointGroupPositionController)",
            choices=COMMAND_INTERFACES),
    Setting("position_stiffness", False, "N m/rad: the stiffness of the joint's own position servo (command_interface "
                                         "position)", rules.POSITIVE),
    Setting("position_damping", False, "N m s/rad: the damping of the joint's own position servo", rules.NON_NEGATIVE),
    Setting("command_topic", False, "back_bkx's std_msgs/Float64MultiArray command (relative: in the node's "
                                    "namespace)", topic=True),
)
BY_NAME = {s.name: s for s in SETTINGS}
#: the settings applied while the node runs
LIVE = frozenset(s.name for s in SETTINGS if s.live)
#: rclpy's own: the node's clock. Read when the node starts (the stamp checks depend on it)
USE_SIM_TIME = "use_sim_time"

_CONFIG_FIELDS = {f.name for f in fields(ControllerConfig)}
assert set(BY_NAME) <= _CONFIG_FIELDS, "every setting is a ControllerConfig field"
assert _CONFIG_FIELDS - set(BY_NAME) == {USE_SIM_TIME}, "every ControllerConfig field is a parameter"


def description(s: Setting) -> str:
    return s.description + ("" if s.live else "; " + _S.format(name=s.name))


def initial_values(cfg: ControllerConfig) -> dict:
    """The parameters' initial values from the command line's settings (None as 0.0)."""
    out = {}
    for s in SETTINGS:
        v = getattr(cfg, s.name)
        out[s.name] = 0.0 if v is None else (float(v) if s.rule is not None else v)
    return out


def config_with(cfg: ControllerConfig, values: dict) -> ControllerConfig:
    """``cfg`` with the parameter ``values`` (a mapping name -> value, any subset of the
    settings and use_sim_time); ParameterRefused naming the first bad one."""
    changes = {}
    for name, v in values.items():
        if name == USE_SIM_TIME:
            if not isinstance(v, bool):
                raise ParameterRefused(f"{USE_SIM_TIME}={v!r} must be true or false")
            changes[name] = v
            continue
        s = BY_NAME.get(name)
        if s is None:
            raise ParameterRefused(f"{name!r} is not a setting of the controller node")
        why = s.refusal(v)
        if why:
            raise ParameterRefused(why)
        changes[name] = None if s.optional and v == 0 else (float(v) if s.rule is not None else v)
    new = replace(cfg, **changes)
    if new.rate is not None and new.period is not None:
        raise ParameterRefused("period is the timer's period with rate: give one of them (the other 0)")
    return new


# ------------------------------------------------------------------ gains


def gain_values(spec, params, limits=None, given: dict | None = None) -> dict:
    """The running controller's gains as parameter values: what ``spec.make(params,
    limits=limits, **given)`` builds (the robot's defaults, the run's limits, the flags), each a
    float, a bool or a list of floats (a tuple gain). {} for a controller without gains."""
    if spec is None or spec.gains is None:
        return {}
    g = spec.gains(**{**spec.default_gains(params), **spec.limit_defaults(limits), **(given or {})})
    out = {}
    for f in spec.gain_fields():
        v = getattr(g, f.name)
        if isinstance(v, bool):
            out[f.name] = v
        elif isinstance(v, (tuple, list)):
            out[f.name] = [float(x) for x in v]
        else:
            out[f.name] = float(v)
    return out


def as_gain(value):
    """A gain parameter's value as the controller takes it (a list, or rclpy's array, as a tuple)."""
    if isinstance(value, (list, tuple, array.array)):
        return tuple(float(x) for x in value)
    return value


#: why use_sim_time (rclpy's, so not marked read-only by the node's declaration) is refused live
USE_SIM_TIME_LIVE = (f"{USE_SIM_TIME} is read when the node starts (its clock and the stamp checks): restart the "
                     f"node with -p {USE_SIM_TIME}:=true|false")
