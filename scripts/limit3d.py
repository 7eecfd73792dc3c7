"""The 3D physical limit of the whole Atlas by CMA-ES on the 3D simulation (issue 10; docs/limit-aware.md,
"The 3D physical limit"). Needs MuJoCo and cma (the ``mujoco`` extra) and the Atlas URDF.

    python scripts/limit3d.py --urdf ../shared/atlas/atlas_v5.urdf --out limit3d.json --figure-prefix limit3d
    python scripts/limit3d.py --urdf ... --sides left --iterations 2 --evaluations 40   # a quick look

For each side: limit-aware's own 3D limit by bisection (6 s runs, the feasible lower bound), then
atlas_balance.atlas.limit3d.physical_limit_3d between it and the acrobot's physical limit; then
the best stroke replayed at the largest feasible lean for ``--replay`` s (the same length as the
3D recovery limits' runs) beside limit-aware at its own limit. Writes the JSON (atomically) and
one figure per side (PREFIX_left.png, PREFIX_right.png); progress on stderr. Bad input: one line
on stderr, exit 2, before any run; SIGTERM: exit 143, no file left.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--urdf", required=True, help="Atlas URDF")
    p.add_argument("--out", required=True, help="JSON result")
    p.add_argument("--figure-prefix", default=None, help="figures PREFIX_<side>.png (default: beside --out)")
    p.add_argument("--sides", default="left,right", help="left, right or both (default)")
    p.add_argument("--iterations", type=int, default=4, help="bisection halvings per side")
    p.add_argument("--evaluations", type=int, default=None, help="CMA-ES evaluations per lean (all runs)")
    p.add_argument("--restarts", type=int, default=None, help="restarts after the first CMA-ES run per lean")
    p.add_argument("--duration", type=float, default=3.5, help="simulated seconds of each candidate")
    p.add_argument("--replay", type=float, default=6.0, help="simulated seconds of the replays")
    p.add_argument("--ceiling", type=float, default=None, help="upper bound [rad] (default: the acrobot's limit)")
    p.add_argument("--lower-iterations", type=int, default=7, help="bisection halvings of limit-aware's own limit")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--refine-from", default=None, help="a JSON this script wrote: instead of the bisection, search "
                   "each side's smallest unrecovered lean again with --evaluations (default 1500 here) and "
                   "--restarts (default 5 here), the first run from that side's best stroke; a side "
                   "recovered there gets its stroke replayed and its figure redrawn")
    p.add_argument("--quiet", action="store_true")
    return p


def check(args):
    from atlas_balance.atlas.limit3d import ACROBOT_LIMIT, Limit3DError
    from atlas_balance.output import check_output_path

    if args.evaluations is None:
        args.evaluations = 1500 if args.refine_from else 500
    if args.restarts is None:
        args.restarts = 5 if args.refine_from else 3

    sides = [s.strip() for s in args.sides.split(",") if s.strip()]
    for s in sides:
        if s not in ("left", "right"):
            raise Limit3DError(f"--sides: {s!r} is not left or right")
    if not sides:
        raise Limit3DError(f"--sides {args.sides!r} names no side")
    for name in ("iterations", "evaluations", "lower_iterations"):
        v = getattr(args, name)
        if not 1 <= v <= 100000:
            raise Limit3DError(f"--{name.replace('_', '-')} {v!r} must be between 1 and 100000")
    if not 0 <= args.restarts <= 100:
        raise Limit3DError(f"--restarts {args.restarts!r} must be between 0 and 100")
    for name in ("duration", "replay"):
        v = getattr(args, name)
        if not (math.isfinite(v) and 0.5 <= v <= 60):
            raise Limit3DError(f"--{name} {v!r} must be between 0.5 and 60 s")
    ceiling = ACROBOT_LIMIT if args.ceiling is None else args.ceiling
    if not (math.isfinite(ceiling) and 0 < ceiling < 0.3):
        raise Limit3DError(f"--ceiling {ceiling!r} must be in (0, 0.3) rad")
    if not Path(args.urdf).is_file():
        raise Limit3DError(f"--urdf {args.urdf!r} is not a file")
    out = check_output_path(args.out, "--out")
    if args.refine_from:
        import json

        try:
            prev = json.loads(Path(args.refine_from).read_text())
            prev_sides = prev["sides"]
            for s in sides:
                prev_sides[s]["leans"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise Limit3DError(f"--refine-from {args.refine_from!r} is not this script's JSON with "
                               f"the sides {', '.join(sides)} ({type(exc).__name__}: {exc})") from None
        args.previous = prev
    prefix = args.figure_prefix or str(Path(args.out).with_suffix(""))
    figs = {s: check_output_path(f"{prefix}_{s}.png", "--figure-prefix") for s in sides}
    return sides, ceiling, out, figs


def run_refine(args, sides, out, figs) -> int:
    from atlas_balance.atlas.limit3d import PARAM_NAMES, Stroke, refine, replay
    from atlas_balance.atlas.sim import AtlasBalance
    from atlas_balance.output import atomic_path, save_json
    from atlas_balance.plotting import close_figure
    from atlas_balance.plotting.limit3d_plots import plot_stroke_runs

    c0, w0 = time.process_time(), time.perf_counter()
    ab = AtlasBalance(args.urdf)
    res = {"refined_from": str(args.refine_from), "evaluations": args.evaluations, "restarts": args.restarts,
           "sides": {}}
    for side in sides:
        res["sides"][side] = refine(ab, args.previous["sides"][side], args.evaluations, args.restarts,
                                    duration=args.duration, seed=args.seed + 100, quiet=args.quiet)
        r = res["sides"][side]
        if r["search"]["feasible"]:  # the new estimate's stroke replayed, beside limit-aware at its own limit
            bs = r["search"]["best_stroke"]
            rep, t_h = replay(ab, Stroke(**{k: bs[k] for k in PARAM_NAMES}), r["lean"], args.replay)
            la_lean = math.copysign(args.previous["sides"][side]["limit_aware"]["lean"], r["lean"])
            la_run = ab.run("limit-aware", lean=la_lean, duration=args.replay)
            r["replay"] = {"duration": args.replay, "lean": r["lean"], "status": rep.status,
                           "settle_time": rep.settle_time, "summary": rep.summary()}
            r["limit_aware_fraction"] = abs(la_lean) / r["estimate"]
            with atomic_path(figs[side]) as tmp:
                fig = plot_stroke_runs({"best stroke (refined)": (rep, t_h), "limit-aware": (la_run, math.nan)},
                                       ab.limits.q2_max, ab.am.waist_effort, title=(
                                           f"3D Atlas, {side}: best stroke at the refined 3D estimate vs "
                                           f"limit-aware at its own limit"))
                fig.savefig(tmp, dpi=110, format="png")
                close_figure(fig)
        if not args.quiet:
            print(f"{side}: lean {r['lean']:+.5f} {'recovered' if r['search']['feasible'] else 'not recovered'} "
                  f"after {r['search']['evaluations']} evaluations: estimate {r['estimate']:.5f}",
                  file=sys.stderr, flush=True)
    res["cpu_time"] = time.process_time() - c0
    res["wall_time"] = time.perf_counter() - w0
    save_json(out, res)
    return 0


def run(args) -> int:
    sides, ceiling, out, figs = check(args)
    if args.refine_from:
        return run_refine(args, sides, out, figs)
    try:
        import cma  # noqa: F401
    except ImportError:
        from atlas_balance.atlas.limit3d import Limit3DError

        raise Limit3DError("the cma package is not installed (pip install 'atlas-balance[mujoco]')") from None
    from atlas_balance.atlas.limit3d import limit_aware_limit, physical_limit_3d, replay
    from atlas_balance.atlas.sim import AtlasBalance
    from atlas_balance.output import atomic_path, save_json
    from atlas_balance.plotting import close_figure
    from atlas_balance.plotting.limit3d_plots import plot_stroke_runs

    c0, w0 = time.process_time(), time.perf_counter()
    ab = AtlasBalance(args.urdf)
    result = {"ceiling": ceiling, "sides": {}, "limits": ab.limits}
    say = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    for side in sides:
        say(f"{side}: limit-aware's own 3D limit (bisection, {args.lower_iterations} halvings of [0, {ceiling}])")
        la = limit_aware_limit(ab, side, ceiling, args.lower_iterations, duration=args.replay)
        say(f"{side}: limit-aware recovers {la['lean']:.5f} rad")
        r = physical_limit_3d(ab, side, la["lean"], ceiling, args.iterations, args.evaluations, args.restarts,
                              args.duration, seed=args.seed, quiet=args.quiet)
        sgn = 1.0 if side == "left" else -1.0
        runs, rep = {}, None
        if r.best_stroke is not None:
            rep, t_h = replay(ab, r.best_stroke, sgn * r.estimate, args.replay)
            runs["best stroke"] = (rep, t_h)
        infeasible = [s for s in r.leans if not s.feasible]
        fail = None
        if infeasible:  # the best candidate at the smallest lean not recovered: how it fails
            s_min = min(infeasible, key=lambda s: abs(s.lean))
            fail, t_f = replay(ab, s_min.best_stroke, s_min.lean, args.replay)
            runs["best candidate, first lean not recovered"] = (fail, t_f)
        la_run = ab.run("limit-aware", lean=sgn * la["lean"], duration=args.replay)
        runs["limit-aware"] = (la_run, math.nan)
        entry = r.to_json()
        entry["limit_aware"] = la
        entry["limit_aware_fraction"] = la["lean"] / r.estimate
        entry["replay"] = ({"duration": args.replay, "lean": sgn * r.estimate, "status": rep.status,
                            "settle_time": rep.settle_time, "summary": rep.summary()} if rep is not None else None)
        entry["first_infeasible_replay"] = ({"lean": fail.lean, "status": fail.status, "message": fail.message,
                                             "duration": float(fail.t[-1]), "summary": fail.summary()}
                                            if fail is not None else None)
        result["sides"][side] = entry
        say(f"{side}: 3D estimate {r.estimate:.5f} rad (resolution {r.resolution:.5f}), limit-aware "
            f"{la['lean']:.5f} = {100 * entry['limit_aware_fraction']:.1f} %, replay "
            f"{rep.status if rep is not None else '-'}")
        with atomic_path(figs[side]) as tmp:
            fig = plot_stroke_runs(runs, ab.limits.q2_max, ab.am.waist_effort, title=(
                f"3D Atlas, {side}: best stroke at the 3D estimate vs limit-aware at its own limit"))
            fig.savefig(tmp, dpi=110, format="png")
            close_figure(fig)
    result["cpu_time"] = time.process_time() - c0
    result["wall_time"] = time.perf_counter() - w0
    save_json(out, result)
    say(f"wrote {out} ({result['cpu_time']:.0f} s CPU, {result['wall_time']:.0f} s wall)")
    return 0


def main(argv=None) -> int:
    from atlas_balance.cli import run_script

    return run_script(build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
