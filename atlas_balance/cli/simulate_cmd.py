"""``atlas-balance simulate``: one run of the acrobot under a controller."""

from __future__ import annotations

import math

from ..controllers import names
from ..simulation import SimulationOptions, simulate
from ..simulation.io import save_result
from .common import (
    add_controller_args, add_limit_args, add_measurement_args, add_params_arg, add_rate_args, check_output,
    controller_from_args, duration_arg, estimator_from_args, fall_bound_arg, finite_float, lean_arg, params_from_args,
    positive_int, print_json, sensor_error, waist_limits_from_args,
)


def register(sub) -> None:
    p = sub.add_parser("simulate", help="simulate one run of the acrobot")
    add_params_arg(p)
    p.add_argument("--q1", type=lean_arg, default=0.05,
                   help="initial lean [rad] (default 0.05: the note's example, leaning left at rest)")
    for name, default, help_ in (
            ("q2", 0.0, "initial waist angle [rad] (default 0)"), ("q1d", 0.0, "initial lean rate [rad/s] (default 0)"),
            ("q2d", 0.0, "initial waist rate [rad/s] (default 0)")):
        p.add_argument(f"--{name}", type=finite_float, default=default, help=help_)
    p.add_argument("--duration", type=duration_arg, default=5.0, metavar="S", help="simulated time [s] (default 5)")
    add_rate_args(p)
    add_limit_args(p)
    p.add_argument("--fall-bound", type=fall_bound_arg, default=math.pi / 2, metavar="RAD",
                   help="|q1| at which the robot counts as fallen [rad] (default pi/2)")
    p.add_argument("--integrator", choices=("rk4", "scipy"), default="rk4",
                   help="fixed-step RK4, or scipy's adaptive DOP853 as an accuracy reference")
    add_measurement_args(p, both_angles=True)
    p.add_argument("--out", metavar="FILE.csv|FILE.npz", help="save the recorded run")
    p.add_argument("--record-every", type=positive_int, default=1, metavar="N",
                   help="record every N-th control tick and the last (default 1: all; status and metrics use all)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_controller_args(p, names(balance=None))
    p.set_defaults(func=run)


def run(args) -> int:
    params = params_from_args(args)
    x0 = [getattr(args, n) for n in ("q1", "q2", "q1d", "q2d")]
    check_output("--out", args.out, ".csv", ".npz")
    options = SimulationOptions(
        control_rate=args.control_rate, physics_dt=args.physics_dt, integrator=args.integrator,
        fall_bound=args.fall_bound, angle_noise=args.lean_noise, rate_noise=args.lean_rate_noise,
        lean_bias=args.lean_bias, delay=args.delay, seed=args.seed,
        estimator=estimator_from_args(args, sensor_error=sensor_error(args)),
    ).with_limits(waist_limits_from_args(args))
    _, controller = controller_from_args(args, params, names(balance=None), limits=options)
    result = simulate(params, controller, x0, args.duration, options, record_every=args.record_every)
    if args.out:
        save_result(result, args.out)
    summary = result.summary()
    if args.json:
        print_json(summary)
    else:
        print(f"controller    {summary['controller']}")
        print(f"status        {summary['status']} ({summary['message']})")
        for key, unit in (("settle_time", "s"), ("reach_time", "s"), ("max_abs_q2", "rad"), ("max_abs_tau2", "N m")):
            v = getattr(result, key)
            shown = "-" if (key in ("settle_time", "reach_time") and summary[key] is None) else f"{v:.4g}"
            note = ""
            if key == "settle_time":
                b = summary["settle_band"]
                note = f"  (into |q| <= {b['angle']:g} rad, |qd| <= {b['rate']:g} rad/s, held {b['hold']:g} s)"
            print(f"{key:<13} {shown} {unit}{note}")
        print("final_state   " + ", ".join(f"{v:.4g}" for v in result.final_state) + "  (q1, q2, q1d, q2d)")
        if args.out:
            print(f"saved         {args.out}")
    return 0
