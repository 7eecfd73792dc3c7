"""The state estimator on the whole robot: the measurement behind the estimator issue's targets.
limit-aware on the 3D Atlas in MuJoCo, its lean from the pelvis IMU, each case's largest lean
caught toward each side (6 s runs, bisection of [0, 0.024] rad in 6 halvings: 0.375 mrad;
atlas.robustness.caught_range) without the estimator (``today``: the raw measurement) and behind
it (``estimator``: AtlasBalance.run(..., estimator="kf"), the ROBOT settings), and whether the
caught runs come to rest. Needs MuJoCo and the Atlas URDF.

    python scripts/estimation_study.py --urdf ../shared/atlas/atlas_v5.urdf
    python scripts/estimation_study.py --urdf ... --cases nominal,noise --quick --out /tmp/e.json --plot /tmp/e.png

The cases: nominal; IMU noise 2 mrad / 20 mrad/s; lean bias +-2 mrad; upper-body mass and
centre-of-mass height -+10 %, each with the controller on the URDF model and calibrated on the
perturbed robot (atlas.calibration.calibrate, once per perturbation, then balanced with its
params); a 5 ms measurement delay; and "realistic" (noise 1 mrad / 10 mrad/s, bias +1 mrad,
mass -5 %, COM height +5 % calibrated, delay 3 ms). A noisy case is caught when every one of
``--seeds`` noise seeds is (a noise-free run draws nothing: one run). After the bisection, the
runs at 1, 0.9 and 0.5 x the caught lean, every seed: ``rests`` is the share of the caught runs
(upright all run) that are balanced (at rest in the settle band). A case with a lean bias also
runs from 5 mrad toward each side: where it rests (the true final lean and waist).

The targets (with the estimator; :func:`targets`: caught leans at least so much toward each
side; "rests": at least TARGET_RESTS of the caught runs of both sides balanced; a bias case
balanced from 5 mrad toward each side, its true final lean and waist within TARGET_BIAS_Q1 and
TARGET_BIAS_Q2) are checked and reported PASS/FAIL with their numbers in the JSON and on
stdout, today's beside them. The independent runs (one
calibration, one case's side of one variant each) go to ``--workers`` processes, one
AtlasBalance each (atlas_balance.simulation.executors' pool: Ctrl-C or SIGTERM stops them).
Progress on stderr; the JSON (--out) and the figure (--plot) are written atomically at the end.
Bad input: one line on stderr, exit 2, before any run; SIGTERM: exit 143, no file left.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from atlas_balance.errors import InputError

REPO = Path(__file__).resolve().parents[1]
CONTROLLER = "limit-aware"
#: variant -> AtlasBalance.run's estimator
VARIANTS = {"today": "none", "estimator": "kf"}
HI, ITERATIONS, QUICK_ITERATIONS = 0.024, 6, 3
DURATION = 6.0
FRACTIONS = (1.0, 0.9, 0.5)
PROBE = 0.005  # rad: the biased cases' run toward each side, for where they rest
#: the caught-lean targets [rad] (left, right) and the nominal's share of today's nominal range
TARGET_CAUGHT = (0.0118, 0.0122)
TARGET_REALISTIC = (0.0111, 0.0115)
TODAY_NOMINAL, NOMINAL_SHARE = (0.0131, 0.0135), 0.95
TARGET_RESTS = 0.9  # share of the caught runs that come to rest
TARGET_BIAS_Q1, TARGET_BIAS_Q2 = 2e-3, 0.02  # rad: |final lean|, |final waist| of a biased run at rest


@dataclass(frozen=True)
class StudyCase:
    """One case of the study: the robustness case and whether the controller is calibrated on
    the perturbed robot (else it keeps the URDF model)."""

    case: object  # atlas.robustness.RobustnessCase
    calibrated: bool = False
    label: str = ""  # the figure's short name

    @property
    def key(self) -> str:
        return self.case.key

    @property
    def perturbation(self) -> tuple[float, float]:
        return (self.case.mass_scale, self.case.com_height_scale)


def study_cases() -> tuple:
    from atlas_balance.atlas.robustness import RobustnessCase as C

    out = [StudyCase(C("nominal", "nominal"), label="nominal"),
           StudyCase(C("IMU noise 2 mrad, 20 mrad/s", "noise", lean_noise=2e-3, lean_rate_noise=2e-2),
                     label="noise 2 mrad, 20 mrad/s"),
           StudyCase(C("lean bias +2 mrad", "bias_plus", lean_bias=2e-3), label="bias +2 mrad"),
           StudyCase(C("lean bias -2 mrad", "bias_minus", lean_bias=-2e-3), label="bias -2 mrad")]
    for key, what, kw in (("mass_minus", "mass -10 %", {"mass_scale": 0.9}),
                          ("mass_plus", "mass +10 %", {"mass_scale": 1.1}),
                          ("com_height_minus", "COM height -10 %", {"com_height_scale": 0.9}),
                          ("com_height_plus", "COM height +10 %", {"com_height_scale": 1.1})):
        out.append(StudyCase(C(f"upper-body {what}, URDF model", key, **kw), label=f"{what}, URDF model"))
        out.append(StudyCase(C(f"upper-body {what}, calibrated", f"{key}_cal", **kw), calibrated=True,
                             label=f"{what}, calibrated"))
    out.append(StudyCase(C("delay 5 ms", "delay", delay=0.005), label="delay 5 ms"))
    out.append(StudyCase(C("realistic (noise 1 mrad, 10 mrad/s, bias +1 mrad, mass -5 %, COM height +5 %, "
                           "calibrated, delay 3 ms)", "realistic", lean_noise=1e-3, lean_rate_noise=1e-2,
                           lean_bias=1e-3, mass_scale=0.95, com_height_scale=1.05, delay=0.003), calibrated=True,
                         label="realistic (calibrated)"))
    return tuple(out)


def targets() -> list[dict]:
    """The estimator issue's targets, each on one case: caught leans [rad] at least (left,
    right), a share of the caught runs at rest, or (``bias``) the runs from PROBE at rest with
    |final lean| <= TARGET_BIAS_Q1 and |final waist| <= TARGET_BIAS_Q2."""
    lo, ro = TARGET_CAUGHT
    out = [{"name": "IMU noise 2 mrad / 20 mrad/s: caught and at rest", "case": "noise", "left": lo, "right": ro,
            "rests": TARGET_RESTS},
           {"name": "lean bias +2 mrad: rests near upright", "case": "bias_plus", "bias": True},
           {"name": "lean bias -2 mrad: rests near upright", "case": "bias_minus", "bias": True}]
    for key, what in (("mass_minus", "mass -10 %"), ("mass_plus", "mass +10 %"),
                      ("com_height_minus", "COM height -10 %"), ("com_height_plus", "COM height +10 %")):
        out.append({"name": f"upper-body {what}, calibrated: caught", "case": f"{key}_cal", "left": lo, "right": ro})
    out.append({"name": "delay 5 ms: caught", "case": "delay", "left": lo, "right": ro})
    out.append({"name": "realistic: caught and at rest", "case": "realistic", "left": TARGET_REALISTIC[0],
                "right": TARGET_REALISTIC[1], "rests": TARGET_RESTS})
    out.append({"name": f"nominal: caught >= {NOMINAL_SHARE:g} x today's ({TODAY_NOMINAL[0]}, {TODAY_NOMINAL[1]})",
                "case": "nominal", "left": NOMINAL_SHARE * TODAY_NOMINAL[0], "right": NOMINAL_SHARE * TODAY_NOMINAL[1]})
    return out


# ----------------------------------------------------------------------------- the workers

_AB = None  # this process's AtlasBalance (one per worker) and the URDF model it starts with
_URDF_MODEL = None


def init_worker(urdf: str) -> None:
    """Build this process's AtlasBalance once (a few seconds)."""
    global _AB, _URDF_MODEL
    from atlas_balance.atlas import AtlasBalance

    _AB = AtlasBalance(urdf)
    _URDF_MODEL = (_AB.params, _AB.terms)


