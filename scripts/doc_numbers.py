"""The numbers quoted in README.md and docs/*.md, measured by running the package.

Every quoted number sits between markers, ``<!--n:KEY-->VALUE<!--/n-->`` (invisible when the
Markdown is rendered), and its measured value is kept in ``docs/numbers.json`` with the command
or function that measured it. This script measures them again and, with ``--write``, rewrites
``docs/numbers.json`` and every marked value in the text; ``tests/test_numbers.py`` recomputes
the fast ones and checks that the text says what the JSON holds, so the text cannot drift.

    python scripts/doc_numbers.py            # measure the fast numbers (about 30 s warm), show changes
    python scripts/doc_numbers.py --all      # also the slow ones (about 40 min in all), needs ../shared/atlas
    python scripts/doc_numbers.py --all --write
    python scripts/doc_numbers.py --only measure_tune,measure_robustness --write   # just these
    python scripts/doc_numbers.py --only measure_limit,measure_compare --write   # just those

Each measure function, with its cost on the 2-core shared machine (CPU time of a warm run; the
first run also compiles the numba kernels, about a minute):

    fast (FAST, re-checked by tests/test_numbers.py)
      measure_note          README: demo, library example, reproduce, b4 = 0        ~8 s
      measure_capture       docs/capture-bound.md table                              ~1 s
      measure_gains         docs/gains.md (112-run gain grid, lambda scan, switching, LQR)  ~3 s
      measure_gains_atlas   docs/gains.md, Atlas acrobot under both gain rules       ~3 s
      measure_roa           docs/roa.md, 2 x 81 x 81 ROA grid                        ~10 s
      measure_identify      README, docs/atlas.md identification tables (numpy)     ~1 s
      measure_atlas_model   docs/atlas.md, compiled MuJoCo model and Atlas gains     ~2 s
      measure_estimation    docs/estimation.md: observability, the filter on the acrobot  ~3 s
      measure_estimation_3d docs/estimation.md: the 3D study's record (docs/estimation3d.json)
    slow (SLOW, only with --all)
      measure_identify_3d   identify --measure, three settings (docs/atlas.md)       ~1 min
      measure_compare       README's compare tables                                 ~10 min each
      measure_atlas         docs/atlas.md 3D recovery limits (bisection)             ~10 min
      measure_limit         docs/physical-limit.md (casadi/IPOPT, three runs)        ~8 min
      measure_tune          docs/tuning.md (three tune runs)                         ~2 min
      measure_robustness    docs/robustness.md (four robustness runs)                ~2.5 min
      measure_bench_batch   docs/roa.md throughput and memory benchmarks             ~5-17 min (load)
      measure_atlas_3d_extras  docs/atlas.md prose: 3D runs, left foot, bench_atlas  ~1 min
      measure_estimation_tuning   docs/estimation.md: filter variants on the 3D Atlas ~1 min
      measure_estimation_acrobot  docs/estimation.md: robustness behind the filter, its cost  ~3 min
      measure_resting       docs/estimation.md: the least waist motion at rest behind IMU noise  ~1 min
    derived (derive(), every run): ratios of the Atlas recovery limits

Numbers whose measurement needs data from ../shared/ (or MuJoCo) are skipped, with a word, when
it is absent. Benchmark timings depend on the machine and its load: the text says so.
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
TEXTS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md")), REPO / "benchmarks" / "README.md"]
MARK = re.compile(r"<!--n:([\w.\-+]+)-->(.*?)<!--/n-->")
SHARED = Path(os.environ.get("ATLAS_BALANCE_SHARED", REPO.parent / "shared"))
URDF = SHARED / "atlas" / "atlas_v5.urdf"


def fmt(value, spec: str) -> str:
    """The text of a number: ``spec`` is a format spec; "-0.0000" never appears."""
    if value is None:
        return "–"
    if isinstance(value, str):
        return value
    unicode_minus = spec.endswith("u")  # "…u": the minus sign as U+2212, as in prose
    text = format(value, spec[:-1] if unicode_minus else spec)
    if re.fullmatch(r"-0\.?0*(e[+-]?0+)?%?", text):
        text = text[1:]
    return text.replace("-", "−") if unicode_minus else text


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
    torque, pd = ex.sliding_mode_runs(p, options=ab.SimulationOptions())  # as atlas-balance demo runs it
    src = "atlas_balance.analysis.experiments.sliding_mode_runs (atlas-balance demo)"
    out["demo.max_q2"] = _entry(float(pd.max_abs_q2), ".2f", src)
    out["demo.reach_time"] = _entry(float(pd.reach_time), ".2f", src)
    out["demo.upright_1mrad_time"] = _entry(ex.upright_1mrad_time(pd), ".1f",
                                            "atlas_balance.analysis.experiments.upright_1mrad_time (atlas-balance demo)")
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


def measure_capture() -> dict:
    """docs/capture-bound.md's table: the constants of the linear capture bound for the fitted
    and the tangent gravity models (closed form, < 1 s)."""
    import atlas_balance as ab
    from atlas_balance.analysis.capture import capture_constants, capture_lean_bound
    from atlas_balance.model.gravity import linearized_gravity_model

    p = ab.AcrobotParams.seed_example()
    out = {}
    for label, g in (("fitted", None), ("tangent", linearized_gravity_model(p))):
        k = capture_constants(p, g)
        src = f"analysis.capture.capture_constants ({label} gravity model)"
        spec = ".3f" if label == "fitted" else ".2f"
        out[f"capture.{label}.Kg1"] = _entry(k.Kg1, spec, src)
        out[f"capture.{label}.Kg2"] = _entry(k.Kg2, ".3f", src)
        out[f"capture.{label}.omega"] = _entry(k.omega, ".3f", src)
        out[f"capture.{label}.b4"] = _entry(k.b4, ".3fu", src)
        out[f"capture.{label}.per_rad"] = _entry(capture_lean_bound(p, 1.0, g), ".4f", src)
    return out


# the grid of the default-gain search of docs/gains.md (sliding-mode torque law, from the note's
# start at rest, no limits, 6 s): every combination is one run
GAIN_GRID = {"lam": (0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0), "uhat": (1.0, 10.0, 100.0, 1000.0),
             "sigma_lin": (0.1, 1.0, 10.0, 100.0)}


def measure_gains() -> dict:
    """docs/gains.md: the default-gain search, the sliding-mode runs' peaks, the servo's
    bandwidth and damping, the smallest lambda that recovers the note's start, the switching
    strategy's tracking bandwidth and LQR from 0.05 rad (about 10 s warm)."""
    import itertools
    import warnings

    import numpy as np

    import atlas_balance as ab
    from atlas_balance.analysis import experiments as ex
    from atlas_balance.controllers.sliding_mode import GainScaleWarning, SlidingModeGains, SlidingModeTorque
    from atlas_balance.controllers.switching import SwitchingGains

    p = ab.AcrobotParams.seed_example()
    out = {}
    x0 = ex.figure_start(p)
    grid = list(itertools.product(*GAIN_GRID.values()))
    n_ok = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GainScaleWarning)  # the grid's corners are far from the defaults on purpose
        for lam, uhat, sig in grid:
            r = ab.simulate(p, SlidingModeTorque(p, SlidingModeGains(lam=lam, uhat=uhat, sigma_lin=sig)), x0, 6.0)
            n_ok += r.status == "balanced"
    src = "scripts/doc_numbers.py GAIN_GRID: sliding-torque from (0.05, 0) at rest, 6 s, no limits"
    out["gains.grid.total"] = _entry(len(grid), "d", src)
    out["gains.grid.balanced"] = _entry(n_ok, "d", src)
    # the smallest lambda (steps of 0.25, other gains default) from which every larger one recovers
    lams = np.arange(0.25, 4.01, 0.25)
    ok = [ab.simulate(p, SlidingModeTorque(p, SlidingModeGains(lam=float(l))), x0, 6.0).status == "balanced"
          for l in lams]
    bad = [l for l, k in zip(lams, ok) if not k]
    out["gains.lam_min"] = _entry(float(lams[-1] if not ok[-1] else (max(bad) + 0.25 if bad else lams[0])), ".3g",
                                  "sliding-torque from the note's start, lambda in steps of 0.25 (6 s)")
    torque, pd = ex.sliding_mode_runs(p)
    src = "atlas_balance.analysis.experiments.sliding_mode_runs (atlas-balance demo)"
    out["gains.peak_tau.torque"] = _entry(float(torque.max_abs_tau2), ".0f", src)
    out["gains.peak_tau.pd"] = _entry(float(pd.max_abs_tau2), ".0f", src)
    diff = ex.max_trajectory_difference(torque, pd)
    out["gains.pd_vs_torque.q1_mrad"] = _entry(1e3 * diff["max_abs_dq1"], ".1f", src)
    out["gains.pd_vs_torque.q2_mrad"] = _entry(1e3 * diff["max_abs_dq2"], ".1f", src)
    g = ab.make_controller("sliding-pd", p).gains
    out["gains.servo.omega"] = _entry(math.sqrt(g.kp / p.b), ".0f", "sqrt(kp / b), default sliding-pd gains")
    out["gains.servo.omega_1"] = _entry(math.sqrt(g.kp / p.b), ".1f", "sqrt(kp / b), default sliding-pd gains")
    out["gains.servo.zeta"] = _entry(g.kv / (2 * math.sqrt(g.kp * p.b)), ".2f", "kv / (2 sqrt(kp b))")
    # switching: tracking bandwidth 25 rad/s against the default 60 rad/s
    slow = ex.switching_run(p, SwitchingGains(wn=25.0))
    out["gains.switching.wn25"] = _entry(slow.status, "s", "experiments.switching_run, wn = 25 rad/s")
    runs = [ex.switching_run(p, x0=(s * 0.05, 0.0, 0.0, 0.0)) for s in (1.0, -1.0)]
    out["gains.switching.pm005"] = _entry(" and ".join(sorted({r.status for r in runs})), "s",
                                          "experiments.switching_run from +-0.05 rad")
    out["gains.switching.peak_kNm"] = _entry(max(float(r.max_abs_tau2) for r in runs) / 1e3, ".1f",
                                             "experiments.switching_run from +-0.05 rad, no torque limit")
    lqr = ab.simulate(p, ab.make_controller("lqr", p), x0, 6.0)
    out["gains.lqr.status"] = _entry(lqr.status, "s", "lqr from (0.05, 0) at rest, 6 s")
    return out


