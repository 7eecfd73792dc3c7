"""Shared pieces of the thin command line: argument types, error handling, output.

Every subcommand module defines ``register(subparsers)`` which adds its parser and sets
``func=run`` where ``run(args) -> int``.  Expected errors are raised as :class:`UsageError` (or
any of ``USER_ERRORS``) and become one line on stderr with exit status 2, never a traceback.
Output files are written atomically, never half-written: :mod:`atlas_balance.output` (its
helpers are imported here too, for the commands).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from .. import rules
from ..errors import InputError
from ..model.limits import WAIST_LIMIT, WaistLimits
from ..model.params import AcrobotParams, load_params
from ..output import (
    OutputPathError, atomic_path, atomic_write, check_output_folder, check_output_path, json_clean, save_json,
)

__all__ = [
    "UsageError", "USER_ERRORS", "ArgumentParser", "check_suffix", "add_params_arg", "add_limit_args",
    "waist_limits_from_args", "limit_options", "add_estimator_arg", "estimator_from_args", "sensor_error", "add_rate_args", "params_from_args", "print_json", "fail",
    "check_output", "nonempty", "name_list", "LineProgress", "stderr_progress",
    # number types (atlas_balance.rules)
    "ruled", "library_rule", "whole_number", "number_in", "positive_at_most", "numbers", "number", "finite_float",
    "positive_float", "nonnegative_float", "positive_int", "fraction", "duration_arg", "control_rate_arg", "lean_arg",
    "lean_span_arg", "fall_bound_arg", "seed_arg", "workers_arg", "waist_limit_arg", "lean_3d_arg", "duration_3d_arg",
    "push_arg", "lift_arg", "lean_bias_arg", "lean_bias_3d_arg", "noise_arg", "delay_arg", "add_measurement_args",
    # atlas_balance.output's, for the commands
    "OutputPathError", "atomic_path", "atomic_write", "check_output_folder", "check_output_path", "json_clean",
    "save_json",
]


class UsageError(InputError):
    """Bad input from the command line: reported in one line, exit status 2."""


USER_ERRORS = (InputError,)


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Every flag's help ends with its default, unless the help already states it."""

    def _get_help_string(self, action):
        text = action.help or ""
        if ("default" in text or action.default in (None, argparse.SUPPRESS, False)
                or not action.option_strings or text == argparse.SUPPRESS):
            return text
        return f"{text} (default: {action.default})"


