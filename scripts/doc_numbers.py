"""The numbers quoted in README.md and docs/*.md, measured by running the package.

Every quoted number sits between markers, ``<!--n:KEY-->VALUE<!--/n-->`` (invisible when the
Markdown is rendered), and its measured value is kept in ``docs/numbers.json`` with the command
or function that measured it. This script measures them again and, with ``--write``, rewrites
``docs/numbers.json`` and every marked value in the text; ``tests/test_numbers.py`` recomputes
the fast ones and checks that the text says what the JSON holds, so the text cannot drift.

    python scripts/doc_numbers.py            # measure the fast numbers (about 20 s warm), show changes
    python scripts/doc_numbers.py --all      # also the slow ones (compare: about 10 min; Atlas 3D
                                         #   recovery limits: about 10 min), needs ../shared/atlas
    python scripts/doc_numbers.py --all --write

Numbers whose measurement needs data from ../shared/ are skipped (with a word) when it is absent.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
NUMBERS = REPO / "docs" / "numbers.json"
TEXTS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
MARK = re.compile(r"<!--n:([\w.\-+]+)-->(.*?)<!--/n-->")
SHARED = Path(os.environ.get("ATLAS_BALANCE_SHARED", REPO.parent / "shared"))
URDF = SHARED / "atlas" / "atlas_v5.urdf"


def fmt(value, spec: str) -> str:
    """The text of a number: ``spec`` is a format spec; "-0.0000" never appears."""
    if value is None:
        return "–"
    if isinstance(value, str):
        return value
    text = format(value, spec)
    if re.fullmatch(r"-0\.?0*(e[+-]?0+)?%?", text):
        text = text[1:]
    return text.replace("-", "−") if spec.endswith("u") else text


def _entry(value, spec, source):
    return {"value": value, "format": spec, "text": fmt(value, spec), "source": source}


# ------------------------------------------------------------------ fast measurements


def measure_note() -> dict:
    """The note's example: the demo run, the library example, the claims, the singularity."""
    import numpy as np

    import atlas_balance as ab
    from atlas_balance.analysis import experiments as ex
    from atlas_balance.analysis.capture import capture_lean_bound
    from atlas_balance.analysis.reproduce import reproduce
    from atlas_balance.model.gravity import linearized_gravity_model

    p = ab.AcrobotParams.seed_example()
    out = {}
    torque, pd = ex.sliding_mode_runs(p)
    src = "atlas_balance.analysis.experiments.sliding_mode_runs (atlas-balance demo)"
    out["demo.max_q2"] = _entry(float(pd.max_abs_q2), ".2f", src)
    out["demo.reach_time"] = _entry(float(pd.reach_time), ".2f", src)
    out["demo.settle_time"] = _entry(float(pd.settle_time), ".1f", src)
    out["demo.torque_spike_time"] = _entry(float(pd.t[int(np.argmax(np.abs(pd.tau2)))]), ".3f", src)
    lib = ab.simulate(p, ab.make_controller("sliding-pd", p), (0.05, 0, 0, 0), 6.0, tau_max=80.0)
    src = "README library example"
    out["lib.settle_time"] = _entry(float(lib.settle_time), ".3f", src)
    out["lib.max_tau2"] = _entry(float(lib.max_abs_tau2), ".1f", src)
    claims = {c.key: c for c in reproduce(p)}
    out["reproduce.passed"] = _entry(sum(c.passed for c in claims.values()), "d", "atlas-balance reproduce")
    out["reproduce.total"] = _entry(len(claims), "d", "atlas-balance reproduce")
    specs = {"ratio_q2_0": ".4f", "ratio_q2_1.5": ".3f", "fit_Kg1": ".1f", "fit_Kg2": ".2f"}
    for key, spec in specs.items():
        out[f"reproduce.{key}"] = _entry(float(claims[key].measured), spec, "atlas-balance reproduce")
    for key, c in claims.items():
        if key not in specs and isinstance(c.measured, (int, float)) and math.isfinite(c.measured):
            out[f"reproduce.{key}"] = _entry(float(c.measured), ".3g", "atlas-balance reproduce")
        elif key not in specs:
            out[f"reproduce.{key}"] = _entry(str(c.measured), "s", "atlas-balance reproduce")
    # the b4 = 0 singularity, fitted and tangent gravity models
    from scipy.optimize import brentq

    from atlas_balance.model.gravity import fit_gravity_model

    for label, g in (("fitted", fit_gravity_model(p).model), ("tangent", linearized_gravity_model(p))):
        def b4(q2, g=g):
            m11 = p.a + p.b + 2 * p.c * math.cos(q2)
            return g.Kg2 - g.Kg1 * (p.b + p.c * math.cos(q2)) / m11
        out[f"singular_q2.{label}"] = _entry(brentq(b4, 0.5, 2.0), ".2f", "b4(q2) = 0 (errata 8)")
    out["capture.fitted_q2_0.6"] = _entry(capture_lean_bound(p, 0.6), ".4f", "analysis.capture (q2 <= 0.6 rad)")
    out["capture.tangent_q2_0.6"] = _entry(capture_lean_bound(p, 0.6, linearized_gravity_model(p)), ".4f",
                                           "analysis.capture, tangent model")
    return out