def run_task(task: tuple):
    """One independent piece of the study in this process's AtlasBalance: ("calibrate", key,
    mass_scale, com_height_scale) -> the calibration's params, terms and fitted values (or its
    error); ("range", id, variant, StudyCase, (params, terms) or None, settings) -> the side's
    caught_range. Returns (task kind, id, result, CPU seconds)."""
    from atlas_balance.atlas.robustness import caught_range, perturb_upper_body

    ab = _AB
    c0 = time.process_time()
    if task[0] == "calibrate":
        from atlas_balance.atlas.calibration import CalibrationError, calibrate

        _, key, ms, cs = task
        ab.use_params(*_URDF_MODEL)
        w0 = time.perf_counter()
        try:
            with perturb_upper_body(ab, ms, cs):
                cal = calibrate(ab)
        except CalibrationError as exc:
            return "calibrate", key, {"error": str(exc)}, time.process_time() - c0
        out = {"mass_scale": ms, "com_height_scale": cs, "model": (cal.params, cal.terms),
               "params": cal.params.to_dict(), "terms": cal.terms.to_dict(),
               "estimates": {k: e.to_json() for k, e in cal.estimates.items()}, "wall_s": time.perf_counter() - w0}
        return "calibrate", key, out, time.process_time() - c0
    _, tid, variant, sc, model, st = task
    ab.use_params(*(model or _URDF_MODEL))
    with perturb_upper_body(ab, *sc.perturbation):
        r = caught_range(ab, st["controller"], sc.case, tid[2], st["hi"], st["iterations"], st["duration"],
                         st["seeds"], estimator=VARIANTS[variant], fractions=st["fractions"],
                         probe=st["probe"] if sc.case.lean_bias != 0.0 else None)
    return "range", tid, r, time.process_time() - c0