class ArgumentParser(argparse.ArgumentParser):
    """argparse that exits 2 with one line (its default also exits 2, with a usage block) and
    shows every flag's default in --help."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(2, f"atlas-balance: error: {message}\n")


# ---------------------------------------------------------------- numbers on the command line
# Every number flag's argparse type reads the text as a number and holds it to a rule of
# atlas_balance.rules: the library's own rule where a library function takes the value, so each
# rule is written once. A refused value is one line naming the flag and its text, exit 2:
# "atlas-balance: error: argument --duration: '-1' must be a finite number > 0".
# For a new flag: a plain kind (finite_float, positive_float, nonnegative_float, fraction,
# positive_int, whole_number(low, high), number_in(low, high), positive_at_most(high, unit),
# numbers(n)), a value the library also takes (duration_arg, lean_arg, seed_arg, workers_arg,
# ...), ruled(rule) for a rule a library module defines, or library_rule("module", "NAME")
# for one whose module the command line should import only when the flag is given.


class _Refused(InputError):
    """A rule's refusal inside an argument type; its ``why`` becomes argparse's message."""


def ruled(rule: rules.Rule, name: str = "number"):
    """The argparse type of a value under ``rule`` (an ``atlas_balance.rules.Rule``, combined
    with ``&``): the text read as a number (a whole number for a whole-number rule), then held to
    the rule. E.g. ``type=ruled(rules.POSITIVE & rules.at_most(10, "s"))``."""
    whole = rule.kind is rules.whole

    def parse(text: str):
        try:
            value = int(text) if whole else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {'whole number' if whole else 'number'}") from None
        try:
            return rule(value, "value", _Refused)
        except _Refused as exc:
            raise argparse.ArgumentTypeError(f"{text!r} {exc.why}") from None

    parse.__name__ = name
    return parse


def library_rule(module: str, name: str):
    """The argparse type of the rule ``name`` of the library module ``module`` (an absolute
    import path), imported when a value is given: the command line starts without it."""
    def parse(text: str):
        import importlib

        return ruled(getattr(importlib.import_module(module), name))(text)

    parse.__name__ = "number"
    return parse


def whole_number(low: int, high: int | None = None):
    """A whole number >= low (and <= high)."""
    return ruled(rules.whole_in(low, high), "whole number")


def number_in(low: float, high: float, low_open: bool = False, high_open: bool = False, unit: str = ""):
    """A finite number in [low, high] (either end open)."""
    return ruled(rules.between(low, high, low_open, high_open, unit))


def positive_at_most(high: float, unit: str = ""):
    """A finite number > 0 and <= high."""
    return ruled(rules.POSITIVE & rules.at_most(high, unit))


def numbers(length: int | None = None, rule: rules.Rule = rules.NUMBER):
    """A comma-separated list of numbers (exactly ``length`` of them, when given), each under
    ``rule``, as a tuple."""
    what = f"{length} comma-separated numbers" if length else "comma-separated numbers"

    def parse(text: str) -> tuple:
        try:
            vals = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} must be {what}") from None
        if length is not None and len(vals) != length:
            raise argparse.ArgumentTypeError(f"{text!r} must be {what}, got {len(vals)}")
        for v in vals:
            try:
                rule(v, "value", _Refused)
            except _Refused as exc:
                raise argparse.ArgumentTypeError(f"{text!r}: {v!r} {exc.why}") from None
        return vals

    parse.__name__ = "numbers"
    return parse


#: any number, inf and nan too (a gain: its gains dataclass checks it)
number = ruled(rules.NUMBER)
finite_float = ruled(rules.FINITE)
positive_float = ruled(rules.POSITIVE)
nonnegative_float = ruled(rules.NON_NEGATIVE)
positive_int = whole_number(1)
fraction = ruled(rules.FRACTION)
#: the library's rules of the values several commands take
duration_arg = ruled(rules.DURATION)
control_rate_arg = ruled(rules.CONTROL_RATE)
lean_arg = ruled(rules.LEAN)
lean_span_arg = ruled(rules.LEAN_SPAN)
fall_bound_arg = ruled(rules.FALL_BOUND)
seed_arg = ruled(rules.SEED, "whole number")
workers_arg = ruled(rules.WORKERS, "whole number")
#: the waist limits' rule (model.limits.waist_limit: > 0, inf for none)
waist_limit_arg = ruled(WAIST_LIMIT)
#: the 3D runs of ``atlas`` and ``ros sim``: the 3D robot's lean rule (atlas.sim.FALL_BOUND), at
#: most 600 s simulated, a push of at most 1e4 N s, a swing-leg lift within +-1 rad
duration_3d_arg = ruled(rules.DURATION & rules.at_most(600, "s"))
push_arg = ruled(rules.magnitude_below(1e4, "|push|", "N s", strict=False))
lift_arg = number_in(-1.0, 1.0, unit="rad")
lean_3d_arg = library_rule("atlas_balance.atlas.sim", "LEAN_RULE")
#: a bias on the measured lean (rules.LEAN_BIAS; a run holds it to its own fall bound too)
lean_bias_arg = ruled(rules.LEAN_BIAS)
#: the 3D robot's: |bias| < its fall bound (atlas.sim.LEAN_BIAS_RULE)
lean_bias_3d_arg = library_rule("atlas_balance.atlas.sim", "LEAN_BIAS_RULE")
#: a noise's standard deviation
noise_arg = ruled(rules.NON_NEGATIVE)
#: a measurement delay [s]: >= 0 here; at most simulation.kernels.MAX_DELAY control periods is
#: held where the control rate is known (rules.delay_within, in the library)
delay_arg = ruled(rules.NON_NEGATIVE)


def add_measurement_args(p: argparse.ArgumentParser, both_angles: bool, lean_bias=lean_bias_arg) -> None:
    """--lean-noise, --lean-rate-noise, --lean-bias, --delay and --seed: the controller's
    measurement errors (read as args.lean_noise, .lean_rate_noise, .lean_bias, .delay, .seed).
    ``both_angles``: the acrobot's noise is on both measured angles and both rates (as
    SimulationOptions.angle_noise and rate_noise are), the 3D robot's on the lean only."""
    g = p.add_argument_group("measurement (the controller's sensor errors; the status always reads the true state)")
    on = ("both measured angles, q1 and q2, as the library's SimulationOptions.angle_noise is"
          if both_angles else "the lean only, not the waist angle")
    on_rate = ("both measured rates, as SimulationOptions.rate_noise is" if both_angles
               else "the lean rate only, not the waist rate")
    g.add_argument("--lean-noise", type=noise_arg, default=0.0, metavar="RAD",
                   help=f"std of white noise on the measured {'angles' if both_angles else 'lean'} [rad], one draw "
                        f"per control tick: in the {'acrobot' if both_angles else '3D'} simulation on {on} (default 0)")
    g.add_argument("--lean-rate-noise", type=noise_arg, default=0.0, metavar="RAD/S",
                   help=f"std of white noise on the measured {'rates' if both_angles else 'lean rate'} [rad/s]: "
                        f"on {on_rate} (default 0)")
    g.add_argument("--lean-bias", type=lean_bias, default=0.0, metavar="RAD",
                   help="bias on the measured lean [rad]: measured q1 = true q1 + bias (+ = to the robot's left; "
                        "docs/conventions.md; default 0)")
    g.add_argument("--delay", type=delay_arg, default=0.0, metavar="S",
                   help="measurement delay [s], rounded to whole control periods, at most 63 of them: the "
                        "controller sees the state of that many ticks earlier (the first one before that; default 0)")
    g.add_argument("--seed", type=seed_arg, default=0, metavar="N", help="seed of the noise (default 0)")