def measure_roa() -> dict:
    """docs/roa.md: the ROA of sliding-pd on the standard slice, 3 s runs (the command's default),
    with no limits and with --q2-limit 0.6 (about 10 s warm)."""
    import numpy as np

    import atlas_balance as ab
    from atlas_balance.analysis.capture import capture_margin
    from atlas_balance.analysis.roa import parse_grid, roa_grid

    p = ab.AcrobotParams.seed_example()
    out = {}
    axes = parse_grid("q1=-0.1:0.1:81,q1d=-0.5:0.5:81")
    for tag, q2 in (("free", math.inf), ("q2_0.6", 0.6)):
        r = roa_grid(p, ab.make_controller("sliding-pd", p), axes, 3.0, ab.SimulationOptions(q2_limit=q2))
        s = r.summary()
        src = f"atlas-balance roa --grid q1=-0.1:0.1:81,q1d=-0.5:0.5:81 {'--q2-limit 0.6' if q2 < 1 else ''}".strip()
        out[f"roa.{tag}.success"] = _entry(100 * s["success_fraction"], ".1f", src)
        out[f"roa.{tag}.area"] = _entry(s["area"], ".4f", src)
        failures = sorted(k for k, v in s["counts"].items() if k != "balanced" and v)
        out[f"roa.{tag}.failures"] = _entry(", ".join(f"`{k}`" for k in failures), "s", src)
        if q2 < 1:  # recovered states outside the linear capture band for 0.6 rad
            Q1, Q1D = np.meshgrid(r.values[0], r.values[1], indexing="ij")  # axes q1, q1d
            x = np.stack([Q1, np.zeros_like(Q1), Q1D, np.zeros_like(Q1)], axis=-1)
            outside = np.asarray(r.success) & (capture_margin(p, x, q2) < 0)
            out[f"roa.{tag}.outside_capture"] = _entry(int(outside.sum()), "d", src)
    return out


def measure_identify() -> dict:
    """`identify` on Atlas v5 (right foot): the README's numbers (defaults, swing-leg lift
    0.5 rad), docs/atlas.md's table for both postures with the swing leg lifted (the default)
    and not (``--lift 0``), the neglected terms and the left foot's offset (pure numpy, ~1 s)."""
    if not URDF.is_file():
        print(f"numbers: {URDF} absent: identification numbers skipped", file=sys.stderr)
        return {}
    from atlas_balance.identification import identify, load_urdf

    robot = load_urdf(URDF)
    out = {}
    table = (("L1", ".4f"), ("m1", ".3f"), ("Lc1", ".4f"), ("Ic1", ".3f"), ("m2", ".3f"), ("Lc2", ".4f"), ("Ic2", ".3f"))
    for posture in ("zero", "arms-down"):
        for lift in (0.5, 0.0):
            ident = identify(robot, "right", posture, lift=lift)
            p = ident.params
            src = f"atlas-balance identify --urdf atlas_v5.urdf --posture {posture} --lift {lift:g}"
            if lift == 0.5:  # the defaults (README)
                for k, spec in (("L1", ".3f"), ("m1", ".2f"), ("Lc1", ".3f"), ("Ic1", ".2f"), ("m2", ".2f"),
                                ("Lc2", ".3f"), ("Ic2", ".2f")):
                    out[f"identify.{posture}.{k}"] = _entry(getattr(p, k), spec, src)
                out[f"identify.{posture}.M12_M11"] = _entry(ident.M12_M11, ".3f", src)
                out[f"identify.{posture}.Kg1"] = _entry(ident.Kg1, ".0f", src)
                out[f"identify.{posture}.Kg2"] = _entry(ident.Kg2, ".0f", src)
                out[f"identify.{posture}.offset"] = _entry(ident.posture_offset, ".3f", src)
                out[f"identify.{posture}.com_exit"] = _entry(ident.com_exit_lean[1], ".3f", src)
                out[f"identify.{posture}.b4"] = _entry(ident.Kg2 - ident.Kg1 * ident.M12_M11, ".0f",
                                                       src + " (b4 = Kg2 - Kg1 M12/M11)")
            t = f"identify.table.{posture}.lift{lift:g}"
            for k, spec in table:
                out[f"{t}.{k}"] = _entry(getattr(p, k), spec, src)
            out[f"{t}.total_mass"] = _entry(ident.total_mass, ".3f", src)
            out[f"{t}.M12_M11"] = _entry(ident.M12_M11, ".4f", src)
            out[f"{t}.M12_M11_exact"] = _entry(ident.M12_M11_exact, ".4f", src)
            out[f"{t}.Kg1"] = _entry(ident.Kg1, ".1f", src)
            out[f"{t}.Kg2"] = _entry(ident.Kg2, ".1f", src)
            out[f"{t}.Kg1_exact"] = _entry(ident.Kg1_exact, ".1f", src)
            out[f"{t}.Kg2_exact"] = _entry(ident.Kg2_exact, ".1f", src)
            out[f"{t}.offset"] = _entry(ident.posture_offset, ".4f", src)
            out[f"{t}.com_offset"] = _entry(ident.com_offset_at_posture, ".4f", src)
            out[f"{t}.com_exit"] = _entry(ident.com_exit_lean[1], ".4f", src)
            out[f"{t}.slope"] = _entry(ident.Kg1_exact / ident.Kg2_exact, ".1f", src + " (multibody Kg1/Kg2)")
            if (posture, lift) == ("zero", 0.5):
                neg = ident.neglected
                out["identify.neglected.roll_axes"] = _entry(neg["roll_axes_angle"], ".3g", src)
                out["identify.neglected.link1_com"] = _entry(neg["link1_com_off_link1_line"], "+.3f", src)
                out["identify.neglected.link2_com"] = _entry(neg["link2_com_off_link1_line"], "+.3f", src)
                lim = ident.waist_limits
                out["identify.waist_limits"] = _entry(
                    f"±{lim['upper']:g} rad, {lim['effort']:g} N m, {lim['velocity']:g} rad/s", "s", src)
                out["identify.com_offset"] = _entry(ident.com_offset_at_posture, ".3f", src)
                out["identify.left.offset"] = _entry(identify(robot, "left", posture, lift=lift).posture_offset,
                                                     "+.4f", src.replace("identify", "identify --stance left"))
    z, a = "identify.table.zero.lift0", "identify.table.arms-down.lift0"
    src = "atlas-balance identify --lift 0, zero vs arms-down"
    for k in ("Ic2", "Lc2"):
        out[f"identify.arms_down_drop.{k}"] = _entry(100 * (1 - out[f"{a}.{k}"]["value"] / out[f"{z}.{k}"]["value"]),
                                                   ".0f", src)
    return out


def measure_gains_atlas() -> dict:
    """docs/gains.md, "Other robots": sliding-pd on the Atlas v5 acrobot (`identify` defaults,
    zero posture, right foot) with its URDF waist limits, under the Atlas and the acrobot
    default-gain rules (max_recoverable_lean of analysis.compare; about 5 s)."""
    if not URDF.is_file():
        print(f"numbers: {URDF} absent: Atlas gain numbers skipped", file=sys.stderr)
        return {}
    import warnings

    import atlas_balance as ab
    from atlas_balance.analysis.compare import max_recoverable_lean
    from atlas_balance.atlas.sim import robot_terms
    from atlas_balance.controllers import sliding_mode
    from atlas_balance.identification import identify, load_urdf
    from atlas_balance.model.limits import joint_limits

    ident = identify(load_urdf(URDF))
    p = ident.params
    opts = ab.SimulationOptions().with_limits(joint_limits(robot_terms(ident)))
    src = "analysis.compare.max_recoverable_lean, Atlas v5 acrobot (identify defaults) with its URDF waist limits"
    out = {"gains.atlas.robot": _entry(p.robot, "s", "identify: params.robot")}
    rules = {"atlas": sliding_mode.atlas_defaults(p), "acrobot": sliding_mode.model_defaults(p)}
    mant, exp = f"{rules['acrobot']['kp']:.1e}".split("e")
    out["gains.atlas.acrobot_rule_kp"] = _entry(f"{mant}e{int(exp)}", "s", "sliding_mode.model_defaults: kp [N m/rad]")
    for rule, gains in rules.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", sliding_mode.GainScaleWarning)  # the acrobot rule is far from this robot's defaults: that is the point
            ctrl = ab.make_controller("sliding-pd", p, **gains)
        leans = [max_recoverable_lean(p, ctrl, s, opts) for s in (1.0, -1.0)]
        out[f"gains.atlas.{rule}_rule_lean"] = _entry(min(leans), ".4f", src)
    return out


