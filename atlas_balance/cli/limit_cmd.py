"""``atlas-balance limit``: the physical limit of balance recovery by trajectory optimisation,
next to the closed-form linear capture bound (docs/physical-limit.md, docs/capture-bound.md)."""

from __future__ import annotations

import math
import sys

from .. import rules
from ..errors import InputError
from .common import (
    UsageError, add_limit_args, add_params_arg, nonnegative_float, numbers, params_from_args, positive_float,
    print_json, stderr_progress, waist_limits_from_args, whole_number, workers_arg,
)


def add_physical_limit_args(p) -> None:
    add_limit_args(p, free="; the optimiser then uses a stated cap")


def limits_from_args(args):
    from ..analysis.limit import Limits

    return Limits(**waist_limits_from_args(args).to_dict())


def add_discretisation_args(p, prefix: str = "", workers: int = 1) -> None:
    """The optimiser's grid flags (defaults: the converged LimitSettings, docs/physical-limit.md)."""
    from ..analysis.limit import LimitSettings

    d = LimitSettings()
    p.add_argument("--horizon", type=positive_float, default=d.horizon, metavar="S",
                   help=f"{prefix}horizon T of the terminal condition x(T) = 0 [s] (default {d.horizon:g})")
    p.add_argument("--intervals", type=whole_number(2), default=d.n_intervals, metavar="N",
                   help=f"{prefix}number of equal zero-order-hold torque intervals of the horizon, the coarse "
                        f"grid (default {d.n_intervals}: {d.interval * 1e3:g} ms)")
    p.add_argument("--fine-time", type=nonnegative_float, default=d.fine_time, metavar="S",
                   help=f"{prefix}the first S seconds get intervals of --fine-interval instead, where the optimal "
                        f"torque switches (default {d.fine_time:g}; 0: uniform grid)")
    p.add_argument("--fine-interval", type=positive_float, default=d.fine_interval, metavar="S",
                   help=f"{prefix}interval of the fine part [s]: whole RK4 steps, or shorter than --step and then "
                        f"its own RK4 step (default {d.fine_interval:g})")
    p.add_argument("--step", type=positive_float, default=d.step, metavar="S",
                   help=f"{prefix}RK4 step inside the NLP and in the replay [s] (default {d.step:g})")
    p.add_argument("--workers", type=workers_arg, default=workers, metavar="N",
                   help=f"local worker processes for the independent NLP searches (default {workers})")
    p.add_argument("--no-symmetry", action="store_true",
                   help="solve both directions even when the model is symmetric under q -> -q (default: "
                        "check the symmetry and mirror)")


def register(sub) -> None:
    p = sub.add_parser("limit", help="largest recoverable lean by trajectory optimisation (casadi/IPOPT)")
    add_params_arg(p)
    add_physical_limit_args(p)
    add_discretisation_args(p)
    p.add_argument("--x0", type=numbers(4, rules.FINITE), default=None, metavar="Q1,Q2,Q1D,Q2D",
                   help="instead of the lean at rest: is this initial state recoverable, and by what "
                        "margin (largest recoverable multiple of it)?")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr (progress is shown by default)")
    p.set_defaults(func=run)


def limit_settings(args):
    """The optimiser's grid of the discretisation flags, each a number of its own kind (their
    argparse types), checked together here: whole RK4 steps per interval, a fine part of whole
    intervals, then LimitSettings' own checks (its size caps)."""
    from ..analysis.limit import LimitSettings

    T, n, h, ft, fi = args.horizon, args.intervals, args.step, args.fine_time, args.fine_interval
    if h > T / n:
        raise UsageError(f"--step {h!r} must be at most the interval {T / n:g} s")
    k = T / n / h
    if abs(k - round(k)) > 1e-6:
        raise UsageError(f"--step {h!r} must divide the interval horizon/intervals = {T / n:g} s")
    try:  # the uniform grid's own checks (its size caps) before those of the fine part
        LimitSettings(horizon=T, n_intervals=n, step=h, replay_rate=1.0 / h, fine_time=0.0)
    except InputError as exc:
        raise UsageError(str(exc)) from None
    if ft > T:
        raise UsageError(f"--fine-time {ft!r} must be in [0, horizon {T:g}] s")
    k = ft / (T / n)
    if abs(k - round(k)) > 1e-6:
        raise UsageError(f"--fine-time {ft!r} must be a whole number of intervals {T / n:g} s")
    k = fi / h
    if fi > h and abs(k - round(k)) > 1e-6:
        raise UsageError(f"--fine-interval {fi!r} must be a whole number of steps {h:g} s "
                         "(or shorter than one step)")
    if ft > 0 and abs(ft / fi - round(ft / fi)) > 1e-6:
        raise UsageError(f"--fine-interval {fi!r} must divide --fine-time {ft!r}")
    try:
        return LimitSettings(horizon=T, n_intervals=n, step=h, replay_rate=1.0 / h, fine_time=ft, fine_interval=fi)
    except InputError as exc:
        raise UsageError(str(exc)) from None


