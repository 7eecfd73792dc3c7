"""The rule of each value several layers take: a run's duration, an initial lean, a fall bound,
a control rate, a seed, a worker count, and the plain kinds of number they are made of.

Each rule is written once, here. The library holds its arguments to these rules where its
functions start; the command line's argument types (``cli.common``) call the same rules, so a
value is refused in the same words wherever it comes in. ``rule(value, name, error)`` returns
the value as the number it is (a float, or an int for a whole-number rule) or raises ``error``
(an :class:`~atlas_balance.errors.InputError` subclass) with ``name=value`` and the rule's words;
the words alone are the exception's ``why``, which the command line puts after the flag's text.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, replace

from .errors import InputError
from .sizes import BYTES_PER_WORKER, max_workers, memory


class RuleError(InputError):
    """A value that breaks its rule (the error of a rule called without one of its own)."""


def refuse(error: type, name: str, value, why: str) -> InputError:
    """``error`` saying ``name=value why``, with the rule's words as its ``why``."""
    exc = error(f"{name}={value!r} {why}")
    exc.why = why
    return exc


def real(value, name: str, error: type = RuleError) -> float:
    """Any real number as a float (inf and nan too), not a bool nor a string."""
    if isinstance(value, (bool, str, bytes)):
        raise refuse(error, name, value, "is not a number")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise refuse(error, name, value, "is not a number") from None