def measure_atlas_model() -> dict:
    """docs/atlas.md: the compiled MuJoCo model of Atlas v5 (zero posture, right foot, swing leg
    lifted) and the Atlas gain rule on its identification (needs MuJoCo; about 5 s)."""
    if not URDF.is_file():
        print(f"numbers: {URDF} absent: Atlas model numbers skipped", file=sys.stderr)
        return {}
    try:
        import mujoco  # noqa: F401
    except ImportError:
        print("numbers: mujoco absent: Atlas model numbers skipped", file=sys.stderr)
        return {}
    import numpy as np

    import atlas_balance as ab
    from atlas_balance.atlas.sim import AtlasBalance
    from atlas_balance.controllers.sliding_mode import effective_waist_inertia
    from atlas_balance.identification import load_urdf
    from atlas_balance.model.gravity import fit_gravity_model

    robot = load_urdf(URDF)
    atl = AtlasBalance(robot=robot)
    p = atl.params
    src = "atlas_balance.atlas.sim.AtlasBalance (zero posture, right foot, swing leg lifted 0.5 rad)"
    out = {"atlas.model.mass": _entry(float(np.sum(atl.am.model.body_mass)), ".3f", src),
           "atlas.model.waist_gravity": _entry(abs(atl.waist_gravity), ".1f", src)}
    ex = ab.AcrobotParams.seed_example()
    for tag, q in (("atlas", p), ("example", ex)):
        m11 = q.a + q.b + 2 * q.c
        out[f"atlas.gains.fall_time.{tag}"] = _entry(math.sqrt(m11 / fit_gravity_model(q).model.Kg1), ".2f",
                                                     "sqrt(M11 / Kg1)")
    out["atlas.gains.example_sigma_per_M11"] = _entry(10.0 / (ex.a + ex.b + 2 * ex.c), ".2f", "10 / M11, note's example")
    out["atlas.gains.b_eff"] = _entry(effective_waist_inertia(p), ".1f", src)
    g = atl.controller("sliding-pd")[0].gains
    out["atlas.gains.kp"] = _entry(f"{g.kp:.3g}".replace("e+0", "e"), "s", src)
    out["atlas.gains.kv"] = _entry(g.kv, ".0f", src)
    lqr = atl.controller("lqr")[0]
    K = lqr.gains.K
    out["atlas.gains.lqr_K"] = _entry("(" + ", ".join(f"{k:.2g}".replace("e+0", "e") for k in K) + ")", "s", src)
    bryson = ab.make_controller("lqr", p, R=1 / atl.am.waist_effort**2).gains.K
    out["atlas.gains.bryson_ratio"] = _entry(float(np.linalg.norm(bryson) / np.linalg.norm(K)), ".1f",
                                             "|K| with R = 1/effort^2 over |K| with R = 0.1")
    return out


def measure_atlas_3d_extras() -> dict:
    """docs/atlas.md, prose of the recovery section: the waist swing of LQR at 0.005 rad in 3D and
    on the acrobot, the left foot, and bench_atlas.py (about 2 min)."""
    if not URDF.is_file():
        print(f"numbers: {URDF} absent: Atlas 3D numbers skipped", file=sys.stderr)
        return {}
    from atlas_balance.atlas.sim import AtlasBalance, acrobot_prediction
    from atlas_balance.identification import load_urdf

    robot = load_urdf(URDF)
    out = {}
    atl = AtlasBalance(robot=robot)
    r = atl.run("lqr", lean=0.005, duration=6.0)
    pred = acrobot_prediction(atl, "lqr", lean=0.005, duration=6.0)
    src = "atlas-balance atlas --urdf atlas_v5.urdf --controller lqr --lean 0.005 --duration 6"
    out["atlas.lqr_0.005.q2_3d"] = _entry(float(abs(r.q[:, 1]).max()), ".3f", src)
    out["atlas.lqr_0.005.q2_acrobot"] = _entry(pred["max_abs_q2"], ".3f", src + " (acrobot_prediction)")
    left = AtlasBalance(robot=robot, stance="left")
    out["atlas.left.offset"] = _entry(left.theta0, "+.4f", "AtlasBalance(stance='left').theta0")
    for name, kw, tag in (("lqr", {"lean": 0.005}, "lqr_lean"), ("sliding-pd", {"push": -5.0}, "pd_push")):
        st3 = left.run(name, duration=6.0, **kw).status
        sta = acrobot_prediction(left, name, duration=6.0, **kw)["status"]
        src = f"atlas-balance atlas --stance left --controller {name} --{next(iter(kw))} {next(iter(kw.values()))}"
        out[f"atlas.left.{tag}"] = _entry(f"`{st3}` in 3D, `{sta}` on the acrobot", "s", src)
    d = _bench("bench_atlas.py", json_flag=False)
    src = "python benchmarks/bench_atlas.py"
    out["bench.atlas.rtf_cpu"] = _entry(d["real_time_factor_cpu"], ".1f", src)
    out["bench.atlas.rtf_wall"] = _entry(d["real_time_factor_wall"], ".1f", src)
    out["bench.atlas.mj_step_us"] = _entry(d["mj_step_cpu_us"], ".0f", src)
    out["bench.atlas.load"] = _entry(os.getloadavg()[0], ".1f", src + " (1-min load average right after it)")
    return out


LIMIT3D_RECORDS = (REPO / "docs" / "limit3d.json", REPO / "docs" / "limit3d_refine.json")


def measure_limit3d() -> dict:
    """The 3D physical limit (docs/limit-aware.md): read from the records the search writes
    (``scripts/limit3d.py --out docs/limit3d.json``, then ``--refine-from docs/limit3d.json
    --out docs/limit3d_refine.json``; about 30 CPU-min on one core, so the numbers come from the
    records rather than a rerun here): per side limit-aware's own 3D limit, the estimate (the
    larger of the bisection's and the refinement's), the fraction and the ratio to the acrobot."""
    import json

    bis, ref = (json.loads(p.read_text()) for p in LIMIT3D_RECORDS)
    src = "scripts/limit3d.py (records docs/limit3d.json, docs/limit3d_refine.json)"
    out = {}
    for side in ("left", "right"):
        b = bis["sides"][side]
        own = b["lower_bound"]
        est = max(b["estimate"], ref["sides"].get(side, {}).get("estimate", 0.0))
        out[f"l3d.{side}.limit_aware"] = _entry(own, ".5f", src)
        out[f"l3d.{side}.estimate"] = _entry(est, ".5f", src)
        out[f"l3d.{side}.fraction"] = _entry(100.0 * own / est, ".1f", src + " (%)")
        out[f"l3d.{side}.of_acrobot"] = _entry(100.0 * est / bis["ceiling"], ".1f", src + " (%)")
        out[f"l3d.{side}.evaluations"] = _entry(b["evaluations"], "d", src)
    out["l3d.resolution"] = _entry(1e3 * bis["sides"]["left"]["resolution"], ".2f", src + " (mrad)")
    out["l3d.ceiling"] = _entry(bis["ceiling"], ".5f", src)
    return out


def measure_estimation() -> dict:
    """docs/estimation.md (fast): the observability ranks of the linearised acrobot (seed
    example and, with the URDF, Atlas v5), and what the filter does on the acrobot: a lean bias
    learned at rest, the estimate's error against the sensor's on the note's recovery, its 3-sigma
    coverage, extended against linearised (~3 s)."""
    import dataclasses

    import numpy as np

    import atlas_balance as ab
    from atlas_balance.estimation import ROBOT, KalmanSettings, StateEstimator, observability_table

    out = {}
    src = "atlas_balance.estimation.observability_table"
    robots = [("seed", ab.AcrobotParams.seed_example())]
    if URDF.is_file():
        from atlas_balance.identification import identify, load_urdf

        robots.append(("atlas", identify(load_urdf(URDF)).params))
    for tag, p in robots:
        for r in observability_table(p):
            out[f"est.obs.{tag}.{r.label}.rank"] = _entry(f"{r.rank} / {r.n_states}", "s", src)
            out[f"est.obs.{tag}.{r.label}.sv"] = _entry(r.singular_values[-1], ".2g", src + " (smallest relative)")
    p = ab.AcrobotParams.seed_example()

    def filtered(settings, z, lean, rate):
        f = StateEstimator(p, settings, lean, rate, 0.0, 0.0)
        rows = [f.reset(z[0, :2], z[0, 2:], 1e-3)] + [f.update(zz[:2], zz[2:]) for zz in z[1:]]
        return rows

    # a 3 mrad lean bias at rest, 1 mrad / 10 mrad/s of noise: the offset after 1 s and 5 s
    rng = np.random.default_rng(1)
    n = 5001
    z = np.zeros((n, 4))
    z[:, 0] = 3e-3 + 1e-3 * rng.standard_normal(n)
    z[:, 2] = 1e-2 * rng.standard_normal(n)
    rows = filtered(ROBOT, z, 1e-3, 1e-2)
    src = "atlas_balance.estimation.StateEstimator (ROBOT) at rest, IMU bias 3 mrad, noise 1 mrad / 10 mrad/s"
    for t in (1, 5):
        out[f"est.bias.offset_{t}s"] = _entry(1e3 * rows[t * 1000].offset, ".2f", src + " (mrad)")
        out[f"est.bias.sd_{t}s"] = _entry(1e3 * rows[t * 1000].sd[2], ".2f", src + " (mrad)")
    # the note's recovery read with noise: the estimate's error during the stroke, three filters
    run = ab.simulate(p, ab.make_controller("sliding-pd", p), x0=(0.05, 0, 0, 0), duration=3.0)
    stroke = np.abs(run.q[:, 1]) > 0.1
    src = "the note's recovery (sliding-pd from 0.05 rad) read with white noise; lean error while |q2| > 0.1 rad"
    for noise in (1, 2):
        rng = np.random.default_rng(1)
        m = len(run.t)
        z = np.column_stack([run.q[:, 0] + noise * 1e-3 * rng.standard_normal(m), run.q[:, 1] + noise * 1e-3 * rng.standard_normal(m),
                             run.qd[:, 0] + noise * 1e-2 * rng.standard_normal(m), run.qd[:, 1] + noise * 1e-2 * rng.standard_normal(m)])
        for tag, settings in (("extended", ROBOT), ("linearised", dataclasses.replace(ROBOT, linearised=True)),
                              ("acrobot", KalmanSettings())):
            rows = filtered(settings, z, noise * 1e-3, noise * 1e-2)
            err = np.array([r.q[0] for r in rows]) - run.q[:, 0]
            out[f"est.choice.{noise}.{tag}"] = _entry(1e3 * float(np.sqrt(np.mean(err[stroke] ** 2))), ".2f",
                                                      src + f", {noise} mrad / {10 * noise} mrad/s (mrad rms)")
    # 3-sigma coverage over 20 s behind the filter
    c = ab.make_controller("sliding-pd", p)
    r = ab.simulate(p, c, x0=(0.02, 0, 0, 0), duration=20.0, estimator="kf", angle_noise=1e-3, rate_noise=1e-2, seed=4)
    e = r.estimate
    src = "simulate sliding-pd from 0.02 rad, 20 s, estimator kf, noise 1 mrad / 10 mrad/s"
    out["est.cover.q1"] = _entry(100 * float(np.mean(np.abs(e["q1_hat"] - r.q[:, 0]) <= 3 * e["q1_sd"])), ".1f", src + " (%)")
    out["est.cover.q1_dot"] = _entry(100 * float(np.mean(np.abs(e["q1_dot_hat"] - r.qd[:, 0]) <= 3 * e["q1_dot_sd"])), ".1f",
                                     src + " (%)")
    out["est.cover.rms"] = _entry(1e3 * float(np.sqrt(np.mean((e["q1_hat"] - r.q[:, 0]) ** 2))), ".2f", src + " (mrad)")
    return out