def _fmt(v, spec=".5f"):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _lim(v, unit):
    return "free" if not math.isfinite(v) else f"{v:g} {unit}"


def run(args) -> int:
    from ..analysis.limit import max_recoverable_scale, physical_limit, recoverable, replay

    params = params_from_args(args)
    limits = limits_from_args(args)
    settings = limit_settings(args)
    if args.x0 is not None:
        x0 = list(args.x0)
        rules.LEAN(x0[0], "--x0 q1", UsageError)
        r = recoverable(params, x0, limits, settings)
        out = {"x0": x0, "recoverable": r.recoverable, "limits": limits.to_dict(),
               "settings": settings.to_dict()}
        if r.solution is not None:
            out["solver"] = r.solution.to_json()
            if r.recoverable:
                out["replay"] = replay(params, r.solution, limits).to_json()
        if any(v != 0 for v in x0):
            m = max_recoverable_scale(params, x0, limits, settings)
            out["max_scale"] = m.scale if m.success else None
            out["margin"] = (m.scale - 1.0) if m.success else None
        if args.json:
            print_json(out)
        else:
            print(f"x0            {', '.join(f'{v:g}' for v in x0)}  (q1, q2, q1d, q2d)")
            print(f"recoverable   {'yes' if out['recoverable'] else 'no'}")
            print(f"max scale     {_fmt(out.get('max_scale'), '.4f')}  (largest s with s*x0 recoverable)")
        return 0

    workers = args.workers
    res = physical_limit(params, limits, settings, progress=stderr_progress("limit", args.quiet),
                         symmetry=not args.no_symmetry, workers=workers)
    # a limit not found is said (the JSON's status, one line on stderr) and exits 1: not bad input
    # (2), not an answer (0)
    found = res.status == "found"
    if not found:
        print(f"atlas-balance limit: {res.status}", file=sys.stderr)
    if args.json:
        print_json(res.to_json())  # without the optimal trajectories
        return 0 if found else 1
    b = res.bounds
    print(f"max_lean_positive  {_fmt(res.max_lean_positive)} rad   (trajectory optimisation)")
    print(f"max_lean_negative  {_fmt(res.max_lean_negative)} rad")
    print(f"capture_bound      {_fmt(res.capture_bound)} rad   (linear, |b4| q2_max / Kg1)")
    print(f"limits             tau_max {_lim(limits.tau_max, 'N m')}, |q2| {_lim(limits.q2_max, 'rad')}, "
          f"|q2_dot| {_lim(limits.q2d_max, 'rad/s')} (free: the optimiser's caps below)")
    print(f"imposed bounds     tau {b['tau_max']:g} N m, |q2| {b['q2_max']:g} rad, |q2_dot| {b['q2d_max']:g} rad/s,"
          f" |q1| {b['q1_max']:.4g} rad")
    grid = " + ".join(f"{c} x {h * 1e3:g} ms" for c, h, _ in settings.segments)
    print(f"horizon            {settings.horizon:g} s, ZOH intervals {grid}, RK4 step {settings.step * 1e3:g} ms, "
          f"x(T) = 0 (tol {settings.terminal_tol:g}), IPOPT tol {settings.ipopt_tol:g}")
    for key in ("positive", "negative"):
        s = res.solutions[key]
        rp = res.replays[key]
        how = "mirror image of positive" if s.extra.get("mirrored") else f"{s.return_status} ({s.iterations} it)"
        print(f"{key:<9} solver {how}; "
              f"replay end error {rp.final_error:.2e}, within limits {rp.within_limits}")
    return 0 if found else 1