def _execute(tasks, workers: int, urdf: str, collect) -> None:
    from atlas_balance.simulation.executors import run_local, run_processes

    if workers == 1:
        if _AB is None:
            init_worker(urdf)
        run_local(run_task, tasks, collect)
    else:
        run_processes(run_task, workers, tasks, collect, initializer=functools.partial(init_worker, urdf))


# ----------------------------------------------------------------------------- the study


def run_study(urdf, cases=None, variants=tuple(VARIANTS), seeds: int = 2, iterations: int = ITERATIONS,
              workers: int = 2, progress=None) -> dict:
    """The study (module docstring) of ``cases`` (StudyCase; default all) for ``variants``:
    the JSON-ready result with the targets checked. ``progress(text)`` after each piece."""
    cases = list(study_cases() if cases is None else cases)
    settings = {"controller": CONTROLLER, "hi": HI, "iterations": iterations, "duration": DURATION,
                "seeds": seeds, "fractions": list(FRACTIONS), "probe": PROBE}
    say = progress or (lambda text: None)
    w0 = time.perf_counter()
    cpu = [0.0]
    perturbations = {}
    for sc in cases:
        if sc.calibrated:
            perturbations.setdefault(sc.perturbation, sc.key.removesuffix("_cal"))
    calibrations = {}
    ranges = {}
    n_total = len(perturbations) + 2 * len(variants) * len(cases)
    done = [0]

    def collect(res):
        kind, tid, r, c = res
        cpu[0] += c
        done[0] += 1
        if kind == "calibrate":
            calibrations[tid] = r
            what = r.get("error") or f"calibrated in {r['wall_s']:.1f} s"
            say(f"{done[0]}/{n_total} {tid}: {what}")
        else:
            ranges[tid] = r
            rests = "-" if r["rests"] is None else f"{r['resting_runs']}/{r['caught_runs']}"
            say(f"{done[0]}/{n_total} {tid[0]}, {tid[1]}, {tid[2]}: caught {r['caught']:.5f} rad, at rest {rests}")

    def range_tasks(calibrated: bool):
        out = []
        for sc in cases:
            if sc.calibrated != calibrated:
                continue
            model = None
            if calibrated:
                cal = calibrations[perturbations[sc.perturbation]]
                if "error" in cal:
                    continue
                model = cal["model"]
            for variant in variants:
                for side in ("left", "right"):
                    out.append(("range", (variant, sc.key, side), variant, sc, model, settings))
        return sorted(out, key=lambda t: not t[3].case.noisy)  # the longest (two seeds) first

    say(f"{len(cases)} cases x {len(variants)} variants x 2 sides and {len(perturbations)} calibrations "
        f"on {workers} worker{'s' if workers > 1 else ''}")
    from atlas_balance.simulation.executors import shutdown_pools

    try:  # the calibrations first, beside the cases that need none; then the calibrated cases
        first = [("calibrate", key, ms, cs) for (ms, cs), key in perturbations.items()] + range_tasks(False)
        _execute(first, workers, str(urdf), collect)
        _execute(range_tasks(True), workers, str(urdf), collect)
    finally:
        shutdown_pools()  # the workers end with the study (an interrupt has terminated them already)

    rows = []
    for sc in cases:
        row = {"key": sc.key, "name": sc.case.name, "label": sc.label or sc.key, "case": dataclasses.asdict(sc.case),
               "calibrated": sc.calibrated, "variants": {}}
        if sc.calibrated:
            ck = perturbations[sc.perturbation]
            row["calibration"] = ck
            if "error" in calibrations[ck]:
                row["error"] = f"calibration failed: {calibrations[ck]['error']}"
        for variant in variants:
            sides = {side: ranges.get((variant, sc.key, side)) for side in ("left", "right")}
            row["variants"][variant] = {k: v for k, v in sides.items() if v is not None}
        rows.append(row)
    result = {**settings, "resolution": HI / 2**iterations, "lean_source": "imu", "variants": dict(VARIANTS),
              "estimator_settings": _robot_settings(),
              "criterion": "caught: upright within the limits all run; rests: balanced (at rest in the settle band)",
              "calibrations": {k: {kk: vv for kk, vv in v.items() if kk != "model"} for k, v in calibrations.items()},
              "cases": rows, "workers": workers}
    result["targets"] = check_targets(result)
    result["wall_s"] = time.perf_counter() - w0
    result["cpu_s"] = cpu[0]
    return result


