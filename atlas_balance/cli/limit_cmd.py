"""``atlas-balance limit``: the physical limit of balance recovery by trajectory optimisation,
next to the closed-form linear capture bound (docs/physical-limit.md, docs/capture-bound.md)."""

from __future__ import annotations

import math

from .common import (
    UsageError, add_params_arg, nonneg_float_or_inf, params_from_args, print_json, stderr_progress,
)


def add_physical_limit_args(p) -> None:
    p.add_argument("--tau-max", type=nonneg_float_or_inf, default=math.inf, metavar="NM",
                   help="waist torque limit [N m] (default: none; the optimiser then uses a stated cap)")
    p.add_argument("--q2-limit", type=nonneg_float_or_inf, default=math.inf, metavar="RAD",
                   help="waist joint limit |q2| [rad] (default: none)")
    p.add_argument("--q2d-limit", type=nonneg_float_or_inf, default=math.inf, metavar="RAD/S",
                   help="waist rate limit |q2_dot| [rad/s] (default: none)")


def limits_from_args(args):
    from ..analysis.limit import Limits

    for flag, name in (("--tau-max", "tau_max"), ("--q2-limit", "q2_limit"), ("--q2d-limit", "q2d_limit")):
        v = getattr(args, name)
        if not (v > 0):
            raise UsageError(f"{flag} {v!r} must be > 0 (omit it for no limit)")
    return Limits(tau_max=args.tau_max, q2_max=args.q2_limit, q2d_max=args.q2d_limit)


def register(sub) -> None:
    p = sub.add_parser("limit", help="largest recoverable lean by trajectory optimisation (casadi/IPOPT)")
    add_params_arg(p)
    add_physical_limit_args(p)
    p.add_argument("--horizon", type=str, default="3", metavar="S",
                   help="horizon T of the terminal condition x(T) = 0 [s] (default 3)")
    p.add_argument("--intervals", type=str, default="300", metavar="N",
                   help="number of zero-order-hold torque intervals (default 300)")
    p.add_argument("--step", type=str, default="0.002", metavar="S",
                   help="RK4 step inside the NLP and in the replay [s] (default 0.002)")
    p.add_argument("--x0", type=str, default=None, metavar="Q1,Q2,Q1D,Q2D",
                   help="instead of the lean at rest: is this initial state recoverable, and by what "
                        "margin (largest recoverable multiple of it)?")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def _settings(args):
    from ..analysis.limit import LimitSettings

    try:
        T = float(args.horizon)
    except ValueError:
        raise UsageError(f"--horizon {args.horizon!r} is not a number") from None
    if not (math.isfinite(T) and T > 0):
        raise UsageError(f"--horizon {args.horizon!r} must be a finite number > 0")
    try:
        n = int(args.intervals)
    except ValueError:
        raise UsageError(f"--intervals {args.intervals!r} is not a whole number") from None
    if n < 2:
        raise UsageError(f"--intervals {args.intervals!r} must be >= 2")
    try:
        h = float(args.step)
    except ValueError:
        raise UsageError(f"--step {args.step!r} is not a number") from None
    if not (math.isfinite(h) and 0 < h <= T / n):
        raise UsageError(f"--step {args.step!r} must be > 0 and at most the interval {T / n:g} s")
    k = T / n / h
    if abs(k - round(k)) > 1e-6:
        raise UsageError(f"--step {args.step!r} must divide the interval horizon/intervals = {T / n:g} s")
    return LimitSettings(horizon=T, n_intervals=n, step=h, replay_rate=1.0 / h)


def _fmt(v, spec=".5f"):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _lim(v, unit):
    return "free" if not math.isfinite(v) else f"{v:g} {unit}"


def run(args) -> int:
    from ..analysis.limit import max_recoverable_scale, physical_limit, recoverable, replay

    params = params_from_args(args)
    limits = limits_from_args(args)
    settings = _settings(args)
    if args.x0 is not None:
        parts = args.x0.split(",")
        try:
            x0 = [float(v) for v in parts]
        except ValueError:
            raise UsageError(f"--x0 {args.x0!r} must be four comma-separated numbers") from None
        if len(x0) != 4 or not all(math.isfinite(v) for v in x0):
            raise UsageError(f"--x0 {args.x0!r} must be four finite comma-separated numbers")
        if abs(x0[0]) >= math.pi / 2:
            raise UsageError(f"--x0 q1={x0[0]!r} must satisfy |q1| < pi/2")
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

    res = physical_limit(params, limits, settings, progress=stderr_progress("limit", args.quiet))
    if args.json:
        print_json(res.to_json())  # without the optimal trajectories
        return 0
    b = res.bounds
    print(f"max_lean_positive  {_fmt(res.max_lean_positive)} rad   (trajectory optimisation)")
    print(f"max_lean_negative  {_fmt(res.max_lean_negative)} rad")
    print(f"capture_bound      {_fmt(res.capture_bound)} rad   (linear, |b4| q2_max / Kg1)")
    print(f"limits             tau_max {_lim(limits.tau_max, 'N m')}, |q2| {_lim(limits.q2_max, 'rad')}, "
          f"|q2_dot| {_lim(limits.q2d_max, 'rad/s')} (free: the optimiser's caps below)")
    print(f"imposed bounds     tau {b['tau_max']:g} N m, |q2| {b['q2_max']:g} rad, |q2_dot| {b['q2d_max']:g} rad/s,"
          f" |q1| {b['q1_max']:.4g} rad")
    print(f"horizon            {settings.horizon:g} s, {settings.n_intervals} ZOH intervals of "
          f"{settings.interval * 1e3:g} ms, RK4 step {settings.step * 1e3:g} ms, x(T) = 0 "
          f"(tol {settings.terminal_tol:g}), IPOPT tol {settings.ipopt_tol:g}")
    for key in ("positive", "negative"):
        s = res.solutions[key]
        rp = res.replays[key]
        print(f"{key:<9} solver {s.return_status} ({s.iterations} it, {s.solve_seconds:.1f} s); "
              f"replay end error {rp.final_error:.2e}, within limits {rp.within_limits}")
    return 0