ESTIMATION_STUDY = REPO / "docs" / "estimation3d.json"


def measure_estimation_3d() -> dict:
    """docs/estimation.md, the whole robot: read from the record scripts/estimation_study.py writes
    (docs/estimation3d.json; ~10 CPU-min, so the numbers come from the record): per case and
    variant the caught lean toward each side [mrad], the caught runs at rest, the targets' verdicts,
    where the bias cases rest."""
    if not ESTIMATION_STUDY.is_file():
        print(f"numbers: {ESTIMATION_STUDY} absent: the 3D estimation study skipped", file=sys.stderr)
        return {}
    d = json.loads(ESTIMATION_STUDY.read_text())
    src = "scripts/estimation_study.py (record docs/estimation3d.json)"
    out = {}
    for row in d["cases"]:
        for variant, v in row["variants"].items():
            tag = f"est3d.{row['key']}.{variant}"
            runs = [r for side in ("left", "right") for r in v[side]["runs"] if r["upright"]]
            for side in ("left", "right"):
                out[f"{tag}.{side}"] = _entry(1e3 * v[side]["caught"], ".2f", src + " (mrad)")
            out[f"{tag}.rests"] = _entry(f"{sum(r['settled'] for r in runs)}/{len(runs)}", "s", src)
    words = {"balanced": "rests", "unsettled": "upright", "joint_limit": "waist stop", "fell": "fell",
             "foot_tipped": "foot tipped"}
    for t in d["targets"]:
        out[f"est3d.target.{t['case']}"] = _entry("met" if t["estimator"]["pass"] else "not met", "s", src)
        if t.get("bias"):
            for variant in ("today", "estimator"):
                for probe in t[variant]["numbers"]["probe"]:
                    cell = words.get(probe["status"], probe["status"])
                    cell += f" ({fmt(1e3 * probe['final_q1'], '.1fu')}, {fmt(1e3 * probe['final_q2'], '.0fu')})"
                    out[f"est3d.bias.{t['case']}.{variant}.{probe['side']}"] = _entry(cell, "s", src)
    out["est3d.resolution"] = _entry(1e3 * d["resolution"], ".3f", src + " (mrad)")
    out["est3d.wall_min"] = _entry(d["wall_s"] / 60.0, ".1f", src + " (min)")
    return out


FAST = (measure_note, measure_capture, measure_gains, measure_gains_atlas, measure_roa, measure_identify,
        measure_atlas_model, measure_limit3d, measure_estimation, measure_estimation_3d)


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
    """The two compare tables of the README, from the command itself (a few minutes each, with
    2 workers), and how long each took."""
    import subprocess

    out = {}
    for tag, extra in COMPARE_RUNS:
        cmd = [sys.executable, "-m", "atlas_balance", "compare", "--json", "--no-plot", "--quiet", "--workers", "2", *extra]
        import resource

        t = time.perf_counter()
        c = resource.getrusage(resource.RUSAGE_CHILDREN)
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
        wall = time.perf_counter() - t
        c2 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (c2.ru_utime + c2.ru_stime) - (c.ru_utime + c.ru_stime)
        if r.returncode != 0:
            raise SystemExit(f"numbers: {' '.join(cmd)} failed: {r.stderr.strip()}")
        out.update(compare_numbers(json.loads(r.stdout), tag, extra))
        out[f"compare.{tag}.wall_minutes"] = _entry(wall / 60, ".1f", " ".join(cmd[2:]) + " (wall, shared machine)")
        out[f"compare.{tag}.cpu_minutes"] = _entry(cpu / 60, ".1f", " ".join(cmd[2:]) + " (CPU, workers included)")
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


def measure_atlas_robustness() -> dict:
    """3D robustness (docs/limit-aware.md table): the largest lean toward each side that
    limit-aware and sliding-pd recover with the lean measured from the IMU under noise and bias,
    and with +-10 % upper-body mass and COM height (atlas_balance.atlas.robustness; ~5 min)."""
    if not URDF.is_file():
        print(f"numbers: {URDF} absent: 3D robustness skipped", file=sys.stderr)
        return {}
    from atlas_balance.atlas.robustness import atlas_robustness
    from atlas_balance.atlas.sim import AtlasBalance
    from atlas_balance.identification import load_urdf

    ab = AtlasBalance(robot=load_urdf(URDF))
    out = {}
    src = "atlas-balance atlas --urdf atlas_v5.urdf --controller C --robustness"
    for name in ("limit-aware", "sliding-pd"):
        r = atlas_robustness(ab, name)
        for row in r.cases:
            for side in ("left", "right"):
                out[f"atlas.rob.{name}.{row['key']}.{side}"] = _entry(row[side], ".4f", src)
        out["atlas.rob.resolution"] = _entry(r.resolution * 1e3, ".2g", src + " (mrad)")
    return out


IDENTIFY_3D_RUNS = (("zero", "zero", 0.5), ("zero.lift0", "zero", 0.0), ("arms-down.lift0", "arms-down", 0.0))


def measure_identify_3d() -> dict:
    """identify --measure: the static gravity grid and the fast waist moves in MuJoCo, for the
    default (zero posture, swing leg lifted 0.5 rad: the 3D runs) and with ``--lift 0`` in both
    postures (docs/atlas.md's table; about 1 min each)."""
    if not URDF.is_file():
        print(f"numbers: {URDF} absent: measured identification skipped", file=sys.stderr)
        return {}
    import numpy as np

    from atlas_balance.atlas.experiments import compare, fast_moves, static_gravity_grid
    from atlas_balance.atlas.sim import AtlasBalance
    from atlas_balance.identification import load_urdf

    robot = load_urdf(URDF)
    out = {}
    spread = {"g_diff": [], "g_band": [], "kg_rel": [], "eq_rel": [], "fast_rel": [], "swing_rate": []}
    for tag, posture, lift in IDENTIFY_3D_RUNS:
        atl = AtlasBalance(robot=robot, posture=posture, lift=lift)
        static, moves = static_gravity_grid(atl), fast_moves(atl)
        comp = compare(atl.ident, static, moves)
        src = f"atlas-balance identify --urdf atlas_v5.urdf --posture {posture} --lift {lift:g} --measure"
        if tag == "zero":  # the defaults (README)
            out.update({f"measure.{k}": _entry(100 * row["rel_diff"], "+.1f", src) for k, row in comp.items()})
        t = f"measure.table.{tag}"
        for k, spec in (("Kg1", ".0f"), ("Kg2", ".1f")):
            out[f"{t}.{k}.acrobot"] = _entry(comp[k]["computed"], spec, src)
            out[f"{t}.{k}.multibody"] = _entry(comp[f"{k}_multibody"]["computed"], spec, src)
            out[f"{t}.{k}.measured"] = _entry(comp[k]["measured"], spec, src)
            out[f"{t}.{k}.rel"] = _entry(100 * comp[k]["rel_diff"], "+.1f", src)
            out[f"{t}.{k}.rel_multibody"] = _entry(100 * comp[f"{k}_multibody"]["rel_diff"], "+.1f", src)
        for k, spec in (("equilibrium_slope", ".2f"), ("fast_move_slope", ".4f")):
            out[f"{t}.{k}.computed"] = _entry(comp[k]["computed"], spec, src)
            out[f"{t}.{k}.measured"] = _entry(comp[k]["measured"], spec, src)
            out[f"{t}.{k}.rel"] = _entry(100 * comp[k]["rel_diff"], "+.1f", src)
        out[f"{t}.fast_move_slope.multibody"] = _entry(comp["fast_move_slope_multibody"]["computed"], ".4f", src)
        out[f"{t}.n_poses"] = _entry(static["n_poses"], "d", src)
        spread["g_diff"].append(static["max_abs_diff_g"])
        spread["g_band"].append(float(np.max(np.abs(static["g_measured"]))))
        spread["kg_rel"] += [abs(comp[k]["rel_diff"]) for k in ("Kg1_multibody", "Kg2_multibody")]
        spread["eq_rel"].append(abs(comp["equilibrium_slope"]["rel_diff"]))
        spread["fast_rel"].append(-comp["fast_move_slope"]["rel_diff"])
        q2d = np.gradient(np.asarray(moves["q2"]), np.asarray(moves["t"]))
        spread["swing_rate"].append(float(np.max(np.abs(q2d))))
        if tag == "zero":
            out["measure.lifted.kg_rel_max"] = _entry(100 * max(spread["kg_rel"]), ".1f", src)
            eq = static["equilibrium_line"]
            out["measure.eq_line.slope_measured"] = _entry(eq["slope"], ".1f", src)
            out["measure.eq_line.offset"] = _entry(-eq["akx0"], ".3f", src + " (back_bkx = slope (akx - akx0))")
            out["measure.fast_move_slope_pos"] = _entry(-100 * comp["fast_move_slope"]["rel_diff"], ".0f", src)
            i = atl.ident
            b4 = i.Kg2 - i.Kg1 * i.M12_M11
            b4m = i.Kg2 - i.Kg1 * (-moves["slope"])
            out["measure.b4_change"] = _entry(100 * abs(b4m / b4 - 1), ".0f",
                                              src + " (b4 with the measured fast-move slope for M12/M11)")
    src = "atlas-balance identify --measure, the three settings of docs/atlas.md"
    out["measure.g_diff_range"] = _entry(f"{min(spread['g_diff']):.0f}–{max(spread['g_diff']):.0f}", "s", src)
    out["measure.g_band"] = _entry(max(spread["g_band"]), ".0f", src)
    out["measure.kg_rel_max"] = _entry(100 * max(spread["kg_rel"]), ".0f", src)
    out["measure.eq_rel_max"] = _entry(100 * max(spread["eq_rel"]), ".1f", src)
    out["measure.fast_rel_range"] = _entry(f"{100 * min(spread['fast_rel']):.1f}–{100 * max(spread['fast_rel']):.1f}", "s", src)
    out["measure.swing_rate"] = _entry(max(spread["swing_rate"]), ".1f", src + " (max |q2_dot| of the fast moves)")
    return out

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
        out[f"limit.{tag}.max_lean"] = _entry(min(d["max_lean_positive"], -d["max_lean_negative"]), ".4f", src)
        for side in ("positive", "negative"):
            out[f"limit.{tag}.replay_error.{side}"] = _entry(d["replay"][side]["final_error"], ".0e", src)
            out[f"limit.{tag}.iterations.{side}"] = _entry(d["solver"][side]["iterations"], "d", src)
            out[f"limit.{tag}.max_tau.{side}"] = _entry(d["solver"][side]["max_abs_tau2"], ".0f", src)
    return out


