"""``atlas-balance compare``: every controller against the physical limit (table + PNG)."""

from __future__ import annotations

import math

from .common import (
    FACTORY_HELP, UsageError, add_estimator_arg, add_params_arg, atomic_path, check_output, duration_arg,
    estimator_from_args, factory_controller, library_rule, params_from_args, print_json, stderr_progress, whole_number,
)
from .limit_cmd import add_discretisation_args, add_physical_limit_args, limit_settings, limits_from_args


def register(sub) -> None:
    from ..controllers import names as registered

    COMPARE_CONTROLLERS = registered()

    p = sub.add_parser("compare", help="controllers vs the physical limit: leans, ROA areas, settle times")
    add_params_arg(p)
    add_physical_limit_args(p)
    p.add_argument("--controllers", default=",".join(COMPARE_CONTROLLERS), metavar="A,B,...",
                   help=f"controllers to compare: registered names or module:factory for your own: "
                        f"{FACTORY_HELP} (default {','.join(COMPARE_CONTROLLERS)})")
    p.add_argument("--reference-lean", type=library_rule("atlas_balance.analysis.compare", "REFERENCE_LEAN"),
                   default=0.02, metavar="RAD",
                   help="lean at rest for the settle time (default 0.02 rad)")
    p.add_argument("--duration", type=duration_arg, default=8.0, metavar="S", help="length of each run [s] (default 8)")
    p.add_argument("--grid", type=whole_number(3, 401), default=41, metavar="N",
                   help="points per axis of the standard slice q1 in [-0.1, 0.1], q1_dot in [-0.5, 0.5] (default 41)")
    p.add_argument("--physical-area", choices=("rays", "capture"), default="rays",
                   help="physical area on the slice: optimised boundary rays (default) or the linear capture band")
    p.add_argument("--rays", type=whole_number(3, 360), default=16, metavar="N",
                   help="number of boundary rays (default 16)")
    p.add_argument("--refine-rays", type=whole_number(0, 360), default=8, metavar="N",
                   help="extra adaptive boundary rays where the region is thin (default 8)")
    import os

    # the boundary rays are independent NLPs: by default on up to 2 processes (the target machine's cores)
    add_discretisation_args(p, "physical limit: ", workers=min(2, os.cpu_count() or 1))
    p.add_argument("--plot", metavar="FILE.png", default=None, help="save the figure (default compare.png)")
    p.add_argument("--no-plot", action="store_true", help="do not write the figure")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr (progress is shown by default)")
    add_estimator_arg(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..analysis.compare import STANDARD_SLICE, compare_controllers, format_table
    from ..controllers import get, names as registered
    from ..simulation import SimulationOptions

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
    ref, duration, n, rays, refine = args.reference_lean, args.duration, args.grid, args.rays, args.refine_rays
    plot = None if args.no_plot else ("compare.png" if args.plot is None else args.plot)
    check_output("--plot", plot, ".png")
    spec = dict(STANDARD_SLICE, n=n)
    settings = limit_settings(args)
    workers = args.workers
    res = compare_controllers(params, limits, controllers, reference_lean=ref, duration=duration, slice_spec=spec,
                              physical_area=args.physical_area, n_rays=rays, refine_rays=refine, limit_settings=settings,
                              progress=None if args.quiet else stderr_progress("compare"), workers=workers,
                              symmetry=not args.no_symmetry,
                              options=SimulationOptions(estimator=estimator_from_args(args)))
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
