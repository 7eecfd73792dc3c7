"""``atlas-balance simulate``: one run of the acrobot under a controller."""

from __future__ import annotations

import math

from ..controllers import make_controller
from ..simulation import SimulationOptions, simulate
from ..simulation.io import save_result
from .common import (
    UsageError, add_limit_args, add_params_arg, add_rate_args, check_suffix, finite_float, params_from_args,
    print_json, nonneg_float_or_inf,
)

SIM_CONTROLLERS = ("none", "lqr", "switching", "sliding-torque", "sliding-pd", "oscillation")


def add_gain_args(p) -> None:
    g = p.add_argument_group("gains (defaults in docs/gains.md)")
    g.add_argument("--lam", type=finite_float, help="sliding surface pole lambda [1/s]")
    g.add_argument("--uhat", type=finite_float, help="switching gain u_hat [rad/s^2]")
    g.add_argument("--sigma-lin", type=finite_float, help="boundary layer sigma_lin")
    g.add_argument("--sgn", action="store_true", help="use sgn() instead of sat() (eq. 24)")
    g.add_argument("--u-max", type=nonneg_float_or_inf, help="commanded acceleration limit [rad/s^2]")
    g.add_argument("--v-max", type=nonneg_float_or_inf, help="commanded velocity limit [rad/s] (PD)")
    g.add_argument("--kp", type=finite_float, help="PD servo stiffness [N m/rad]")
    g.add_argument("--kv", type=finite_float, help="PD servo damping [N m s/rad]")
    g.add_argument("--Q", type=str, help="LQR state weights 'q1,q2,q1d,q2d'")
    g.add_argument("--R", type=finite_float, help="LQR input weight")


def gains_from_args(name: str, args) -> dict:
    gains = {}
    if name.startswith("sliding"):
        for key in ("lam", "uhat", "sigma_lin", "u_max", "v_max", "kp", "kv"):
            v = getattr(args, key, None)
            if v is not None:
                gains[key] = v
        if getattr(args, "sgn", False):
            gains["use_sgn"] = True
    elif name == "lqr":
        if getattr(args, "Q", None):
            try:
                gains["Q"] = tuple(float(v) for v in args.Q.split(","))
            except ValueError:
                raise UsageError(f"--Q {args.Q!r} must be four comma-separated numbers") from None
        if getattr(args, "R", None) is not None:
            gains["R"] = args.R
    given = [k for k in ("lam", "uhat", "sigma_lin", "u_max", "v_max", "kp", "kv", "Q", "R")
             if getattr(args, k, None) is not None and k not in gains]
    if given:
        raise UsageError(f"controller {name!r} takes no gain(s) {', '.join('--' + g.replace('_', '-') for g in given)}")
    return gains


def register(sub) -> None:
    p = sub.add_parser("simulate", help="simulate one run of the acrobot")
    add_params_arg(p)
    p.add_argument("--controller", default="sliding-pd", metavar="|".join(SIM_CONTROLLERS))
    for name, help_ in (("q1", "initial lean [rad]"), ("q2", "initial waist angle [rad]"),
                        ("q1d", "initial lean rate [rad/s]"), ("q2d", "initial waist rate [rad/s]")):
        p.add_argument(f"--{name}", type=finite_float, default=0.0, help=help_)
    p.add_argument("--duration", type=finite_float, default=5.0, metavar="S")
    add_rate_args(p)
    add_limit_args(p)
    p.add_argument("--fall-bound", type=finite_float, default=math.pi / 2, metavar="RAD",
                   help="|q1| at which the robot counts as fallen [rad] (default pi/2)")
    p.add_argument("--integrator", choices=("rk4", "scipy"), default="rk4",
                   help="fixed-step RK4, or scipy's adaptive DOP853 as an accuracy reference")
    p.add_argument("--out", metavar="FILE.csv|FILE.npz", help="save the recorded run")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_gain_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    params = params_from_args(args)
    if args.controller not in SIM_CONTROLLERS:
        raise UsageError(f"unknown controller {args.controller!r} (choose from {', '.join(SIM_CONTROLLERS)})")
    x0 = [getattr(args, n) for n in ("q1", "q2", "q1d", "q2d")]
    if abs(x0[0]) >= math.pi / 2:
        raise UsageError(f"--q1 {x0[0]!r} must satisfy |q1| < pi/2")
    duration = args.duration
    if duration <= 0:
        raise UsageError(f"--duration {args.duration!r} must be > 0")
    if args.control_rate <= 0:
        raise UsageError(f"--control-rate {args.control_rate!r} must be > 0")
    check_suffix("--out", args.out or None, ".csv", ".npz")
    controller = make_controller(args.controller, params, **gains_from_args(args.controller, args))
    options = SimulationOptions(
        control_rate=args.control_rate, physics_dt=args.physics_dt, integrator=args.integrator,
        tau_max=args.tau_max, q2_limit=args.q2_limit, q2d_limit=args.q2d_limit,
        fall_bound=args.fall_bound,
    )
    result = simulate(params, controller, x0, duration, options)
    if args.out:
        save_result(result, args.out)
    summary = result.summary()
    if args.json:
        print_json(summary)
    else:
        print(f"status        {summary['status']} ({summary['message']})")
        for key, unit in (("settle_time", "s"), ("reach_time", "s"), ("max_abs_q2", "rad"), ("max_abs_tau2", "N m")):
            v = summary[key]
            print(f"{key:<13} {'-' if v is None else f'{v:.4g}'} {unit}")
        print("final_state   " + ", ".join(f"{v:.4g}" for v in summary["final_state"]) + "  (q1, q2, q1d, q2d)")
        if args.out:
            print(f"saved         {args.out}")
    return 0