#: the limit studies of docs/limit-aware.md: the note's example with |q2| <= 0.6 rad (torque and
#: rate free: the optimiser's caps, for the controllers too), the Atlas v5 acrobot with the URDF's
#: back_bkx limits
LA_STUDIES = (("ex", {"q2_max": 0.6}), ("v5", {"q2_max": 0.523599, "tau_max": 300.0, "q2d_max": 12.0}))


def measure_limit_aware() -> dict:
    """docs/limit-aware.md: the limit-aware controller against the physical limit (LA_STUDIES,
    the controllers under the optimiser's bounds: analysis.compare.same_rules_options), sliding-pd
    beside it, small-lean behaviour, robustness next to sliding-pd, the margin trade-off and the
    page's figure (about 6 min on a loaded 2-core machine)."""
    import atlas_balance as ab
    from atlas_balance.analysis.compare import max_recoverable_lean
    from atlas_balance.analysis.limit import Limits, physical_limit
    from atlas_balance.analysis.margin import margin_tradeoff

    from atlas_balance.analysis.compare import same_rules_options
    from atlas_balance.analysis.limit import LimitSettings, effective_bounds

    robots = [("ex", ab.AcrobotParams.seed_example(), LA_STUDIES[0][1])]
    if URDF.is_file():
        from atlas_balance.identification import identify, load_urdf

        robots.append(("v5", identify(load_urdf(URDF), "right", "zero").params, LA_STUDIES[1][1]))
    else:
        print(f"numbers: {URDF} absent: Atlas v5 limit-aware numbers skipped", file=sys.stderr)
    out = {}
    for tag, p, given in robots:
        limits = Limits(**given)
        bounds = effective_bounds(limits, LimitSettings())
        lim = {"q2_max": bounds["q2_max"], "tau_max": bounds["tau_max"], "q2d_max": bounds["q2d_max"]}
        src = f"analysis.compare.max_recoverable_lean against analysis.limit.physical_limit ({tag}, {lim})"
        phys = physical_limit(p, limits)
        out[f"la.{tag}.physical"] = _entry(phys.max_lean_positive, ".5f", src)
        out[f"la.{tag}.tau_bound"] = _entry(lim["tau_max"], ".0f", src)
        opts = same_rules_options(limits, bounds)
        for name in ("limit-aware", "sliding-pd"):
            ctrl = ab.make_controller(name, p, limits=lim)
            for sign, side in ((1.0, "positive"), (-1.0, "negative")):
                v = max_recoverable_lean(p, ctrl, sign, opts, 8.0, resolution=5e-5)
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
        if tag == "ex":  # robustness next to sliding-pd under the same limits (docs/limit-aware.md)
            for name in ("limit-aware", "sliding-pd"):
                flags = ["--q2-limit", f"{lim['q2_max']:g}", "--tau-max", f"{lim['tau_max']:g}",
                         "--q2d-limit", f"{lim['q2d_max']:g}", "--lean", "0.02"]
                d = _cli_json([*ROBUSTNESS_BASE, "--controller", name, *flags])
                src_r = f"atlas-balance robustness --controller {name} {' '.join(flags)}"
                out[f"la.rob.{name}.nominal"] = _entry(f"{d['nominal']['n_success']}/{d['nominal']['n']}", "s", src_r)
                for key, scale, unit in ROBUSTNESS_ROWS:
                    f = d["factors"][key]
                    out[f"la.rob.{name}.{key.replace('param:', '')}"] = _entry(
                        sweep_text(f["levels"], f["success_rate"], scale, unit), "s", src_r)
                out[f"la.rob.{name}.mc"] = _entry(d["monte_carlo"]["success_rate"], ".2f", src_r)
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