def measure_roa() -> dict:
    import atlas_balance as ab
    from atlas_balance.analysis.roa import parse_grid, roa_grid

    p = ab.AcrobotParams.seed_example()
    out = {}
    axes = parse_grid("q1=-0.1:0.1:81,q1d=-0.5:0.5:81")
    for tag, q2 in (("free", math.inf), ("q2_0.6", 0.6)):
        r = roa_grid(p, ab.make_controller("sliding-pd", p), axes, 5.0, ab.SimulationOptions(q2_limit=q2))
        s = r.summary()
        src = f"atlas-balance roa --grid q1=-0.1:0.1:81,q1d=-0.5:0.5:81 {'--q2-limit 0.6' if q2 < 1 else ''}".strip()
        out[f"roa.{tag}.success"] = _entry(100 * s["success_fraction"], ".1f", src)
        out[f"roa.{tag}.area"] = _entry(s["area"], ".4f", src)
    return out


def measure_identify() -> dict:
    if not URDF.is_file():
        print(f"numbers: {URDF} absent: identification numbers skipped", file=sys.stderr)
        return {}
    from atlas_balance.identification import identify, load_urdf

    robot = load_urdf(URDF)
    out = {}
    for posture in ("zero", "arms-down"):
        ident = identify(robot, "right", posture)
        p = ident.params
        src = f"atlas-balance identify --urdf atlas_v5.urdf --posture {posture} (swing-leg lift 0.5 rad)"
        for k, spec in (("L1", ".3f"), ("m1", ".2f"), ("Lc1", ".3f"), ("Ic1", ".2f"), ("m2", ".2f"), ("Lc2", ".3f"),
                        ("Ic2", ".2f")):
            out[f"identify.{posture}.{k}"] = _entry(getattr(p, k), spec, src)
        out[f"identify.{posture}.M12_M11"] = _entry(ident.M12_M11, ".3f", src)
        out[f"identify.{posture}.Kg1"] = _entry(ident.Kg1, ".0f", src)
        out[f"identify.{posture}.Kg2"] = _entry(ident.Kg2, ".0f", src)
        out[f"identify.{posture}.offset"] = _entry(ident.posture_offset, ".3f", src)
        out[f"identify.{posture}.com_exit"] = _entry(ident.com_exit_lean[1], ".3f", src)
    return out


FAST = (measure_note, measure_roa, measure_identify)


# ------------------------------------------------------------------ slow measurements


COMPARE_RUNS = (("free", []), ("q2_0.6", ["--q2-limit", "0.6"]))


def compare_numbers(d: dict, tag: str, extra) -> dict:
    """The numbers of one ``compare --json`` result."""
    out = {}
    src = ("atlas-balance compare " + " ".join(extra)).strip()
    for row in d["controllers"]:
        name = row["controller"]
        for k, v in row.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) or v is None:
                spec = ".2f" if ("fraction" in k or "settle" in k) else ".4f"
                out[f"compare.{tag}.{name}.{k}"] = _entry(v, spec, src)
            elif isinstance(v, str):
                out[f"compare.{tag}.{name}.{k}"] = _entry(v, "s", src)
    for k, v in d["physical"].items():
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            out[f"compare.{tag}.physical.{k}"] = _entry(v, ".4f", src)
    return out


