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
import sys

from ..errors import InputError
from ..model.params import AcrobotParams, load_params
from ..output import (
    OutputPathError, atomic_path, atomic_write, check_output_path, json_clean, save_json,
)

__all__ = [
    "UsageError", "USER_ERRORS", "ArgumentParser", "finite_float", "nonneg_float_or_inf", "check_suffix",
    "positive_float", "positive_int", "add_params_arg", "add_limit_args", "add_rate_args",
    "params_from_args", "print_json", "fail",
    # atlas_balance.output's, for the commands
    "OutputPathError", "atomic_path", "atomic_write", "check_output_path", "json_clean", "save_json",
]


class UsageError(InputError):
    """Bad input from the command line: reported in one line, exit status 2."""


USER_ERRORS = (InputError,)


class ArgumentParser(argparse.ArgumentParser):
    """argparse that exits 2 with one line (its default also exits 2, with a usage block)."""

    def error(self, message):
        self.exit(2, f"atlas-balance: error: {message}\n")


def finite_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return v


def nonneg_float_or_inf(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if math.isnan(v) or v < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return v


def check_suffix(flag: str, path: str | None, *suffixes: str) -> None:
    """UsageError unless the output ``path`` (if given) ends in one of ``suffixes`` (any case):
    checked before any work, so a wrong name never costs a run."""
    if path is not None and not path.lower().endswith(suffixes):
        names = suffixes[0] if len(suffixes) == 1 else ", ".join(suffixes[:-1]) + " or " + suffixes[-1]
        raise UsageError(f"{flag} {path!r} must end in {names}")


def positive_float(text: str) -> float:
    v = finite_float(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return v


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return v


def add_params_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", default="seed-example", metavar="seed-example|FILE",
                   help="acrobot parameters: the note's example or a TOML/JSON file")


def add_limit_args(p: argparse.ArgumentParser, rate: bool = True) -> None:
    """--tau-max, --q2-limit and (with rate) --q2d-limit, each >= 0, default none (inf)."""
    p.add_argument("--tau-max", type=nonneg_float_or_inf, default=math.inf, metavar="NM",
                   help="waist torque limit [N m] (default: none)")
    p.add_argument("--q2-limit", type=nonneg_float_or_inf, default=math.inf, metavar="RAD",
                   help="waist joint limit [rad] (default: none)")
    if rate:
        p.add_argument("--q2d-limit", type=nonneg_float_or_inf, default=math.inf, metavar="RAD/S",
                       help="waist velocity limit [rad/s] (default: none)")


def add_rate_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--control-rate", type=finite_float, default=1000.0, metavar="HZ",
                   help="controller rate [Hz] (default 1000)")
    p.add_argument("--physics-dt", type=finite_float, default=None, metavar="S",
                   help="integrator step [s] (default: control period / 4)")


def params_from_args(args) -> AcrobotParams:
    return load_params(args.params)


def print_json(obj) -> None:
    print(json.dumps(json_clean(obj), indent=2))


def fail(message: str) -> int:
    print(f"atlas-balance: error: {message}", file=sys.stderr)
    return 2