def _cli_json(args, out_flag: str | None = "--out") -> dict:
    """Run ``atlas-balance ARGS`` and return its JSON report: the file written by ``out_flag``
    (in a temporary folder), or stdout when ``out_flag`` is None (the command gets ``--json``)."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        extra = [out_flag, str(Path(tmp) / "report.json")] if out_flag else ["--json"]
        cmd = [sys.executable, "-m", "atlas_balance", *args, *extra, "--quiet"]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
        if r.returncode != 0:
            raise SystemExit(f"numbers: {' '.join(cmd)} failed: {r.stderr.strip()}")
        return json.loads((Path(tmp) / "report.json").read_text() if out_flag else r.stdout)


def _g(x) -> str:
    """A success rate or a level in prose: 1, 0.9, 0.95, 1.05 (no trailing zeros)."""
    return fmt(float(x), ".3g")


def _sig(x) -> str:
    """A gain in prose: three significant digits, whole numbers from 1000 up (2000, 6851, 14.2)."""
    x = float(x)
    return fmt(x, ".0f") if abs(x) >= 1000 else fmt(x, ".3g")


def sweep_text(levels, success, scale=1.0, unit="") -> str:
    """One row of docs/robustness.md's table: consecutive levels with the same success rate
    grouped, e.g. "0.7–0.8: 0, 0.9–1.2: 1, 1.3: 0.7" (levels x ``scale``, in ``unit``)."""
    groups = []
    for lv, sr in zip(levels, success):
        if groups and groups[-1][2] == sr:
            groups[-1][1] = lv
        else:
            groups.append([lv, lv, sr])
    u = f" {unit}" if unit else ""
    parts = []
    for a, b, sr in groups:
        sa, sb = (_g(scale * v) if v is not None else "no limit" for v in (a, b))
        if a == b:
            parts.append(f"{sa}{u}: {_g(sr)}" if a is not None else f"{sa}: {_g(sr)}")
        else:
            parts.append(f"{sa} to {sb}{u}: {_g(sr)}" if a is None else f"{sa}–{sb}{u}: {_g(sr)}")
    return ", ".join(parts)


def param_tolerance(sweep, threshold=0.9) -> float:
    """Largest d among the levels such that every level in [1 - d, 1 + d] has success >= threshold."""
    ok = {round(abs(lv - 1.0), 9): True for lv in sweep["levels"]}
    for lv, sr in zip(sweep["levels"], sweep["success_rate"]):
        if sr < threshold:
            ok[round(abs(lv - 1.0), 9)] = False
    best = 0.0
    for d in sorted(ok):
        if not ok[d]:
            break
        best = d
    return best


# display of each factor in docs/robustness.md: (key, scale, unit)
ROBUSTNESS_ROWS = (("param:m1", 1, ""), ("param:m2", 1, ""), ("param:L1", 1, ""), ("param:Lc1", 1, ""),
                   ("param:Lc2", 1, ""), ("param:Ic1", 1, ""), ("param:Ic2", 1, ""),
                   ("angle_noise", 1e3, "mrad"), ("rate_noise", 1e3, "mrad/s"), ("delay", 1e3, "ms"),
                   ("coulomb", 1, "N m"), ("viscous", 1, "N m s/rad"), ("servo_bandwidth", 1, "× ω_bw0"))
ROBUSTNESS_BASE = ["robustness", "--params", "seed-example"]


def measure_robustness() -> dict:
    """docs/robustness.md: the default study of sliding-pd (about 2 min CPU), the same with a
    looser settle band (about 2 min), sliding-torque under friction and the tuned gains of
    docs/tuning.md under L1 error and delay (about 20 s each)."""
    out = {}
    d = _cli_json([*ROBUSTNESS_BASE, "--controller", "sliding-pd"])
    src = "atlas-balance robustness --params seed-example --controller sliding-pd"
    nom = d["nominal"]
    out["robustness.nominal"] = _entry(f"{nom['n_success']}/{nom['n']}", "s", src)
    out["robustness.nominal.settle"] = _entry(nom["median_settle_time"], ".2f", src)
    out["robustness.nominal.peak_tau"] = _entry(d["nominal_peak_tau"], ".1f", src)
    f = d["factors"]
    for key, scale, unit in ROBUSTNESS_ROWS:
        out[f"robustness.row.{key.replace('param:', '')}"] = _entry(sweep_text(f[key]["levels"], f[key]["success_rate"], scale, unit),
                                              "s", src)
    for key in ("angle_noise", "rate_noise"):
        out[f"robustness.{key}.min_upright"] = _entry(min(f[key]["upright_rate"]), ".3g", src)
    tl = f["torque_limit"]
    out["robustness.row.torque_limit"] = _entry(sweep_text(tl["peak_fraction"], tl["success_rate"], 1, "× peak"),
                                                "s", src)
    full = [fr for fr, sr in zip(tl["peak_fraction"], tl["success_rate"]) if fr is not None and sr == 1.0]
    out["robustness.torque_full_fraction"] = _entry(100 * min(full), ".0f", src)
    mc = d["monte_carlo"]
    out["robustness.mc.success"] = _entry(mc["success_rate"], ".2f", src)
    out["robustness.mc.upright"] = _entry(mc["upright_rate"], ".2f", src)
    corr = sorted((v, k) for k, v in mc["correlation_with_success"].items() if math.isfinite(v) and v < 0)
    out["robustness.mc.most_harmful"] = _entry(", ".join(k.replace("param:", "").replace("_", " ") for _, k in corr[:3]),
                                               "s", src)
    out["robustness.most_sensitive"] = _entry(d["headline"]["most_sensitive_param"], "s", src)
    tol = {}
    step = min(abs(lv - 1.0) for lv in f["param:m1"]["levels"] if lv != 1.0)  # the smallest level off nominal
    for key, *_ in ROBUSTNESS_ROWS[:7]:
        tol.setdefault(param_tolerance(f[key]), []).append(key.split(":")[1])
    out["robustness.param_tolerance"] = _entry(
        "; ".join(f"{', '.join(names)} " + (f"±{fmt(100 * t, '.0f')} %" if t else f"less than ±{fmt(100 * step, '.0f')} %")
                  for t, names in sorted(tol.items())), "s", src + " (success >= 0.9 at both 1 - d and 1 + d)")
    dl = f["delay"]
    ones = [lv for lv, sr in zip(dl["levels"], dl["success_rate"]) if sr == 1.0]
    out["robustness.delay.full"] = _entry(1e3 * max(ones), ".0f", src)
    out["robustness.delay.below_half"] = _entry(1e3 * d["headline"]["delay_below_50pct"], ".0f", src)

    # a looser settle band: the noise is then tolerated further
    extra = ["--settle-rate-tol", "0.2", "--settle-angle-tol", "0.02"]
    d = _cli_json([*ROBUSTNESS_BASE, "--controller", "sliding-pd", *extra])
    src2 = src + " " + " ".join(extra)
    for key, scale in (("angle_noise", 1e3), ("rate_noise", 1e3)):
        sw = d["factors"][key]
        good = [(lv, sr) for lv, sr in zip(sw["levels"], sw["success_rate"]) if sr >= 0.9]
        lv, sr = max(good)
        out[f"robustness.loose.{key}.level"] = _entry(scale * lv, ".3g", src2)
        out[f"robustness.loose.{key}.success"] = _entry(sr, ".1f", src2)
    out["robustness.loose.mc.success"] = _entry(d["monte_carlo"]["success_rate"], ".2f", src2)

    # the computed-torque law under waist friction
    d = _cli_json([*ROBUSTNESS_BASE, "--controller", "sliding-torque", "--factors", "coulomb,viscous",
                   "--mc-samples", "0"])
    src3 = "atlas-balance robustness --params seed-example --controller sliding-torque --factors coulomb,viscous"
    c, v = d["factors"]["coulomb"], d["factors"]["viscous"]
    out["robustness.torque_law.coulomb_zero"] = _entry(
        min(lv for lv, sr in zip(c["levels"], c["success_rate"]) if sr == 0.0), ".3g", src3)
    out["robustness.torque_law.viscous_2"] = _entry(dict(zip(v["levels"], v["success_rate"]))[2.0], ".1f", src3)

    # the tuned gains of docs/tuning.md
    best = _tune_report("random-local")["best"]["gains"]
    flags = [x for k, val in best.items() for x in (f"--{k.replace('_', '-')}", repr(val))]
    d = _cli_json([*ROBUSTNESS_BASE, "--controller", "sliding-pd", "--factors", "param:L1,delay",
                   "--mc-samples", "0", *flags])
    src4 = "atlas-balance robustness --controller sliding-pd --factors param:L1,delay (tuned gains of docs/tuning.md)"
    out["robustness.tuned.nominal"] = _entry(d["nominal"]["success_rate"], ".1f", src4)
    L1 = d["factors"]["param:L1"]
    out["robustness.tuned.L1_0.9"] = _entry(dict(zip(L1["levels"], L1["success_rate"]))[0.9], ".1f", src4)
    dl = d["factors"]["delay"]
    out["robustness.tuned.delay_20ms"] = _entry(dict(zip(dl["levels"], dl["success_rate"]))[0.02], ".1f", src4)
    return out


TUNE_RUNS = {
    "random-local": ["--controller", "sliding-pd", "--q2-limit", "0.6", "--budget", "60", "--seed", "0"],
    "de": ["--controller", "sliding-pd", "--q2-limit", "0.6", "--budget", "60", "--seed", "0", "--method", "de"],
    "lqr": ["--controller", "lqr", "--q2-limit", "0.6", "--tau-max", "100", "--budget", "30", "--grid", "11x5",
            "--seed", "0"],
}
_TUNE_CACHE: dict = {}


def _tune_report(tag: str) -> dict:
    if tag not in _TUNE_CACHE:
        _TUNE_CACHE[tag] = _cli_json(["tune", "--params", "seed-example", *TUNE_RUNS[tag]])
    return _TUNE_CACHE[tag]


def measure_tune() -> dict:
    """docs/tuning.md: tune sliding-pd (random-local and de, budget 60: about 20 s CPU each) and
    LQR (budget 30), and the waist swing per lean at the default's largest lean."""
    import atlas_balance as ab

    out = {}
    for tag in TUNE_RUNS:
        d = _tune_report(tag)
        src = "atlas-balance tune --params seed-example " + " ".join(TUNE_RUNS[tag])
        for which in ("default", "best"):
            if tag == "de" and which == "default":
                continue
            pre = f"tune.{tag}.{which}"
            for k, v in d[which]["gains"].items():
                if isinstance(v, list):
                    out[f"{pre}.{k}"] = _entry("(" + ", ".join(_sig(x) for x in v) + ")", "s", src)
                else:
                    out[f"{pre}.{k}"] = _entry(_sig(v), "s", src)
            out[f"{pre}.fraction"] = _entry(d[which]["success_fraction"], ".3f", src)
            out[f"{pre}.lean"] = _entry(d["lean_at_rest"][which]["both"], ".4f", src)
        if tag == "random-local":
            out["tune.capture_bound"] = _entry(d["capture_bound"], ".4f", src)
            lean = d["lean_at_rest"]["default"]["both"]
            out["tune.region_gain"] = _entry(100 * (d["lean_at_rest"]["best"]["both"] / lean - 1), ".0f", src)
            p = ab.AcrobotParams.seed_example()
            r = ab.simulate(p, ab.make_controller("sliding-pd", p), (lean, 0, 0, 0), d["duration"],
                            ab.SimulationOptions(q2_limit=0.6))
            out["tune.waist_at_lean"] = _entry(r.max_abs_q2, ".2f", "sliding-pd from the default's largest lean")
            out["tune.waist_per_lean"] = _entry(r.max_abs_q2 / lean, ".0f", "sliding-pd from the default's largest lean")
    return out


def _bench(script: str, *args, json_flag: bool = True) -> dict:
    """Run ``benchmarks/SCRIPT ARGS`` and return the JSON it prints."""
    import subprocess

    cmd = [sys.executable, str(REPO / "benchmarks" / script), *args, *(["--json"] if json_flag else [])]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    if r.returncode != 0:
        raise SystemExit(f"numbers: {' '.join(cmd)} failed: {r.stderr.strip()}")
    return json.loads(r.stdout)