def measure_compare() -> dict:
    """The two compare tables of the README, from the command itself (about 10 min each)."""
    import subprocess

    out = {}
    for tag, extra in COMPARE_RUNS:
        cmd = [sys.executable, "-m", "atlas_balance", "compare", "--json", "--no-plot", "--quiet", *extra]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
        if r.returncode != 0:
            raise SystemExit(f"numbers: {' '.join(cmd)} failed: {r.stderr.strip()}")
        out.update(compare_numbers(json.loads(r.stdout), tag, extra))
    return out


def measure_atlas() -> dict:
    """3D recovery limits on Atlas v5 (docs/atlas.md tables, README): bisection over 6 s runs,
    sliding-pd, sliding-torque and LQR in the zero posture, sliding-pd and LQR arms down
    (about 5 min)."""
    if not URDF.is_file():
        print(f"numbers: {URDF} absent: Atlas numbers skipped", file=sys.stderr)
        return {}
    from atlas_balance.atlas.sim import AtlasBalance, recovery_limits
    from atlas_balance.identification import load_urdf

    robot = load_urdf(URDF)
    out = {}
    for posture, controllers in (("zero", ("sliding-pd", "sliding-torque", "lqr", "limit-aware")),
                                 ("arms-down", ("sliding-pd", "lqr"))):
        ab = AtlasBalance(robot=robot, posture=posture)
        for name in controllers:
            pre = "atlas" if (posture, name) == ("zero", "sliding-pd") else f"atlas.{posture}.{name}"
            for kind, spec in (("lean", ".4f"), ("push", ".2f")):
                lim = recovery_limits(ab, name, kind, 6.0)
                src = f"atlas-balance atlas --urdf atlas_v5.urdf --posture {posture} --controller {name} --limits"
                for k in ("3d_left", "3d_right", "acrobot_left", "acrobot_right"):
                    out[f"{pre}.{kind}.{k}"] = _entry(lim[k], spec, src)
                out[f"{pre}.{kind}.resolution"] = _entry(lim["resolution"], ".2g", src)
            if pre == "atlas":
                lean = out["atlas.lean.3d_left"]["value"]
                r = ab.run("sliding-pd", lean=lean, duration=6.0)
                out["atlas.waist_swing_per_lean"] = _entry(float(abs(r.back_bkx).max()) / lean, ".0f",
                                                          "max |back_bkx| / lean at the largest recovered lean")
    return out


def measure_identify_3d() -> dict:
    """identify --measure: the static gravity grid and the fast waist moves in MuJoCo (~30 s)."""
    if not URDF.is_file():
        print(f"numbers: {URDF} absent: measured identification skipped", file=sys.stderr)
        return {}
    from atlas_balance.atlas.experiments import compare, fast_moves, static_gravity_grid
    from atlas_balance.atlas.sim import AtlasBalance
    from atlas_balance.identification import load_urdf

    ab = AtlasBalance(robot=load_urdf(URDF))
    comp = compare(ab.ident, static_gravity_grid(ab), fast_moves(ab))
    src = "atlas-balance identify --urdf atlas_v5.urdf --measure"
    return {f"measure.{k}": _entry(100 * row["rel_diff"], "+.1f", src) for k, row in comp.items()}


LIMIT_RUNS = (("q2_0.6", ["--q2-limit", "0.6"]), ("free", []), ("q2_0.6_rate_12", ["--q2-limit", "0.6", "--q2d-limit", "12"]))


