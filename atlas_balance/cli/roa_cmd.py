"""``atlas-balance roa``: region of attraction on a 2-D slice of the state, or random samples.

    atlas-balance roa --grid "q1=-0.1:0.1:81,q1d=-0.5:0.5:81" [--fixed q2=0,q2d=0]
    atlas-balance roa --samples 10000 --box "q1=-0.1:0.1,q1d=-0.5:0.5" --seed 1

Axes: q1, q2 [rad], q1d, q2d [rad/s]. See docs/roa.md.
"""

from __future__ import annotations

import math
import re
import sys

from ..controllers import names
from ..errors import InputError
from ..simulation import SimulationOptions
from ..simulation.executors import TIMEOUT as DASK_TIMEOUT
from .common import (
    UsageError, add_controller_args, add_limit_args, add_params_arg, add_rate_args, atomic_path, check_output,
    controller_from_args, duration_arg, estimator_from_args, fall_bound_arg, nonempty, params_from_args, positive_int,
    print_json, ruled,
    seed_arg, stderr_progress, waist_limits_from_args, whole_number, workers_arg,
)

_ADDRESS = re.compile(r"^(?:(tcp|tls|inproc|ws|wss|ucx)://)?(?:[^\s/:\[\]]+|\[[0-9A-Fa-f:.]+\])(?::\d{1,5})?$")