def measure_bench_batch() -> dict:
    """docs/roa.md, "Measured": batch throughput against MuJoCo's rollout (3 alternating rounds,
    about 2 min) and the peak memory of a 10^6-state, 3 s sweep (about 2 min). Timings depend on
    the machine and its load: the figures are those of the last ``--all`` run."""
    out = {}
    args = ("--n", "100000", "--duration", "0.5", "--rounds", "3")
    d = _bench("bench_batch.py", *args)
    src = "python benchmarks/bench_batch.py " + " ".join(args)
    ours = [r["ours_state_steps_per_second"] for r in d["rounds"]]
    mj = [r["mujoco_state_steps_per_second"] for r in d["rounds"]]
    ratios = [r["ratio"] for r in d["rounds"]]
    out["bench.batch.ours"] = _entry(f"{min(ours):.2g}–{max(ours):.2g}".replace("e+0", "e"), "s", src)
    out["bench.batch.mujoco"] = _entry(f"{min(mj):.2g}–{max(mj):.2g}".replace("e+0", "e"), "s", src)
    out["bench.batch.ratio"] = _entry(d["ratio"], ".0f", src)
    out["bench.batch.ratio_range"] = _entry(f"{min(ratios):.0f}×–{max(ratios):.0f}×", "s", src)
    out["bench.batch.equivalence"] = _entry(d["mujoco_vs_ours_passive_max_abs_diff"], ".0e", src)
    out["bench.batch.load"] = _entry(d.get("load_average", [math.nan])[0], ".1f", src)
    m = _bench("bench_batch.py", "--memory-only")["memory_1e6_x_3s"]
    src = "python benchmarks/bench_batch.py --memory-only"
    if "error" in m:
        raise SystemExit(f"numbers: {src} failed: {m['error']}")
    out["bench.memory.state_steps"] = _entry(f"{m['state_steps']:.3g}".replace("e+0", "e"), "s", src)
    out["bench.memory.elapsed"] = _entry(m["elapsed"], ".0f", src)
    out["bench.memory.peak_total"] = _entry(m["peak_rss_bound_MiB"], ".0f", src)
    out["bench.memory.peak_self"] = _entry(m["peak_rss_self_MiB"], ".0f", src)
    out["bench.memory.peak_worker"] = _entry(m["peak_rss_largest_child_MiB"], ".0f", src)
    return out




def derive(numbers: dict) -> dict:
    """Numbers of the text computed from other measured numbers (docs/atlas.md's comparisons of
    the 3D recovery limits with the acrobot's): no simulation, recomputed on every run."""
    v = lambda k: numbers[k]["value"]  # noqa: E731
    out = {}
    rows = [("atlas", ""), ("atlas.zero.sliding-torque", ""), ("atlas.zero.lqr", ""),
            ("atlas.arms-down.sliding-pd", ""), ("atlas.arms-down.lqr", "")]
    if not all(f"{pre}.lean.3d_left" in numbers for pre, _ in rows) or "identify.zero.com_exit" not in numbers:
        return out
    src = "derived from the 3D recovery limits (docs/atlas.md tables)"
    short, push = [], []
    for pre, _ in rows:
        for side in ("left", "right"):
            short.append(1 - v(f"{pre}.lean.3d_{side}") / v(f"{pre}.lean.acrobot_{side}"))
            push.append(abs(v(f"{pre}.push.3d_{side}") / v(f"{pre}.push.acrobot_{side}") - 1))
    out["atlas.lean_shortfall_range"] = _entry(f"{100 * min(short):.0f}–{100 * max(short):.0f}", "s", src)
    out["atlas.push_within"] = _entry(100 * max(push), ".0f", src)
    out["atlas.com_exit_fraction"] = _entry(100 * v("atlas.lean.3d_left") / v("identify.zero.com_exit"), ".0f",
                                            src + " and identify's COM exit lean")
    return out


def measure_ros() -> dict:
    """docs/ros2.md: the three lean sources on one 3D motion and as the controller's input
    (atlas.sim.lean_sources: four 6 s MuJoCo runs, about 15 s)."""
    if not URDF.is_file():
        print(f"numbers: {URDF} absent: ROS lean-source numbers skipped", file=sys.stderr)
        return {}
    from atlas_balance.atlas.sim import AtlasBalance, lean_sources

    d = lean_sources(AtlasBalance(URDF), "sliding-pd", 0.01, 6.0)
    src = "atlas_balance.atlas.sim.lean_sources(AtlasBalance(atlas_v5.urdf), 'sliding-pd', 0.01, 6.0)"
    out = {}
    for k in ("imu_minus_talus_max", "ankle_minus_talus_max", "foot_roll_max"):
        out[f"ros.{k}"] = _entry(d[k] * 1e3, ".2f", src + " [mrad]")
    for k in ("imu_minus_talus_rate_max", "ankle_minus_talus_rate_max"):
        out[f"ros.{k}"] = _entry(d[k], ".3f", src + " [rad/s]")
    out["ros.ankle_foot_roll_residual"] = _entry(d["ankle_minus_foot_roll_minus_talus_max"], ".0e", src + " [rad]")
    for s in ("talus", "imu", "ankle"):
        out[f"ros.status_{s}"] = _entry(d[f"status_{s}"], "", src)
        t = d[f"settle_time_{s}"]
        out[f"ros.settle_time_{s}"] = _entry(t if math.isfinite(t) else None, ".2f", src)
    return out



def measure_ros_interfaces() -> dict:
    """docs/ros2.md's command-interface table: `atlas-balance ros demo --lockstep` with each
    --command-interface, on the note's acrobot (0.02 rad, 3 s) and the 3D Atlas (0.01 rad, 6 s;
    about a minute each)."""
    import subprocess

    out = {}
    runs = [("acrobot", [], "3")] + ([("atlas", ["--urdf", str(URDF), "--lean", "0.01"], "6")] if URDF.is_file() else [])
    for robot, extra, duration in runs:
        for mode in ("pd", "effort", "position"):
            cmd = [sys.executable, "-m", "atlas_balance", "ros", "demo", "--lockstep", "--duration", duration,
                   "--command-interface", mode, "--json", *extra]
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
            if r.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)}: {r.stderr.strip()[-500:]}")
            d = json.loads(r.stdout)
            src = f"atlas-balance ros demo --lockstep --command-interface {mode}" + (" --urdf atlas_v5.urdf" if extra else "")
            key = f"ros.{robot}.{mode}"
            out[key + ".status"] = _entry(d["status"], "", src)
            t = d.get("settle_time")
            out[key + ".settle_time"] = _entry(t if t is not None and math.isfinite(t) else None, ".2f", src)
            out[key + ".max_q1"] = _entry(d["max_abs_q1"], ".4f", src + " [rad]")
            out[key + ".max_q2"] = _entry(d["max_abs_q2"], ".4f", src + " [rad]")
            out[key + ".max_torque"] = _entry(d["max_abs_back_torque"], ".0f", src + " [N m]")
    return out


# docs/physical-limit.md's convergence table: |q2| <= 0.6 rad, toward +q1; label -> LimitSettings fields
CONVERGENCE = (
    ("uniform_50", {"n_intervals": 60, "fine_time": 0.0}),
    ("uniform_20", {"n_intervals": 150, "fine_time": 0.0}),
    ("uniform_10", {"n_intervals": 300, "fine_time": 0.0}),
    ("graded_10", {"fine_interval": 0.01}),
    ("graded_2", {"fine_interval": 0.002}),
    ("graded_1", {"fine_interval": 0.001}),
    ("graded_0.5", {}),  # the default
    ("graded_0.5_0.2s", {"fine_time": 0.2}),
)


def measure_limit_convergence() -> dict:
    """The limit as the optimiser's grid is refined (docs/physical-limit.md, "Convergence"):
    one search toward +q1 per grid, |q2| <= 0.6 rad, with its replay and CPU time."""
    from dataclasses import replace

    import atlas_balance as ab
    from atlas_balance.analysis.limit import LimitSettings, Limits, max_recoverable_scale, replay

    p = ab.AcrobotParams.seed_example()
    lim = Limits(q2_max=0.6)
    out, leans = {}, {}
    for label, kw in CONVERGENCE:
        st = replace(LimitSettings(), **kw)
        t = time.process_time()
        sol = max_recoverable_scale(p, (1.0, 0.0, 0.0, 0.0), lim, st)
        cpu = time.process_time() - t
        rp = replay(p, sol, lim)
        src = f"max_recoverable_scale(seed, +q1, |q2| <= 0.6, LimitSettings(**{kw}))"
        leans[label] = sol.scale
        out[f"limit.convergence.{label}.lean"] = _entry(sol.scale, ".5f", src)
        out[f"limit.convergence.{label}.n_total"] = _entry(st.n_total, "d", src)
        out[f"limit.convergence.{label}.replay_ok"] = _entry("yes" if rp.ok else "no", "s", src)
        out[f"limit.convergence.{label}.cpu"] = _entry(cpu, ".0f", src + " (CPU s, shared machine)")
    ref = leans["graded_0.5"]
    for label, v in leans.items():
        out[f"limit.convergence.{label}.vs_default"] = _entry(100 * (v / ref - 1), "+.2f",
                                                              "relative to the default graded_0.5 [%]")
    # the physics check: the default solution replayed at 1/8 of the NLP's steps (the tail at
    # the simulator's own 0.25 ms), closed loop
    sol = max_recoverable_scale(p, (1.0, 0.0, 0.0, 0.0), lim, LimitSettings())
    rp = replay(p, sol, lim, refine=8)
    src = "replay(seed, limit(|q2| <= 0.6), refine=8)"
    out["limit.convergence.refined_replay.max_q2"] = _entry(rp.max_abs_q2, ".4f", src)
    out["limit.convergence.refined_replay.max_q2d"] = _entry(rp.max_abs_q2d, ".2f", src)
    out["limit.convergence.refined_replay.final_error"] = _entry(rp.final_error, ".0e", src)
    sol2 = max_recoverable_scale(p, (1.0, 0.0, 0.0, 0.0), lim, LimitSettings(fine_interval=0.002))
    rp2 = replay(p, sol2, lim, refine=8)
    out["limit.convergence.refined_replay_2ms.max_q2"] = _entry(rp2.max_abs_q2, ".3f", src + " for fine 2 ms")
    return out