def _robot_settings() -> dict:
    from atlas_balance.estimation.estimator import ROBOT

    return ROBOT.to_dict()


def _row(result, key):
    return next((c for c in result["cases"] if c["key"] == key), None)


def _pooled_rests(sides: dict):
    up = sum(s["caught_runs"] for s in sides.values())
    rest = sum(s["resting_runs"] for s in sides.values())
    return (rest / up if up else None), rest, up


def evaluate(target: dict, row: dict | None, variant: str) -> dict:
    """One target on one variant's results: {"pass": True/False/None (not run), "numbers", "why"}."""
    sides = (row or {}).get("variants", {}).get(variant, {})
    if row is None or set(sides) != {"left", "right"}:
        why = (row or {}).get("error", "not run")
        return {"pass": None if row is None or "error" not in row else False, "numbers": {}, "why": why}
    ok, why, nums = True, [], {}
    for side in ("left", "right"):
        if target.get(side) is not None:
            v = sides[side]["caught"]
            nums[f"caught_{side}"] = v
            if not v >= target[side]:
                ok = False
                why.append(f"{side} {v:.5f} < {target[side]:.5f}")
    if target.get("rests") is not None:
        share, rest, up = _pooled_rests(sides)
        nums["rests"], nums["resting_runs"], nums["caught_runs"] = share, rest, up
        if share is None or share < target["rests"]:
            ok = False
            why.append(f"at rest {rest}/{up} caught runs < {100 * target['rests']:.0f} %")
    if target.get("bias"):
        probes = [dict(p, side=side) for side in ("left", "right") for p in sides[side].get("probe", [])]
        nums["probe"] = [{k: p[k] for k in ("side", "seed", "lean", "status", "final_q1", "final_q2")} for p in probes]
        if not probes:
            ok = False
            why.append("no run from the probe lean")
        for p in probes:
            if p["status"] != "balanced":
                ok = False
                why.append(f"from {p['lean']:+.4f} rad: {p['status']}")
            if not abs(p["final_q1"]) <= TARGET_BIAS_Q1:
                ok = False
                why.append(f"from {p['lean']:+.4f} rad: |final lean| {1e3 * abs(p['final_q1']):.2f} mrad > "
                           f"{1e3 * TARGET_BIAS_Q1:g}")
            if not abs(p["final_q2"]) <= TARGET_BIAS_Q2:
                ok = False
                why.append(f"from {p['lean']:+.4f} rad: |final waist| {abs(p['final_q2']):.4f} rad > "
                           f"{TARGET_BIAS_Q2:g}")
    return {"pass": ok, "numbers": nums, "why": "; ".join(why)}


