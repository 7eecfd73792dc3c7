"""``atlas-balance tune``: search controller gains for the largest recoverable region under
torque / waist-angle / waist-rate limits (analysis.tune, docs/tuning.md)."""

from __future__ import annotations

from ..controllers import names, tune_space
from .common import (
    LineProgress, UsageError, add_estimator_arg, add_limit_args, add_params_arg, atomic_path, check_output,
    duration_arg, gain_flag, lean_span_arg, limit_options, nonnegative_float, params_from_args, positive_int,
    save_json, seed_arg, workers_arg,
)


def grid_arg(text: str) -> tuple[int, int]:
    """N or NxM: a test grid of N x N or N x M states (whole numbers >= 1)."""
    import argparse

    parts = text.lower().split("x")
    try:
        vals = tuple(int(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must be N or NxM whole numbers") from None
    if len(vals) not in (1, 2) or any(v < 1 for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r} must be N or NxM whole numbers >= 1")
    return vals * 2 if len(vals) == 1 else vals


def register(sub) -> None:
    p = sub.add_parser("tune", help="search gains for the largest recoverable region under limits")
    add_params_arg(p)
    p.add_argument("--controller", default="sliding-pd", metavar="NAME",
                   help=f"controller whose gains to search: {', '.join(names(tunable=True))} (default sliding-pd)")
    add_estimator_arg(p)
    add_limit_args(p)
    p.add_argument("--budget", type=positive_int, default=40, metavar="N", help="candidates to evaluate (default 40)")
    p.add_argument("--seed", type=seed_arg, default=0, metavar="S", help="search seed (default 0)")
    p.add_argument("--method", default="random-local", metavar="random|random-local|de",
                   help="search method (default random-local)")
    p.add_argument("--grid", type=grid_arg, default=(21, 7), metavar="N|NxM",
                   help="test grid of N q1 values x M q1_dot values, q2 = q2_dot = 0 (default 21x7)")
    p.add_argument("--q1-span", type=lean_span_arg, default=None, metavar="RAD",
                   help="grid half-width in q1 (default 1.2 x capture bound, or 0.2 without q2 limit)")
    p.add_argument("--q1d-span", type=nonnegative_float, default=None, metavar="RAD/S",
                   help="grid half-width in q1_dot (default omega x q1 span)")
    p.add_argument("--duration", type=duration_arg, default=5.0, metavar="S", help="run length [s] (default 5)")
    p.add_argument("--workers", type=workers_arg, default=1, metavar="N", help="batch worker processes (default 1)")
    p.add_argument("--no-lean-scan", action="store_true", help="skip the lean-at-rest scan of default and best")
    p.add_argument("--out", metavar="FILE.json", help="write the full report (every candidate) here")
    p.add_argument("--plot", metavar="FILE.png", help="write the search history and the default/best maps here")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..analysis.tune import METHODS, tune

    tune_space(args.controller)
    if args.method not in METHODS:
        raise UsageError(f"--method {args.method!r} is unknown (choose from {', '.join(METHODS)})")
    check_output("--out", args.out, ".json")
    check_output("--plot", args.plot, ".png")
    params = params_from_args(args)
    options = limit_options(args)
    progress = LineProgress("tune", quiet=args.quiet)
    report = tune(
        params, args.controller, options=options, grid=args.grid, q1_span=args.q1_span,
        q1d_span=args.q1d_span, duration=args.duration, budget=args.budget, seed=args.seed,
        method=args.method, workers=args.workers, lean_scan=not args.no_lean_scan, progress=progress,
    )
    if args.out:
        save_json(args.out, report.to_json())
    if args.plot:
        from ..plotting import close_figure
        from ..plotting.tune_plots import plot_tuning

        with atomic_path(args.plot) as tmp:
            close_figure(plot_tuning(report, tmp))
    d, b, grid = report.default, report.best, report.test_grid
    print(f"controller      {report.controller}  ({report.method}, seed {report.seed}, "
          f"{len(report.candidates)} candidates)")
    print(f"test states     {report.n_test_states}" + (
        f"  (grid {grid.shape[0]}x{grid.shape[1]}, |q1| <= {grid.q1_span:.4g} rad, "
        f"|q1d| <= {grid.q1d_span:.4g} rad/s)" if grid else ""))
    print(f"default gains   {_fmt(d.gains)}  recovered {d.score.success_fraction:.3f}")
    print(f"best gains      {_fmt(b.gains)}  recovered {b.score.success_fraction:.3f}  (candidate {b.index})")
    if report.lean_at_rest is not None:
        la = report.lean_at_rest
        print(f"lean at rest    default {la['default'].both:.4g} rad, best {la['best'].both:.4g} rad"
              f" (resolution {la['best'].resolution:.2g})")
    if report.capture_bound is not None:
        print(f"capture bound   {report.capture_bound:.4g} rad (linear, at rest)")
    print("simulate with   " + _flags(report.controller, b.gains))
    if args.out:
        print(f"saved           {args.out}")
    if args.plot:
        print(f"plot            {args.plot}")
    return 0


def _fmt(gains: dict) -> str:
    parts = []
    for k, v in gains.items():
        if isinstance(v, (list, tuple)):
            parts.append(f"{k}=(" + ",".join(f"{x:.4g}" for x in v) + ")")
        else:
            parts.append(f"{k}={v:.4g}")
    return " ".join(parts)


def _flags(controller: str, gains: dict) -> str:
    out = [f"--controller {controller}"]
    for k, v in gains.items():
        if isinstance(v, (list, tuple)):
            out.append(f"{gain_flag(k)} " + ",".join(repr(float(x)) for x in v))
        else:
            out.append(f"{gain_flag(k)} {float(v)!r}")
    return " ".join(out)