def measure_limit() -> dict:
    """docs/physical-limit.md's table: the physical limit by trajectory optimisation and its
    replay (about 1 min per run)."""
    import subprocess

    out = {}
    for tag, extra in LIMIT_RUNS:
        cmd = [sys.executable, "-m", "atlas_balance", "limit", "--json", "--quiet", *extra]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
        if r.returncode != 0:
            raise SystemExit(f"numbers: {' '.join(cmd)} failed: {r.stderr.strip()}")
        d = json.loads(r.stdout)
        src = ("atlas-balance limit " + " ".join(extra)).strip()
        out[f"limit.{tag}.max_lean_positive"] = _entry(d["max_lean_positive"], ".5f", src)
        out[f"limit.{tag}.max_lean_negative"] = _entry(d["max_lean_negative"], ".5f", src)
        for side in ("positive", "negative"):
            out[f"limit.{tag}.replay_error.{side}"] = _entry(d["replay"][side]["final_error"], ".0e", src)
            out[f"limit.{tag}.iterations.{side}"] = _entry(d["solver"][side]["iterations"], "d", src)
            out[f"limit.{tag}.max_tau.{side}"] = _entry(d["solver"][side]["max_abs_tau2"], ".0f", src)
    return out


V5_LIMITS = {"q2_max": 0.523599, "tau_max": 300.0, "q2d_max": 12.0}  # the URDF's back_bkx limits
EX_LIMITS = {"q2_max": 0.6, "tau_max": 2000.0, "q2d_max": 100.0}  # |q2| <= 0.6, the optimiser's caps


def measure_limit_aware() -> dict:
    """docs/limit-aware.md: the limit-aware controller against the physical limit on the note's
    example (|q2| <= 0.6 rad, caps 2000 N m and 100 rad/s for both) and on the Atlas v5 acrobot
    (its URDF waist limits), sliding-pd beside it, small-lean behaviour and the margin
    trade-off (about 3 min, the two limit optimisations most of it)."""
    import atlas_balance as ab
    from atlas_balance.analysis.compare import max_recoverable_lean
    from atlas_balance.analysis.limit import Limits, physical_limit
    from atlas_balance.analysis.margin import margin_tradeoff

    robots = [("ex", ab.AcrobotParams.seed_example(), EX_LIMITS)]
    if URDF.is_file():
        from atlas_balance.identification import identify, load_urdf

        robots.append(("v5", identify(load_urdf(URDF), "right", "zero").params, V5_LIMITS))
    else:
        print(f"numbers: {URDF} absent: Atlas v5 limit-aware numbers skipped", file=sys.stderr)
    out = {}
    for tag, p, lim in robots:
        src = f"analysis.compare.max_recoverable_lean against analysis.limit.physical_limit ({tag}, {lim})"
        phys = physical_limit(p, Limits(**lim))
        out[f"la.{tag}.physical"] = _entry(phys.max_lean_positive, ".5f", src)
        opts = ab.SimulationOptions(tau_max=lim["tau_max"], q2_limit=lim["q2_max"], q2d_limit=lim["q2d_max"])
        for name in ("limit-aware", "sliding-pd"):
            ctrl = ab.make_controller(name, p, limits=lim)
            for sign, side in ((1.0, "positive"), (-1.0, "negative")):
                v = max_recoverable_lean(p, ctrl, sign, opts, 8.0, n_bisect=16)
                out[f"la.{tag}.{name}.{side}"] = _entry(sign * v, ".5f", src)
                out[f"la.{tag}.{name}.{side}_fraction"] = _entry(100 * v / abs(getattr(phys, f"max_lean_{side}")),
                                                                  ".1f", src)
        small = 0.002 if tag == "ex" else 0.001
        out[f"la.{tag}.small.lean"] = _entry(1000 * small, "g", "the small lean of the comparison [mrad]")
        for name in ("limit-aware", "sliding-pd"):
            r = ab.simulate(p, ab.make_controller(name, p, limits=lim), (small, 0, 0, 0), 8.0, opts)
            src_s = f"simulate from q1 = {small} rad at rest ({tag})"
            out[f"la.{tag}.small.{name}.max_q2"] = _entry(r.max_abs_q2, ".3f", src_s)
            out[f"la.{tag}.small.{name}.max_tau"] = _entry(r.max_abs_tau2, ".3g", src_s)
            out[f"la.{tag}.small.{name}.settle"] = _entry(r.settle_time, ".2f", src_s)
        from atlas_balance.analysis.margin import perturbed_success

        sm = ab.make_controller("sliding-pd", p, limits=lim)
        rate, _ = perturbed_success(p, sm, out[f"la.{tag}.sliding-pd.positive"]["value"],
                                    out[f"la.{tag}.sliding-pd.negative"]["value"], opts)
        out[f"la.{tag}.margin.sliding-pd.success"] = _entry(100 * rate, ".0f", "analysis.margin.perturbed_success")
        trade = margin_tradeoff(p, lim)
        if tag == "ex":  # the figure of docs/limit-aware.md
            from atlas_balance.plotting.limit_aware_plots import plot_recovery

            lean = 0.95 * phys.max_lean_positive
            runs = {n: ab.simulate(p, ab.make_controller(n, p, limits=lim), (lean, 0, 0, 0), 4.0, opts)
                    for n in ("limit-aware", "sliding-pd")}
            plot_recovery(runs, lim, REPO / "docs" / "img" / "limit_aware_recovery.png",
                          f"note's example, lean {lean:.4f} rad at rest (95 % of the physical limit), "
                          f"|q2| <= {lim['q2_max']} rad")
        src_t = f"analysis.margin.margin_tradeoff ({tag})"
        for pt in trade.points:
            key = f"la.{tag}.margin.{pt.aim:g}"
            out[f"{key}.lean"] = _entry(pt.lean_positive, ".4f", src_t)
            out[f"{key}.fraction"] = _entry(100 * pt.lean_positive / phys.max_lean_positive, ".0f", src_t)
            out[f"{key}.success"] = _entry(100 * pt.success, ".0f", src_t)
    return out