def check_targets(result: dict) -> list[dict]:
    """Each target with the estimator (its verdict) and today (for comparison)."""
    out = []
    for t in targets():
        row = _row(result, t["case"])
        e = {**t}
        for variant in result["variants"]:
            e[variant] = evaluate(t, row, variant)
        e["pass"] = e.get("estimator", {}).get("pass")
        out.append(e)
    return out


# ----------------------------------------------------------------------------- the report


def _mrad(v):
    return "-" if v is None else f"{1e3 * v:6.3f}"


def _rests(sides, side):
    s = sides.get(side)
    if not s or s["rests"] is None:
        return "  -  "
    return f"{s['resting_runs']}/{s['caught_runs']}"


def report(result: dict) -> str:
    lines = [f"{result['controller']}, lean from the IMU, {result['duration']:g} s runs, bisection of "
             f"[0, {result['hi']}] rad in {result['iterations']} halvings ({1e3 * result['resolution']:.3g} mrad); "
             f"caught [mrad] left / right, at rest = balanced / caught runs (1, 0.9, 0.5 x caught, every seed)"]
    variants = list(result["variants"])
    head = f"{'case':20s}" + "".join(f" | {v + ': caught L / R':>24s} {'rest L':>6s} {'rest R':>6s}" for v in variants)
    lines += [head, "-" * len(head)]
    for row in result["cases"]:
        line = f"{row['key']:20s}"
        for v in variants:
            sides = row["variants"].get(v, {})
            cl, cr = (sides.get(s, {}).get("caught") for s in ("left", "right"))
            line += f" | {_mrad(cl):>11s} / {_mrad(cr):<10s} {_rests(sides, 'left'):>6s} {_rests(sides, 'right'):>6s}"
        if "error" in row:
            line += f"  ({row['error']})"
        lines.append(line)
        for v in variants:
            for side, s in row["variants"].get(v, {}).items():
                for p in s.get("probe", []):
                    lines.append(f"{'':20s}   {v}: from {1e3 * p['lean']:+.1f} mrad (seed {p['seed']}): {p['status']}, "
                                 f"final lean {1e3 * p['final_q1']:+.3f} mrad, waist {p['final_q2']:+.4f} rad")
    lines.append("targets (with the estimator; today's in brackets):")
    for t in result["targets"]:
        verdict = {True: "PASS", False: "FAIL", None: "not run"}[t["pass"]]
        e, today = t.get("estimator", {}), t.get("today", {})
        lines.append(f"  {verdict:7s} {t['name']}: {_numbers(e)}{'  -- ' + e['why'] if e.get('why') else ''}"
                     f"  [today: {({True: 'pass', False: 'fail', None: 'not run'}[today.get('pass')])}"
                     f"{', ' + _numbers(today) if today.get('numbers') else ''}]")
    return "\n".join(lines)


def _numbers(ev: dict) -> str:
    n = ev.get("numbers", {})
    parts = []
    if "caught_left" in n or "caught_right" in n:
        parts.append(f"caught {_mrad(n.get('caught_left')).strip()} / {_mrad(n.get('caught_right')).strip()} mrad")
    if "rests" in n:
        parts.append(f"at rest {n['resting_runs']}/{n['caught_runs']}")
    for p in n.get("probe", []):
        parts.append(f"from {1e3 * p['lean']:+.0f} mrad {p['status']} at {1e3 * p['final_q1']:+.2f} mrad, "
                     f"{p['final_q2']:+.4f} rad")
    return "; ".join(parts) if parts else "-"