class LineProgress:
    """``progress(done, total, text)`` as lines on stderr, at most one a second, only when stderr
    is a terminal (and not ``quiet``)."""

    def __init__(self, label: str, quiet: bool = False, stream=None, every: float = 1.0):
        import time

        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = (not quiet) and bool(isatty and isatty())
        self.label = label
        self.every = every
        self._last = -math.inf
        self.t0 = time.perf_counter()

    def __call__(self, done: int, total: int, text: str = "") -> None:
        import time

        if not self.enabled:
            return
        now = time.perf_counter()
        if done < total and now - self._last < self.every:
            return
        self._last = now
        self.stream.write(f"{self.label}: {done}/{total} ({now - self.t0:.0f} s) {text}\n")
        self.stream.flush()


def stderr_progress(label: str, quiet: bool = False):
    """A progress callable printing time-stamped lines on stderr (None when ``quiet``): long
    commands report where they are by default."""
    if quiet:
        return None
    import time

    start = time.perf_counter()

    def say(msg):
        print(f"[{label} {time.perf_counter() - start:6.1f} s] {msg}", file=sys.stderr, flush=True)

    return say


def check_suffix(flag: str, path: str | None, *suffixes: str) -> None:
    """UsageError unless the output ``path`` (if given) ends in one of ``suffixes`` (any case):
    checked before any work, so a wrong name never costs a run."""
    if path is not None and not path.lower().endswith(suffixes):
        names = suffixes[0] if len(suffixes) == 1 else ", ".join(suffixes[:-1]) + " or " + suffixes[-1]
        raise UsageError(f"{flag} {path!r} must end in {names}")