#: the 3D tuning cases of docs/estimation.md: (key, AtlasBalance.run keywords)
TUNING_CASES = (
    ("nom+", dict(lean=0.0125)), ("nom-", dict(lean=-0.0128)),
    ("noise+", dict(lean=0.0118, lean_noise=0.002, lean_rate_noise=0.02, seed=1)),
    ("noise-", dict(lean=-0.0122, lean_noise=0.002, lean_rate_noise=0.02, seed=2)),
    ("bias+", dict(lean=0.005, lean_bias=0.002)), ("bias-", dict(lean=-0.005, lean_bias=-0.002)),
    ("delay+", dict(lean=0.0118, delay=0.005)), ("delay-", dict(lean=-0.0122, delay=0.005)),
    ("real6", dict(lean=0.006, lean_noise=0.001, lean_rate_noise=0.01, lean_bias=0.001, delay=0.003, seed=7)),
)
#: the filters compared there: (key, estimator setting (KalmanSettings fields, or "none"), limit-aware gains)
TUNING_VARIANTS = (
    ("none", "none", {}),
    ("robot", {}, {}),
    ("trust_less", {"accel_sd": 0.005, "lean_sd": 1e-3}, {}),
    ("trust_more", {"accel_sd": 0.0005, "lean_sd": 3e-3}, {}),
    ("acrobot", {"lean_sd": None, "lean_rate_sd": None, "accel_sd": 0.3}, {}),
    ("no_floor", {"lean_sd": None, "lean_rate_sd": None}, {}),
    ("learn_anywhere", {"learn_q2": 10.0, "learn_q2d": 100.0}, {}),
    ("kappa0", {}, {"confidence": 0.0}),
    ("kappa4", {}, {"confidence": 4.0}),
)
_TUNING_AB = {}


def _tuning_run(job):
    import dataclasses

    from atlas_balance.atlas.sim import AtlasBalance
    from atlas_balance.estimation import ROBOT

    variant, case = job
    if "ab" not in _TUNING_AB:
        _TUNING_AB["ab"] = AtlasBalance(str(URDF))
    _, est, gains = next(v for v in TUNING_VARIANTS if v[0] == variant)
    est = est if est == "none" else dataclasses.replace(ROBOT, **est)
    r = _TUNING_AB["ab"].run("limit-aware", duration=6.0, lean_source="imu", estimator=est, gains=gains,
                             **dict(TUNING_CASES)[case])
    return variant, case, r.status, r.final_q1, r.final_q2


def measure_estimation_tuning() -> dict:
    """docs/estimation.md, "Tuning on the robot": limit-aware on the 3D Atlas (IMU lean, 6 s) behind
    each filter variant, one run per case near the edge of today's range (~1 min on 2 cores)."""
    if not URDF.is_file():
        print(f"numbers: {URDF} absent: the 3D tuning table skipped", file=sys.stderr)
        return {}
    from multiprocessing import get_context

    jobs = [(v[0], c[0]) for v in TUNING_VARIANTS for c in TUNING_CASES]
    with get_context("spawn").Pool(2) as pool:
        rows = pool.map(_tuning_run, jobs)
    src = "AtlasBalance.run('limit-aware', lean_source='imu', duration=6, estimator=...) (scripts/doc_numbers.py TUNING_*)"
    out = {}
    words = {"balanced": "rests", "unsettled": "upright", "joint_limit": "waist stop", "fell": "fell",
             "foot_tipped": "foot tipped"}
    for variant, case, status, q1, q2 in rows:
        cell = words.get(status, status)
        if status == "balanced":
            cell += f" ({fmt(1e3 * q1, '.1fu')}, {fmt(1e3 * q2, '.0fu')})"
        out[f"est.tune.{variant}.{case}"] = _entry(cell, "s", src)
    return out


def measure_estimation_acrobot() -> dict:
    """docs/estimation.md, the acrobot: limit-aware's robustness study without and behind the
    estimator (docs/limit-aware.md's setting, ~30 s each) and the estimator's cost
    (benchmarks/bench_controllers.py --estimator-only, bench_batch.py --estimator kf)."""
    import subprocess

    out = {}
    base = ["robustness", "--params", "seed-example", "--controller", "limit-aware", "--q2-limit", "0.6",
            "--tau-max", "2000", "--q2d-limit", "100", "--lean", "0.02"]
    for est in ("none", "kf"):
        d = _cli_json([*base, "--estimator", est])
        src = " ".join(["atlas-balance", *base, "--estimator", est])
        for key, sw in d["factors"].items():
            if key in ("coulomb", "viscous", "servo_bandwidth", "torque_limit"):
                continue
            out[f"est.rob.{est}.{key.replace('param:', '')}"] = _entry(
                " ".join(f"{_g(lv)}:{fmt(sr, '.1f')}" for lv, sr in zip(sw["levels"], sw["success_rate"])), "s", src)
        out[f"est.rob.{est}.mc"] = _entry(d["monte_carlo"]["success_rate"], ".2f", src)
    r = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_controllers.py"), "--estimator-only",
                        "--calls", "20000"], capture_output=True, text=True, cwd=REPO)
    src = "benchmarks/bench_controllers.py --estimator-only"
    for line in r.stdout.splitlines():
        parts = [x.strip() for x in line.split("|")]
        if len(parts) == 3 and parts[0] in ("sliding-pd", "limit-aware"):
            med = float(parts[1].split("/")[0])
            out[f"bench.est.{parts[0]}.median_us"] = _entry(med, ".1f", src)
            out[f"bench.est.filter_step_us"] = _entry(float(parts[2]), ".2f", src)
    for ctrl in ("sliding-pd", "limit-aware"):
        for est in ("none", "kf"):
            r = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_batch.py"), "--n", "20000",
                                "--rounds", "1", "--mj-n", "2000", "--controller", ctrl, "--estimator", est,
                                "--json"], capture_output=True, text=True, cwd=REPO)
            d = json.loads(r.stdout)
            out[f"bench.est.batch.{ctrl}.{est}"] = _entry(d["ours"]["state_steps_per_second"], ".2e",
                                                          f"benchmarks/bench_batch.py --controller {ctrl} --estimator {est}")
    return out


def measure_resting() -> dict:
    """docs/estimation.md, "What it does not do": the least waist motion at rest any linear
    stabiliser needs behind the IMU noise of the study's cases (estimation.rest_bound on the Atlas
    v5 acrobot, 2000 windows, ~1 min), beside limit-aware's behind the filter on the 3D Atlas (the
    waist rate's rms over the last second of a 6 s run from 5 mrad, IMU lean, one seed)."""
    if not URDF.is_file():
        print(f"numbers: {URDF} absent: the resting bound skipped", file=sys.stderr)
        return {}
    import numpy as np

    from atlas_balance.estimation import rest_bound
    from atlas_balance.identification import identify, load_urdf

    p = identify(load_urdf(URDF)).params
    out = {}
    src = "atlas_balance.estimation.rest_bound (Atlas v5 acrobot)"
    for tag, noise in (("1", (1e-3, 1e-2)), ("2", (2e-3, 2e-2))):
        r = rest_bound(p, *noise, windows=2000)
        out[f"rest.{tag}.sd"] = _entry(r.waist_rate_sd, ".3f", src + " (rad/s)")
        out[f"rest.{tag}.instant"] = _entry(100 * r.instant_share, ".0f", src + " (%)")
        out[f"rest.{tag}.window"] = _entry(100 * r.window_share, ".0f", src + " (%)")
        out[f"rest.{tag}.est_rate"] = _entry(1e3 * r.estimate_sd[1], ".2f", src + " (mrad/s)")
    try:
        from atlas_balance.atlas.sim import AtlasBalance
    except ImportError:
        return out
    ab = AtlasBalance(URDF)
    for tag, noise in (("1", (1e-3, 1e-2)), ("2", (2e-3, 2e-2))):
        run = ab.run("limit-aware", lean=0.005, duration=6.0, lean_source="imu", lean_noise=noise[0],
                     lean_rate_noise=noise[1], estimator="kf")
        t, qd2 = np.asarray(run.t), np.asarray(run.qd)[:, 1]
        out[f"rest.{tag}.limit_aware"] = _entry(float(np.sqrt(np.mean(qd2[t > t[-1] - 1.0] ** 2))), ".3f",
                                                "AtlasBalance.run('limit-aware', lean=0.005, estimator='kf') (rad/s)")
    return out


SLOW = (measure_identify_3d, measure_compare, measure_atlas, measure_limit, measure_limit_convergence,
        measure_tune, measure_robustness, measure_bench_batch, measure_atlas_3d_extras, measure_ros,
        measure_limit_aware, measure_atlas_robustness, measure_estimation_tuning, measure_estimation_acrobot,
        measure_resting, measure_ros_interfaces)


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
    ap.add_argument("--only", metavar="NAME,...", help="run only these measure functions (e.g. measure_tune), "
                    "keeping every other number as docs/numbers.json has it")
    args = ap.parse_args(argv)
    measures = FAST + (SLOW if args.all else ())
    if args.only:
        by_name = {f.__name__: f for f in FAST + SLOW}
        unknown = [n for n in args.only.split(",") if n not in by_name]
        if unknown:
            ap.error(f"--only: unknown measure {', '.join(unknown)} (known: {', '.join(by_name)})")
        measures = tuple(by_name[n] for n in args.only.split(","))
    old = json.loads(NUMBERS.read_text()) if NUMBERS.is_file() else {}
    new = dict(old)
    t0 = time.perf_counter()
    for f in measures:
        t = time.perf_counter()
        new.update(f())
        print(f"numbers: {f.__name__} {time.perf_counter() - t:.1f} s", file=sys.stderr)
    new.update(derive(new))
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
