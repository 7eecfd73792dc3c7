"""``atlas-balance robustness``: success rate and settle time of a controller as each
perturbation varies on its own, and in Monte Carlo together (analysis.robustness,
docs/robustness.md). Numbers to JSON (--out), curves to PNG (--plot)."""

from __future__ import annotations

import math
from dataclasses import replace

from ..controllers import names
from .common import (
    LineProgress, add_controller_args, add_limit_args, add_params_arg, atomic_path, check_output, controller_from_args,
    duration_arg, fraction, lean_span_arg, limit_options, name_list, numbers, params_from_args, positive_float,
    save_json, seed_arg, whole_number, workers_arg,
)


def register(sub) -> None:
    p = sub.add_parser("robustness", help="success rate vs model error, noise, delay, friction, servo, torque limit")
    add_params_arg(p)
    add_limit_args(p)
    p.add_argument("--lean", type=lean_span_arg, default=0.03, metavar="RAD",
                   help="test leans at rest +-RAD (default 0.03)")
    p.add_argument("--samples", type=whole_number(0), default=8, metavar="N",
                   help="extra seeded test states, |q1| <= lean, |q1_dot| <= lean (default 8)")
    p.add_argument("--duration", type=duration_arg, default=5.0, metavar="S", help="run length [s] (default 5)")
    p.add_argument("--settle-angle-tol", type=positive_float, default=0.01, metavar="RAD",
                   help="upright band on |q1|, |q2| for 'balanced' (default 0.01)")
    p.add_argument("--settle-rate-tol", type=positive_float, default=0.05, metavar="RAD/S",
                   help="band on |q1_dot|, |q2_dot| for 'balanced' (default 0.05; noise makes the true rates jitter)")
    p.add_argument("--factors", default=None, metavar="LIST",
                   help="comma-separated subset of factors (default all; e.g. param:m2,delay,angle_noise)")
    p.add_argument("--levels", action="append", type=levels_arg, default=[], metavar="FACTOR=V1,V2,...",
                   help="override sweep levels (repeatable; FACTOR may be 'param' for all seven; "
                        "delay in seconds; torque_limit as fractions of the nominal peak torque)")
    p.add_argument("--mc-samples", type=whole_number(0), default=100, metavar="N",
                   help="Monte Carlo samples, each over all test states (default 100; 0: none)")
    p.add_argument("--mc-scale", type=fraction, default=0.2, metavar="F",
                   help="Monte Carlo range as a fraction of each sweep range (0..1, default 0.2)")
    p.add_argument("--seed", type=seed_arg, default=0, metavar="S", help="seed of test states, noise, Monte Carlo")
    p.add_argument("--workers", type=workers_arg, default=1, metavar="N", help="batch worker processes (default 1)")
    p.add_argument("--out", metavar="FILE.json", help="write the numbers here")
    p.add_argument("--plot", metavar="FILE.png", help="write the curves here")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_controller_args(p, names())
    p.set_defaults(func=run)


def levels_arg(text: str) -> tuple[str, tuple]:
    """FACTOR=V1,V2,...: a factor's name and its sweep levels."""
    import argparse

    name, eq, values = text.partition("=")
    if not eq or not name.strip():
        raise argparse.ArgumentTypeError(f"{text!r} must look like FACTOR=V1,V2,...")
    values = ",".join(v for v in values.split(",") if v.strip())
    if not values:
        raise argparse.ArgumentTypeError(f"{text!r} has no values")
    try:
        return name.strip(), numbers()(values)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"{text!r}: the values must be comma-separated numbers") from None


def run(args) -> int:
    from ..analysis.robustness import make_test_states, robustness_study

    check_output("--out", args.out, ".json")
    check_output("--plot", args.plot, ".png")
    params = params_from_args(args)
    _, controller = controller_from_args(args, params, names(), limits=limit_options(args))
    factors = name_list("--factors", args.factors)
    levels = dict(args.levels)
    states = make_test_states(args.lean, args.samples, seed=args.seed)
    options = replace(limit_options(args), settle_angle_tol=args.settle_angle_tol,
                      settle_rate_tol=args.settle_rate_tol)
    report = robustness_study(
        params, controller, options=options, states=states,
        duration=args.duration, factors=factors, levels=levels, mc_samples=args.mc_samples,
        mc_scale=args.mc_scale, seed=args.seed, workers=args.workers,
        progress=LineProgress("robustness", quiet=args.quiet),
    )
    report = replace(report, test_states_spec={"lean": args.lean, "samples": args.samples, "seed": args.seed})
    if args.out:
        save_json(args.out, report.to_json())
    if args.plot:
        from ..plotting import close_figure
        from ..plotting.robustness_plots import plot_robustness

        with atomic_path(args.plot) as tmp:
            close_figure(plot_robustness(report, tmp))
    _print_summary(report)
    if args.out:
        print(f"saved   {args.out}")
    if args.plot:
        print(f"plot    {args.plot}")
    return 0


def _num(v, fmt=".3g"):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def _print_summary(report) -> None:
    nom = report.nominal
    print(f"controller {report.controller}: nominal success {nom.success_rate:.2f} "
          f"over {nom.n} test states, median settle {_num(nom.median_settle_time)} s")
    for name, e in report.factors.items():
        cells = " ".join(f"{_num(l, '.3g')}:{r:.2f}" for l, r in zip(e.levels, e.success_rate))
        print(f"  {name:<16} {cells}")
    mc = report.monte_carlo
    if mc.samples:
        print(f"  monte carlo      {mc.samples} samples at scale {mc.scale:g}: success "
              f"{mc.success_rate:.2f} (upright {mc.upright_rate:.2f}), all states recovered in "
              f"{mc.fraction_all_recovered:.2f} of samples")
    h = report.headline
    if "most_sensitive_param" in h:
        print(f"  most sensitive parameter: {h['most_sensitive_param']}")
    if "delay" in report.factors:
        d = h["delay_below_50pct"]
        print(f"  delay with success < 50%: {'none up to ' + _num(max(report.factors['delay'].levels)) + ' s' if d is None else _num(d) + ' s'}")