def check_output(flag: str, path: str | None, *suffixes: str) -> None:
    """Everything about an output file flag, before any work: not empty, one of ``suffixes``
    (if given), and a place where a file can be written (:func:`check_output_path`)."""
    if path is None:
        return
    if not path.strip():
        raise UsageError(f"{flag} is empty (give a file name)")
    if suffixes:
        check_suffix(flag, path, *suffixes)
    check_output_path(path, flag)


def nonempty(flag: str, text: str | None) -> str | None:
    """``text`` unless it is an empty (or blank) string given on the command line."""
    if text is not None and not text.strip():
        raise UsageError(f"{flag} is empty")
    return text


def name_list(flag: str, text: str | None) -> list[str] | None:
    """'a,b' -> ['a', 'b'] (None stays None); a spec that names nothing ('', ',') is an error."""
    if text is None:
        return None
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise UsageError(f"{flag} {text!r} names nothing (it is empty)")
    return names


def add_params_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", default="seed-example", metavar="seed-example|FILE",
                   help="acrobot parameters: the note's example or a TOML/JSON file")


#: WaistLimits field -> its flag, metavar and help
LIMIT_FLAGS = {
    "tau_max": ("--tau-max", "NM", "waist torque limit [N m]"),
    "q2_max": ("--q2-limit", "RAD", "waist joint limit |q2| [rad]"),
    "q2d_max": ("--q2d-limit", "RAD/S", "waist rate limit |q2_dot| [rad/s]"),
}


def add_limit_args(p: argparse.ArgumentParser, rate: bool = True, free: str = "") -> None:
    """--tau-max, --q2-limit and (with rate) --q2d-limit: the waist limits (each > 0, default none,
    ``free`` saying what a free one means), read by :func:`waist_limits_from_args`."""
    for name, (flag, metavar, text) in LIMIT_FLAGS.items():
        if name != "q2d_max" or rate:
            p.add_argument(flag, dest=name, type=waist_limit_arg, default=math.inf, metavar=metavar,
                           help=f"{text} (default: none{free})")


def waist_limits_from_args(args) -> WaistLimits:
    """The waist limits of the flags :func:`add_limit_args` added (inf for one not added)."""
    return WaistLimits(**{name: getattr(args, name, math.inf) for name in LIMIT_FLAGS})


def limit_options(args):
    """simulate's default options with the waist limit flags (and --estimator, where given)."""
    from ..simulation import SimulationOptions

    return SimulationOptions(estimator=estimator_from_args(args)).with_limits(waist_limits_from_args(args))


ESTIMATOR_CHOICES = ("auto", "kf", "none")


def add_estimator_arg(p: argparse.ArgumentParser, robot: bool = False) -> None:
    """--estimator auto|kf|none: the state estimator between the measurement and the controller."""
    auto = ("kf (a robot's sensors are never perfect)" if robot else
            "kf when the run has sensor noise, bias or delay, none for a perfect sensor")
    p.add_argument("--estimator", choices=ESTIMATOR_CHOICES, default="auto",
                   help=f"the controller reads the Kalman filter's estimate (kf) or the raw measurement (none); "
                        f"auto: {auto} (docs/estimation.md)")


def sensor_error(args) -> bool:
    """Whether the flags give the measurement noise, a bias or a delay."""
    return any(getattr(args, n, None) for n in ("lean_noise", "lean_rate_noise", "lean_bias", "delay"))


def estimator_from_args(args, sensor_error: bool = False, robot: bool = False) -> str:
    """--estimator resolved: auto is kf on a robot or with sensor errors, else none."""
    v = getattr(args, "estimator", "none")
    if v == "auto":
        return "kf" if (robot or sensor_error) else "none"
    return v


def add_rate_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--control-rate", type=control_rate_arg, default=1000.0, metavar="HZ",
                   help="controller rate [Hz] (default 1000)")
    p.add_argument("--physics-dt", type=positive_float, default=None, metavar="S",
                   help="integrator step [s] (default: control period / 4)")