def whole(value, name: str, error: type = RuleError) -> int:
    """An int or numpy integer as an int; a bool or a float (even 2.0) is not a whole number."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise refuse(error, name, value, "is not a whole number")
    return int(value)


@dataclass(frozen=True)
class Rule:
    """What a value must be: ``why``, the words of every refusal, and ``test``, the test of the
    number ``kind`` reads (``real`` or ``whole``). ``a & b`` is a value that keeps ``a`` and then
    ``b`` (the words of the first it breaks). :meth:`holds` of a real rule also works elementwise
    on a numpy array (for the checks of many states at once)."""

    why: str
    test: Callable
    kind: Callable = real
    also: tuple = ()

    def __call__(self, value, name: str, error: type = RuleError):
        v = self.kind(value, name, error)
        for rule in (self, *self.also):
            if not rule.test(v):
                raise refuse(error, name, value, rule.why)
        return v

    def holds(self, v):
        """Whether the number ``v`` (or each of an array's) keeps the rule."""
        ok = self.test(v)
        for rule in self.also:
            ok = ok & rule.test(v)
        return ok

    def __and__(self, other: "Rule") -> "Rule":
        return replace(self, also=self.also + (replace(other, also=()),) + other.also)


def _finite(v):
    return abs(v) < math.inf  # False for nan too; elementwise on arrays


def _span(low, high, low_open, high_open) -> str:
    def g(v):
        return "inf" if v == math.inf else "-inf" if v == -math.inf else f"{v:g}"

    return f"{'(' if low_open else '['}{g(low)}, {g(high)}{')' if high_open else ']'}"


def between(low: float, high: float, low_open: bool = False, high_open: bool = False, unit: str = "") -> Rule:
    """A finite number in [low, high] (either end open)."""
    def holds(v):
        return _finite(v) & ((v > low) if low_open else (v >= low)) & ((v < high) if high_open else (v <= high))

    return Rule(f"must be in {_span(low, high, low_open, high_open)}{' ' + unit if unit else ''}", holds)


def magnitude_below(bound: float, symbol: str = "|x|", unit: str = "", strict: bool = True) -> Rule:
    """A finite number whose magnitude is below ``bound`` (at most ``bound`` when not ``strict``)."""
    def holds(v):
        return (abs(v) < bound) if strict else _finite(v) & (abs(v) <= bound)

    return Rule(f"must satisfy {symbol} {'<' if strict else '<='} {bound:g}{' ' + unit if unit else ''}", holds)


def at_most(high: float, unit: str = "") -> Rule:
    """A number <= high (combined with a rule that makes it finite: ``POSITIVE & at_most(600, "s")``)."""
    return Rule(f"must be at most {high:g}{' ' + unit if unit else ''}", lambda v: v <= high)


def whole_in(low: int, high: int | None = None) -> Rule:
    """A whole number >= low (and <= high)."""
    if high is None:
        return Rule(f"must be a whole number >= {low}", lambda v: v >= low, whole)
    return Rule(f"must be a whole number in [{low}, {high}]", lambda v: low <= v <= high, whole)


# ----------------------------------------------------------------- plain kinds of number
#: any real number: inf and nan too (what a gains dataclass then checks for itself)
NUMBER = Rule("is not a number", lambda v: True)
FINITE = Rule("is not finite", _finite)
POSITIVE = Rule("must be a finite number > 0", lambda v: _finite(v) & (v > 0))
NON_NEGATIVE = Rule("must be a finite number >= 0", lambda v: _finite(v) & (v >= 0))
FRACTION = between(0.0, 1.0)

# ----------------------------------------------------------------- the values several layers take
#: rad: at |q1| = pi/2 the robot lies on the ground
UPRIGHT = math.pi / 2
#: an initial lean q1 [rad] (the model's: the robot stands, |q1| < pi/2)
LEAN = FINITE & Rule("must satisfy |q1| < pi/2 (the robot would be lying down)", lambda v: abs(v) < UPRIGHT)
#: a half-width of leans [rad]: the test leans and spans of a study, 0 < span < pi/2
LEAN_SPAN = FINITE & Rule("must be in (0, pi/2) rad", lambda v: (v > 0) & (v < UPRIGHT))
#: |q1| [rad] at which a run counts the robot as fallen
FALL_BOUND = Rule("must be in (0, pi/2] (beyond pi/2 the robot would be lying down)",
                  lambda v: (v > 0) & (v <= UPRIGHT))
#: a run's length [s]
DURATION = POSITIVE
#: a controller's rate [Hz]
CONTROL_RATE = POSITIVE
#: run i of a batch draws its noise from seed + i, a 64-bit integer in the compiled loops
MAX_SEED = 2**62
SEED = Rule("must be a whole number in [0, 2**62]", lambda v: 0 <= v <= MAX_SEED, whole)
#: local worker processes of one call: 4 per CPU, at least 8 (sizes.max_workers)
WORKERS = Rule(f"must be a whole number in [1, {max_workers()}] (local worker processes: 4 per CPU, at least 8; "
               f"about {memory(max_workers() * BYTES_PER_WORKER)} at the most)",
               lambda v: 1 <= v <= max_workers(), whole)


def lean_bias_within(bound: float) -> Rule:
    """A bias on the measured lean [rad] (measured q1 = true q1 + bias, docs/conventions.md) of a
    model that counts |q1| >= ``bound`` as fallen: finite, |bias| < bound."""
    return FINITE & Rule(f"must satisfy |lean_bias| < {bound:g} rad (the fall bound)", lambda v: abs(v) < bound)


#: a bias on the measured lean q1 [rad] of the model (|bias| < pi/2; a run holds it to its fall bound)
LEAN_BIAS = lean_bias_within(UPRIGHT)


def delay_within(control_rate: float, max_periods: int) -> Rule:
    """A measurement delay [s] at ``control_rate`` [Hz]: finite, >= 0, and at most
    ``max_periods`` control periods once rounded to whole periods (round(delay * rate))."""
    return NON_NEGATIVE & Rule(
        f"exceeds {max_periods} control periods ({max_periods / control_rate:g} s at {control_rate:g} Hz)",
        lambda v: round(v * control_rate) <= max_periods)


def lean_within(bound: float) -> Rule:
    """An initial lean q1 [rad] of a model that counts |q1| >= ``bound`` as fallen."""
    if bound == UPRIGHT:
        return LEAN
    return FINITE & Rule(f"must satisfy |lean| < {bound:g} rad", lambda v: abs(v) < bound)