def register(sub) -> None:
    p = sub.add_parser("roa", help="region of attraction: sweep a 2-D slice or random states")
    add_params_arg(p)
    what = p.add_mutually_exclusive_group()
    what.add_argument("--grid", metavar='"A=LOW:HIGH:N,B=LOW:HIGH:N"',
                      help='two swept axes of (q1, q2, q1d, q2d), e.g. "q1=-0.1:0.1:81,q1d=-0.5:0.5:81" '
                           '(default "q1=-0.1:0.1:41,q1d=-0.5:0.5:41")')
    what.add_argument("--samples", type=positive_int, metavar="N",
                      help="N random states, uniform in --box (seeded by --seed)")
    p.add_argument("--box", metavar='"A=LOW:HIGH,..."', default=None,
                   help='box for --samples (default "q1=-0.1:0.1,q1d=-0.5:0.5")')
    p.add_argument("--fixed", default=None, metavar='"q2=0,q2d=0"',
                   help="values of the axes not swept (default 0)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of --samples and of sensor noise (default 0)")
    p.add_argument("--duration", type=duration_arg, default=3.0, metavar="S", help="seconds per run (default 3)")
    add_rate_args(p)
    add_limit_args(p)
    p.add_argument("--fall-bound", type=fall_bound_arg, default=math.pi / 2, metavar="RAD",
                   help="|q1| at which the robot counts as fallen [rad] (default pi/2)")
    p.add_argument("--workers", type=workers_arg, default=1, metavar="N",
                   help="local processes (default 1: this process)")
    p.add_argument("--dask-scheduler", metavar="ADDRESS",
                   help="send chunks to an existing Dask cluster, e.g. tcp://10.0.0.5:8786 or tcp://[::1]:8786")
    p.add_argument("--dask-timeout", type=ruled(DASK_TIMEOUT), default=5.0, metavar="S",
                   help="seconds to wait for the Dask scheduler to connect, and for a lost scheduler or "
                        "a cluster without workers during the sweep before giving up (default 5)")
    p.add_argument("--chunk-size", type=positive_int, default=None, metavar="N",
                   help="states per chunk (default 1024, smaller for many workers)")
    p.add_argument("--out", metavar="FILE.npz", help="save axes, status and per-run metrics")
    p.add_argument("--plot", metavar="FILE.png", help="save the ROA map")
    p.add_argument("--limit-overlay", action="store_true",
                   help="also draw the optimal-control limit of analysis/limit.py on the map "
                        "(one trajectory optimisation per ray: minutes)")
    p.add_argument("--limit-rays", type=whole_number(3, 360), default=8, metavar="N",
                   help="rays of --limit-overlay, each an NLP solve of 10-30 s (default 8, at least 3, at most 360)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_controller_args(p, names())
    p.set_defaults(func=run)


def _quiet_dask_logging() -> None:
    """One line on failure: distributed would also log every lost connection, retry and
    closing client on stderr (through the one handler it attaches to its loggers)."""
    import logging

    try:
        import distributed  # noqa: F401  (sets up its loggers)
    except ImportError:
        return
    for name in ("distributed", "distributed.client", "distributed.gc", "tornado", "tornado.application", "bokeh"):
        for h in logging.getLogger(name).handlers:
            h.setLevel(logging.CRITICAL + 1)


def _dask_client(address: str, timeout: float):
    if not _ADDRESS.match(address.strip()):
        raise UsageError(f"--dask-scheduler {address!r} is not an address like tcp://HOST:PORT")
    from ..simulation.executors import connect_dask

    _quiet_dask_logging()
    try:
        return connect_dask(address.strip(), timeout=timeout)
    except InputError as exc:
        raise UsageError(f"--dask-scheduler: {exc}") from None
    except Exception as exc:  # anything distributed raises on a bad address
        raise UsageError(f"--dask-scheduler {address!r}: {type(exc).__name__}: {exc}") from None


def run(args) -> int:
    from ..analysis import roa as R

    params = params_from_args(args)
    duration = args.duration
    check_output("--out", args.out, ".npz")
    check_output("--plot", args.plot, ".png")
    fixed = R.parse_fixed(nonempty("--fixed", args.fixed))
    if args.limit_overlay and (args.samples is not None or args.plot is None):
        raise UsageError("--limit-overlay draws on the --plot of a --grid: give --plot and no --samples")
    if args.samples is None:
        if args.box is not None:
            raise UsageError("--box goes with --samples (a grid takes --grid)")
        axes = R.parse_grid("q1=-0.1:0.1:41,q1d=-0.5:0.5:41" if args.grid is None else args.grid)
    else:
        box = R.parse_box("q1=-0.1:0.1,q1d=-0.5:0.5" if args.box is None else args.box)
    limits = waist_limits_from_args(args)
    options = SimulationOptions(
        control_rate=args.control_rate, physics_dt=args.physics_dt, fall_bound=args.fall_bound, seed=args.seed,
        estimator=estimator_from_args(args),
    ).with_limits(limits)
    _, controller = controller_from_args(args, params, names(), limits=options)
    client = _dask_client(args.dask_scheduler, args.dask_timeout) if args.dask_scheduler is not None else None
    progress = None
    if not args.quiet and sys.stderr.isatty():
        from ..progress import ProgressBar

        progress = ProgressBar(0, label="roa", stream=sys.stderr)
    kw = dict(workers=args.workers, dask_scheduler=client, chunk_size=args.chunk_size, progress=progress)
    try:
        if args.samples is None:
            result = R.roa_grid(params, controller, axes, duration, options, fixed=fixed, **kw)
        else:
            result = R.roa_samples(params, controller, box, args.samples, duration, options,
                                   fixed=fixed, seed=args.seed, **kw)
    finally:
        if client is not None:
            from ..simulation.executors import close_dask

            close_dask(client)
    summary = result.summary()
    summary.update({"controller": args.controller, "duration": duration,
                    "limits": {k: getattr(options, k) for k in ("tau_max", "q2_limit", "q2d_limit", "fall_bound")},
                    "control_rate": args.control_rate, "physics_dt": options.step})
    if args.out:
        import numpy as np

        with atomic_path(args.out) as tmp:
            np.savez_compressed(tmp, **result.arrays())
        summary["out"] = args.out
    if args.plot:
        boundary = None
        if args.limit_overlay:
            boundary = _limit_boundary(params, result, args, limits)
        from ..plotting import close_figure
        from ..plotting.roa_plots import plot_roa

        with atomic_path(args.plot) as tmp:
            close_figure(plot_roa(result, tmp, params, q2_limit=limits.q2_max, limit_boundary=boundary,
                                  controller=args.controller))
        summary["plot"] = args.plot
    if args.json:
        print_json(summary)
    else:
        print(f"runs          {summary['n_runs']} ({', '.join(f'{k} {v}' for k, v in summary['counts'].items() if v)})")
        print(f"success       {100 * summary['success_fraction']:.2f} %")
        print(f"area          {summary['area']:.4g} {summary['area_units']}")
        print(f"throughput    {summary['state_steps_per_second']:.3e} state-steps/s "
              f"({summary['control_steps_per_second']:.3e} control steps/s, {summary['elapsed']:.2f} s)")
        for k in ("out", "plot"):
            if k in summary:
                print(f"saved         {summary[k]}")
    return 0


def _limit_boundary(params, result, args, limits):
    """The optimal-control limit on the slice (analysis.limit) under the run's waist ``limits``."""
    if result.kind != "grid":
        raise UsageError("--limit-overlay needs --grid")
    from ..analysis.limit import Limits, limit_boundary_on_slice

    limits = Limits(**limits.to_dict(), q1_max=args.fall_bound)
    box = tuple((float(v.min()), float(v.max())) for v in result.values)  # rays end at the plot edge
    say = stderr_progress("roa --limit-overlay", args.quiet)
    if say is not None:
        say(f"optimal-control limit along {args.limit_rays} rays (+ refinement), NLP solves: about 10-30 s per ray")
    return limit_boundary_on_slice(params, axes=tuple(result.axes), fixed=result.fixed, limits=limits,
                                   n_rays=args.limit_rays, box=box, refine=4,
                                   progress=None if say is None else (lambda d, n: say(f"  ray {d}/{n}")),
                                   message=say)