def params_from_args(args) -> AcrobotParams:
    return load_params(args.params)


def print_json(obj) -> None:
    print(json.dumps(json_clean(obj), indent=2))


def fail(message: str) -> int:
    print(f"atlas-balance: error: {message}", file=sys.stderr)
    return 2


# ---------------------------------------------------------------- controllers from the registry


def gain_flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_controller_args(p: argparse.ArgumentParser, choices: tuple[str, ...], default: str | None = "sliding-pd",
                        flag: str = "--controller", robot: bool = False) -> None:
    """--controller (a registered name among ``choices`` or an import path module:factory) and a
    flag for every gain of those controllers, generated from their gains dataclasses."""
    from ..controllers import get

    if flag:
        p.add_argument(flag, default=default, metavar="NAME",
                       help=f"controller: {', '.join(choices)}, or module:factory for your own: "
                            f"{FACTORY_HELP} (default: {default})")
        add_estimator_arg(p, robot=robot)
    g = p.add_argument_group("gains (flags of every controller; defaults scale with the robot: docs/gains.md)")
    seen: dict[str, list[str]] = {}
    fields_by_name = {}
    for name in choices:
        for f in get(name).gain_fields():
            seen.setdefault(f.name, []).append(name)
            fields_by_name[f.name] = f
    for gname, f in fields_by_name.items():
        meta, owners = f.metadata, seen[gname]
        text = f"{meta.get('help', gname)} [{meta.get('unit', '-')}] ({', '.join(owners)})"
        flags = [gain_flag(gname)] + ([meta["flag"]] if meta.get("flag") else [])
        if isinstance(f.default, bool):
            g.add_argument(*flags, dest=gname, action="store_true", default=None, help=text)
        elif "length" in meta:
            g.add_argument(*flags, dest=gname, type=numbers(meta["length"]), metavar="A,B,...", help=text)
        else:
            g.add_argument(*flags, dest=gname, type=number, metavar="X", help=text)
    p.set_defaults(_gain_names=tuple(fields_by_name))


def gains_from_args(name: str, args) -> dict:
    """The gain flags given on the command line, checked against the controller's gains."""
    from ..controllers import get

    given = {k: getattr(args, k) for k in getattr(args, "_gain_names", ()) if getattr(args, k, None) is not None}
    if ":" in name:
        if given:
            raise UsageError(f"gain flags ({', '.join(gain_flag(k) for k in given)}) apply to registered "
                             f"controllers, not to {name!r}")
        return {}
    own = {f.name for f in get(name).gain_fields()}
    foreign = [k for k in given if k not in own]
    if foreign:
        raise UsageError(f"controller {name!r} takes no gain(s) {', '.join(gain_flag(k) for k in foreign)}")
    return given


#: what ``module:factory`` means, for the --help of every flag that takes one
FACTORY_HELP = ("factory(params) returns a controller object (a class whose constructor takes the params "
                "will do); module.py is looked for in the current folder first, as python -m does "
                "(docs/extending.md)")

#: source file -> import path of the modules loaded by :func:`load_factory`: an exception
#: raised in one of them is the user's code failing, reported in one line (:func:`user_code_failure`)
USER_MODULE_FILES: dict[str, str] = {}


def where_raised(exc: BaseException) -> str:
    """'file.py:LINE' where a user's code raised ``exc``: the innermost frame of its traceback in
    a module :func:`load_factory` loaded, else the innermost outside this package and the import
    machinery; '' when there is none (a call that failed on its signature)."""
    import importlib
    import os
    import traceback

    machinery = (os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep,  # this package
                 os.path.dirname(os.path.abspath(importlib.__file__)) + os.sep)
    frames = [f for f in traceback.extract_tb(exc.__traceback__)
              if not f.filename.startswith("<frozen") and not os.path.abspath(f.filename).startswith(machinery)]
    own = [f for f in frames if os.path.abspath(f.filename) in USER_MODULE_FILES]
    f = (own or frames or [None])[-1]
    return "" if f is None else f"{os.path.basename(f.filename)}:{f.lineno}"