# ----------------------------------------------------------------------------- command line


def build_parser():
    from atlas_balance.cli.common import ArgumentParser, whole_number, workers_arg

    p = ArgumentParser(prog="estimation_study.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--urdf", required=True, help="Atlas URDF")
    p.add_argument("--out", default=str(REPO / "docs" / "estimation3d.json"), help="JSON result")
    p.add_argument("--plot", default=str(REPO / "docs" / "img" / "estimation_3d.png"), help="figure (PNG)")
    p.add_argument("--cases", default=None, help="comma-separated case keys (default: all)")
    p.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated: today, estimator")
    p.add_argument("--seeds", type=whole_number(1, 20), default=2, help="noise seeds a noisy case must pass with")
    p.add_argument("--iterations", type=whole_number(1, 12), default=None,
                   help=f"bisection halvings per side (default {ITERATIONS}; {QUICK_ITERATIONS} with --quick)")
    p.add_argument("--workers", type=workers_arg, default=2, help="worker processes")
    p.add_argument("--quick", action="store_true", help=f"a smoke run: {QUICK_ITERATIONS} halvings")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


class StudyError(InputError):
    """A bad flag of the study (one line, exit 2)."""


def check(args):
    """The flags, before any work: (cases, variants, iterations, out, plot); a StudyError names
    a bad one."""
    from atlas_balance.output import check_output_path

    all_cases = {sc.key: sc for sc in study_cases()}
    if args.cases is None:
        cases = list(all_cases.values())
    else:
        keys = [k.strip() for k in args.cases.split(",") if k.strip()]
        if not keys:
            raise StudyError(f"--cases {args.cases!r} names no case")
        unknown = [k for k in keys if k not in all_cases]
        if unknown:
            raise StudyError(f"--cases: {', '.join(map(repr, unknown))} not among {', '.join(all_cases)}")
        cases = [sc for k, sc in all_cases.items() if k in keys]
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    bad = [v for v in variants if v not in VARIANTS]
    if bad or not variants:
        raise StudyError(f"--variants {args.variants!r}: each must be one of {', '.join(VARIANTS)}")
    variants = [v for v in VARIANTS if v in variants]
    iterations = args.iterations or (QUICK_ITERATIONS if args.quick else ITERATIONS)
    if not Path(args.urdf).is_file():
        raise StudyError(f"--urdf {args.urdf!r} is not a file")
    out = check_output_path(args.out, "--out")
    plot = check_output_path(args.plot, "--plot")
    if Path(out).resolve() == Path(plot).resolve():
        raise StudyError(f"--out and --plot are the same file {str(out)!r}")
    if Path(plot).suffix.lower() != ".png":
        raise StudyError(f"--plot {str(args.plot)!r} must end in .png")
    return cases, variants, iterations, out, plot


def run(args) -> int:
    cases, variants, iterations, out, plot = check(args)
    from atlas_balance.atlas.model import import_mujoco
    from atlas_balance.output import atomic_path, save_json
    from atlas_balance.plotting import close_figure
    from atlas_balance.plotting.estimation_plots import plot_study_ranges

    import_mujoco()  # the MuJoCo extra, before any worker starts
    t0 = time.perf_counter()
    say = (lambda m: None) if args.quiet else (
        lambda m: print(f"[{time.perf_counter() - t0:7.1f} s] {m}", file=sys.stderr, flush=True))
    result = run_study(args.urdf, cases, variants, args.seeds, iterations, args.workers, progress=say)
    with atomic_path(plot) as tmp:
        fig = plot_study_ranges(result)
        fig.savefig(tmp, dpi=110, format="png")
        close_figure(fig)
    save_json(out, result)
    print(report(result))
    print(f"{result['wall_s'] / 60:.1f} min wall, {result['cpu_s'] / 60:.1f} min CPU in the workers; wrote {out} "
          f"and {plot}")
    return 0


def main(argv=None) -> int:
    from atlas_balance.cli import run_script

    return run_script(build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
