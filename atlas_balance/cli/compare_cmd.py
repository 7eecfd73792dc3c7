"""``atlas-balance compare``: every controller against the physical limit (table + PNG)."""

from __future__ import annotations


import math

from .common import (
    stderr_progress,
    FACTORY_HELP, UsageError, add_params_arg, atomic_path, check_output, factory_controller, params_from_args,
    print_json,
)
from .limit_cmd import _settings, add_discretisation_args, add_physical_limit_args, limits_from_args, workers_from_args


def register(sub) -> None:
    from ..controllers import names as registered

    COMPARE_CONTROLLERS = registered()

    p = sub.add_parser("compare", help="controllers vs the physical limit: leans, ROA areas, settle times")
    add_params_arg(p)
    add_physical_limit_args(p)
    p.add_argument("--controllers", default=",".join(COMPARE_CONTROLLERS), metavar="A,B,...",
                   help=f"controllers to compare: registered names or module:factory for your own: "
                        f"{FACTORY_HELP} (default {','.join(COMPARE_CONTROLLERS)})")
    p.add_argument("--reference-lean", type=str, default="0.02", metavar="RAD",
                   help="lean at rest for the settle time (default 0.02 rad)")
    p.add_argument("--duration", type=str, default="8", metavar="S", help="length of each run [s] (default 8)")
    p.add_argument("--grid", type=str, default="41", metavar="N",
                   help="points per axis of the standard slice q1 in [-0.1, 0.1], q1_dot in [-0.5, 0.5] (default 41)")
    p.add_argument("--physical-area", choices=("rays", "capture"), default="rays",
                   help="physical area on the slice: optimised boundary rays (default) or the linear capture band")
    p.add_argument("--rays", type=str, default="16", metavar="N", help="number of boundary rays (default 16)")
    p.add_argument("--refine-rays", type=str, default="8", metavar="N",
                   help="extra adaptive boundary rays where the region is thin (default 8)")
    import os

    # the boundary rays are independent NLPs: by default on up to 2 processes (the target machine's cores)
    add_discretisation_args(p, "physical limit: ", workers=min(2, os.cpu_count() or 1))
    p.add_argument("--plot", metavar="FILE.png", default=None, help="save the figure (default compare.png)")
    p.add_argument("--no-plot", action="store_true", help="do not write the figure")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr (progress is shown by default)")
    p.set_defaults(func=run)


def _num(flag, text, kind=float, low=None, high=None):
    try:
        v = kind(text)
    except ValueError:
        raise UsageError(f"{flag} {text!r} is not a {'whole number' if kind is int else 'number'}") from None
    if isinstance(v, float) and not math.isfinite(v):
        raise UsageError(f"{flag} {text!r} is not finite")
    if (low is not None and v < low) or (high is not None and v > high):
        raise UsageError(f"{flag} {text!r} must be in [{low}, {high}]")
    return v


def run(args) -> int:
    from ..analysis.compare import STANDARD_SLICE, compare_controllers, format_table
    from ..controllers import get, names as registered

    params = params_from_args(args)
    limits = limits_from_args(args)
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    if not names:
        raise UsageError("--controllers must name at least one controller")
    controllers = []
    for n in names:
        if ":" in n:
            controllers.append(factory_controller(n, params, "--controllers"))
        else:
            get(n, registered())
            controllers.append(n)
    ref = _num("--reference-lean", args.reference_lean)
    if not (0 < abs(ref) < math.pi / 2):
        raise UsageError(f"--reference-lean {args.reference_lean!r} must be non-zero with |q1| < pi/2")
    duration = _num("--duration", args.duration)
    if duration <= 0:
        raise UsageError(f"--duration {args.duration!r} must be > 0")
    n = _num("--grid", args.grid, int, 3, 401)
    rays = _num("--rays", args.rays, int, 3, 360)
    refine = _num("--refine-rays", args.refine_rays, int, 0, 360)
    plot = None if args.no_plot else ("compare.png" if args.plot is None else args.plot)
    check_output("--plot", plot, ".png")
    spec = dict(STANDARD_SLICE, n=n)
    settings = _settings(args)
    workers = workers_from_args(args)
    res = compare_controllers(params, limits, controllers, reference_lean=ref, duration=duration, slice_spec=spec,
                              physical_area=args.physical_area, n_rays=rays, refine_rays=refine, limit_settings=settings,
                              progress=None if args.quiet else stderr_progress("compare"), workers=workers,
                              symmetry=not args.no_symmetry)
    if plot is not None:
        from ..plotting import close_figure
        from ..plotting.compare_plots import plot_comparison

        with atomic_path(plot) as tmp:
            close_figure(plot_comparison(res, tmp))
    if args.json:
        out = res.to_json()
        out["plot"] = plot
        print_json(out)
        return 0
    p = res.physical
    lim = res.limits

    def fmt(v, unit):
        return "none" if not math.isfinite(v) else f"{v:g} {unit}"

    print(f"limits: |tau2| {fmt(lim.tau_max, 'N m')}, |q2| {fmt(lim.q2_max, 'rad')}, "
          f"|q2_dot| {fmt(lim.q2d_max, 'rad/s')}")
    b = p.bounds
    print(f"physical limit (trajectory optimisation, horizon {p.horizon:g} s, bounds imposed on it and on every "
          f"run: |tau2| <= {b['tau_max']:g} N m, |q2| <= {b['q2_max']:g} rad, "
          f"|q2_dot| <= {b['q2d_max']:g} rad/s); capture bound {fmt(p.capture_bound, 'rad')}")
    s = res.slice
    print(f"slice: q1 in [{s['q1'][0]:g}, {s['q1'][1]:g}] rad, q1_dot in [{s['q1d'][0]:g}, {s['q1d'][1]:g}] rad/s, "
          f"q2 = q2_dot = 0, {s['n']} x {s['n']} grid, {res.duration:g} s runs; {res.notes[0]}")
    print(format_table(res))
    if plot is not None:
        print(f"saved {plot}")
    return 0