def user_code_failure(exc: BaseException) -> str | None:
    """The one-line report of ``exc`` when it was raised in a module of a ``module:factory``
    (a user's controller failing as it runs), else None (not the user's code: a traceback)."""
    import os
    import re
    import traceback

    frames = [(f.filename, f.lineno) for f in traceback.extract_tb(exc.__traceback__)]
    remote = getattr(exc.__cause__, "tb", None)  # raised on a worker process: its traceback's text
    if isinstance(remote, str):
        frames += [(m[1], int(m[2])) for m in re.finditer(r'File "([^"]+)", line (\d+)', remote)]
    own = [(os.path.abspath(name), line) for name, line in frames if os.path.abspath(name) in USER_MODULE_FILES]
    if not own:
        return None
    name, line = own[-1]
    return (f"the controller of {USER_MODULE_FILES[name]!r} raised {type(exc).__name__}: {exc}, "
            f"at {os.path.basename(name)}:{line}")


def _raised(exc: BaseException) -> str:
    where = "" if isinstance(exc, SyntaxError) else where_raised(exc)  # a SyntaxError names its line
    return f"{type(exc).__name__}: {exc}" + (f", at {where}" if where else "")


def _look_in_current_folder() -> None:
    """Put the current folder first on the import path, as ``python -m`` does (the installed
    ``atlas-balance`` script starts with its own folder there instead)."""
    import os

    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)


def load_factory(path: str, flag: str = "--controller"):
    """The callable named by the import path ``module:factory`` (see FACTORY_HELP), its module
    imported from the current folder first."""
    import importlib
    import os

    module, _, attr = path.partition(":")
    if not module or not attr:
        raise UsageError(f"{flag} {path!r}: an import path must look like module:factory")
    if module.endswith(".py") or "/" in module or os.sep in module:
        name = os.path.basename(module)[:-3] if module.endswith(".py") else os.path.basename(module)
        raise UsageError(f"{flag} {path!r}: give the module's name, not a file: {name}:{attr}, run from the "
                         "folder that holds the file")
    _look_in_current_folder()
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        missing = getattr(exc, "name", None) or ""
        if isinstance(exc, ModuleNotFoundError) and (module == missing or module.startswith(missing + ".")):
            raise UsageError(f"{flag} {path!r}: no module {missing!r} in the current folder {os.getcwd()!r} "
                             "nor on the import path") from None
        raise UsageError(f"{flag} {path!r}: importing {module!r} failed ({_raised(exc)})") from None
    except Exception as exc:  # the user's module fails as it is imported (SyntaxError, NameError, ...)
        raise UsageError(f"{flag} {path!r}: importing {module!r} failed ({_raised(exc)})") from None
    if getattr(mod, "__file__", None):
        USER_MODULE_FILES[os.path.abspath(mod.__file__)] = path
    obj = getattr(mod, attr, None)
    if obj is None:
        raise UsageError(f"{flag} {path!r}: module {module!r} ({getattr(mod, '__file__', None) or 'no file'}) "
                         f"has no {attr!r}")
    if not callable(obj):
        raise UsageError(f"{flag} {path!r}: {attr!r} is a {type(obj).__name__}, not a callable; "
                         "factory(params) must return a controller")
    return obj


def factory_controller(path: str, params, flag: str = "--controller"):
    """The controller ``factory(params)`` of the import path ``module:factory``, checked to have
    the controller interface: whatever the factory raises, or a return value that is no
    controller, is a UsageError naming the factory and the cause."""
    from ..controllers import ControllerInterfaceError, check_controller

    factory = load_factory(path, flag)
    try:
        ctrl = factory(params)
    except Exception as exc:
        raise UsageError(f"{flag} {path!r}: calling it with the params failed ({_raised(exc)}); factory(params) "
                         "must return a controller (docs/extending.md)") from None
    try:
        check_controller(ctrl)
    except ControllerInterfaceError as exc:
        raise UsageError(f"{flag} {path!r}: what it returned is not a controller ({exc})") from None
    return ctrl