SLOW = (measure_identify_3d, measure_compare, measure_atlas, measure_limit, measure_limit_aware)


# ------------------------------------------------------------------ text


def marked(text: str) -> dict:
    """KEY -> the text between its markers."""
    return {m.group(1): m.group(2) for m in MARK.finditer(text)}


def rewrite(text: str, numbers: dict) -> str:
    def sub(m):
        key = m.group(1)
        if key not in numbers:
            return m.group(0)
        return f"<!--n:{key}-->{numbers[key]['text']}<!--/n-->"

    return MARK.sub(sub, text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--all", action="store_true", help="also the slow numbers (compare, Atlas 3D)")
    ap.add_argument("--write", action="store_true", help="write docs/numbers.json and the marked text")
    ap.add_argument("--only", metavar="NAME,...", help="only these measure functions (e.g. measure_limit_aware)")
    args = ap.parse_args(argv)
    old = json.loads(NUMBERS.read_text()) if NUMBERS.is_file() else {}
    new = dict(old)
    t0 = time.perf_counter()
    chosen = FAST + (SLOW if args.all else ())
    if args.only:
        wanted = set(args.only.split(","))
        unknown = wanted - {f.__name__ for f in FAST + SLOW}
        if unknown:
            ap.error(f"--only: no measure function {', '.join(sorted(unknown))}")
        chosen = tuple(f for f in FAST + SLOW if f.__name__ in wanted)
    for f in chosen:
        t = time.perf_counter()
        new.update(f())
        print(f"numbers: {f.__name__} {time.perf_counter() - t:.1f} s", file=sys.stderr)
    changed = [k for k in new if old.get(k, {}).get("text") != new[k]["text"]]
    for k in changed:
        print(f"  {k}: {old.get(k, {}).get('text', '(new)')} -> {new[k]['text']}")
    missing = set()
    for path in TEXTS:
        for key in marked(path.read_text()):
            if key not in new:
                missing.add(f"{path.name}: {key}")
    for m in sorted(missing):
        print(f"  marked but not measured: {m}")
    if args.write:
        NUMBERS.write_text(json.dumps(dict(sorted(new.items())), indent=1) + "\n")
        for path in TEXTS:
            text = path.read_text()
            updated = rewrite(text, new)
            if updated != text:
                path.write_text(updated)
                print(f"numbers: rewrote {path.relative_to(REPO)}", file=sys.stderr)
    print(f"numbers: {len(new)} numbers, {len(changed)} changed, in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