def controller_from_args(args, params, choices: tuple[str, ...], attr: str = "controller", limits=None):
    """(name, controller object) from --controller and the gain flags; ``limits`` (the run's
    waist limits, anything ``WaistLimits.of`` reads) set the planning limits of a controller
    that has them (limit-aware) unless its gain flags do."""
    from ..controllers import UnknownControllerError, get

    name = getattr(args, attr)
    if ":" in name:
        gains_from_args(name, args)
        return name, factory_controller(name, params)
    try:
        spec = get(name, choices)
    except UnknownControllerError as exc:
        raise UsageError(f"{exc}, or module:factory for your own (docs/extending.md)") from None
    return name, spec.make(params, limits=limits, **gains_from_args(name, args))


def split_ros_args(argv: list[str]) -> tuple[list[str], list[str] | None]:
    """(the command's own arguments, the ROS arguments or None): as for any ROS 2 node, what
    follows ``--ros-args`` up to a lone ``--`` (or the end) is rclpy's (``-p``, ``--params-file``,
    ``-r``); several such sections are joined."""
    own: list[str] = []
    ros: list[str] | None = None
    inside = False
    for tok in argv:
        if tok == "--ros-args":
            inside = True
            ros = ros if ros is not None else []
        elif inside and tok == "--":
            inside = False
        elif inside:
            ros.append(tok)
        else:
            own.append(tok)
    if ros:
        check_ros_args(ros)
    return own, ros


#: ROS arguments that take a value, and what the value must hold (rcl's syntax)
_ROS_VALUE_FLAGS = {"-p": ":=", "--param": ":=", "-r": ":=", "--remap": ":=", "--params-file": "",
                    "--log-level": "", "-e": "", "--enclave": "", "--log-config-file": ""}


def check_ros_args(ros: list[str]) -> None:
    """The ROS arguments' shape, before rclpy (whose parser logs its own line before the error):
    each of -p, -r, --params-file, --log-level with its value, -p and -r as NAME:=VALUE, a params
    file that exists. UsageError naming the bad one; unknown arguments are rclpy's to name."""
    i = 0
    while i < len(ros):
        flag = ros[i]
        if flag in _ROS_VALUE_FLAGS:
            if i + 1 >= len(ros) or ros[i + 1].startswith("--"):
                raise UsageError(f"--ros-args {flag} needs a value"
                                 + (" NAME:=VALUE" if _ROS_VALUE_FLAGS[flag] else ""))
            value = ros[i + 1]
            if _ROS_VALUE_FLAGS[flag] and (":=" not in value or value.startswith(":=")):
                raise UsageError(f"--ros-args {flag} {value!r} must be NAME:=VALUE")
            if flag == "--params-file" and not os.path.isfile(value):
                raise UsageError(f"--ros-args --params-file {value!r}: no such file")
            i += 2
        else:
            i += 1


_NEGATIVE_VALUE = None


def join_negative_values(argv: list[str]) -> list[str]:
    """``--q2d -inf`` and ``--Q -1,1,1,1``: argparse reads a value that starts with '-' and is not
    a plain number as an option; join such a value to its flag (``--Q=-1,1,1,1``)."""
    import re

    global _NEGATIVE_VALUE
    if _NEGATIVE_VALUE is None:
        _NEGATIVE_VALUE = re.compile(r"^-(inf(inity)?|nan|\d|\.\d)[\w.,+\-]*$", re.IGNORECASE)
    out: list[str] = []
    for tok in argv:
        if out and _NEGATIVE_VALUE.match(tok) and out[-1].startswith("--") and "=" not in out[-1]:
            out[-1] = f"{out[-1]}={tok}"
        else:
            out.append(tok)
    return out
