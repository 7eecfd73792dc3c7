"""Calibration on perturbed robots (issue 19, item 3): for each upper-body perturbation, the
fitted values against the perturbed robot's true ones (the identification reduction of its mass
properties: atlas.calibration.simulated_identification), and limit-aware's largest lean caught
toward each side in 3D with the controller on the URDF model and on the calibrated params (6 s
runs, no noise, bisection as atlas.robustness: [0, hi] in ``--iterations`` halvings, caught =
upright within the limits for the whole run). Needs MuJoCo and the Atlas URDF.

    python scripts/calibration_study.py --urdf ../shared/atlas/atlas_v5.urdf --out calibration_study.json
    python scripts/calibration_study.py ... --scan-step 0.0005   # also every lean to 16 mrad: the holes

The bisection assumes every lean below a caught one is caught; limit-aware's 3D range has holes
(leans it does not catch below ones it does), so ``--scan-step`` also runs every lean on a grid and
reports the largest caught lean and the largest below which all are caught.

Progress on stderr; the JSON is written atomically at the end.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

CASES = (("nominal", 1.0, 1.0), ("mass_minus", 0.9, 1.0), ("mass_plus", 1.1, 1.0),
         ("com_height_minus", 1.0, 0.9), ("com_height_plus", 1.0, 1.1))
COMPARED = ("Kg1", "Kg2", "posture_offset", "waist_gravity_ff", "M12_M11", "b4", "a", "b", "M12_M11_fast")


def truth_values(tr) -> dict:
    p = tr.params
    return {"Kg1": tr.Kg1, "Kg2": tr.Kg2, "posture_offset": tr.posture_offset, "waist_gravity_ff": tr.waist_gravity_ff,
            "M12_M11": tr.M12_M11, "M12_M11_fast": tr.M12_M11, "b4": tr.Kg2 - tr.Kg1 * tr.M12_M11, "a": p.a, "b": p.b}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--urdf", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--controller", default="limit-aware")
    ap.add_argument("--lean-sources", default="talus,imu")
    ap.add_argument("--hi", type=float, default=0.024)
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--cases", default=",".join(c[0] for c in CASES))
    ap.add_argument("--scan-step", type=float, default=0.0, help="also run every lean at this step [rad] (0: no scan)")
    ap.add_argument("--scan-to", type=float, default=0.016, help="largest lean of the scan [rad]")
    args = ap.parse_args(argv)

    from atlas_balance.atlas import AtlasBalance
    from atlas_balance.atlas.calibration import calibrate, simulated_identification
    from atlas_balance.atlas.robustness import perturb_upper_body
    from atlas_balance.atlas.sim import largest_recovered
    from atlas_balance.output import check_output_path, save_json

    check_output_path(args.out, "--out")
    wanted = args.cases.split(",")
    sources = args.lean_sources.split(",")
    t_start = time.perf_counter()

    def say(msg):
        print(f"[{time.perf_counter() - t_start:7.1f} s] {msg}", file=sys.stderr, flush=True)

    out = {"controller": args.controller, "hi": args.hi, "iterations": args.iterations,
           "resolution": args.hi / 2**args.iterations, "duration": args.duration, "cases": []}
    for key, ms, cs in CASES:
        if key not in wanted:
            continue
        urdf_model = AtlasBalance(args.urdf)
        calibrated = AtlasBalance(args.urdf)
        row = {"key": key, "mass_scale": ms, "com_height_scale": cs}
        with perturb_upper_body(urdf_model, ms, cs):
            w0, c0 = time.perf_counter(), time.process_time()
            cal = calibrate(urdf_model)
            row["calibrate_wall_s"], row["calibrate_cpu_s"] = time.perf_counter() - w0, time.process_time() - c0
            truth = truth_values(simulated_identification(urdf_model))
        row["fitted"] = {k: {"value": cal.value(k), "std": cal.estimates[k].std, "truth": truth[k],
                             "urdf": cal.estimates[k].urdf} for k in COMPARED}
        calibrated.use_params(cal)
        say(f"{key}: calibrated in {row['calibrate_wall_s']:.1f} s wall, {row['calibrate_cpu_s']:.1f} s CPU")
        for model_name, ab in (("urdf", urdf_model), ("calibrated", calibrated)):
            with perturb_upper_body(ab, ms, cs):
                for src in sources:
                    for side, sgn in (("left", 1.0), ("right", -1.0)):
                        def caught(mag, ab=ab, sgn=sgn, src=src):
                            return ab.run(args.controller, lean=sgn * mag, duration=args.duration, lean_source=src).upright

                        v = largest_recovered(caught, args.hi, args.iterations)
                        row[f"{model_name}.{src}.{side}"] = v
                        scan = ""
                        if args.scan_step > 0:
                            leans = [args.scan_step * (i + 1) for i in range(int(round(args.scan_to / args.scan_step)))]
                            ok = [caught(lean) for lean in leans]
                            scan = "".join("o" if c else "." for c in ok)
                            first_fail = next((lean for lean, c in zip(leans, ok) if not c), math.inf)
                            row[f"{model_name}.{src}.{side}.scan"] = scan
                            row[f"{model_name}.{src}.{side}.all_caught_below"] = (
                                first_fail - args.scan_step if math.isfinite(first_fail) else leans[-1])
                            row[f"{model_name}.{src}.{side}.largest_caught"] = max(
                                (lean for lean, c in zip(leans, ok) if c), default=0.0)
                        say(f"{key}: {model_name} model, {src} lean, {side}: {v:.4f} rad {scan}")
        out["cases"].append(row)
    out["wall_s"] = time.perf_counter() - t_start
    save_json(args.out, out)
    for row in out["cases"]:
        print(f"{row['key']} (mass x{row['mass_scale']}, COM height x{row['com_height_scale']}): calibrate "
              f"{row['calibrate_wall_s']:.1f} s wall / {row['calibrate_cpu_s']:.1f} s CPU")
        for k, f in row["fitted"].items():
            rel = (f["value"] - f["truth"]) / abs(f["truth"]) * 100 if f["truth"] else float("nan")
            print(f"  {k:18s} fitted {f['value']:11.5g}  truth {f['truth']:11.5g} ({rel:+.2f} %)  URDF {f['urdf']:11.5g}")
        for src in sources:
            print(f"  caught [rad], {src} lean: URDF model {row[f'urdf.{src}.left']:.4f} / {row[f'urdf.{src}.right']:.4f}"
                  f"   calibrated {row[f'calibrated.{src}.left']:.4f} / {row[f'calibrated.{src}.right']:.4f}")
            for model_name in ("urdf", "calibrated"):
                for side in ("left", "right"):
                    k = f"{model_name}.{src}.{side}"
                    if f"{k}.scan" in row:
                        print(f"    scan {model_name:10s} {side:5s} {row[k + '.scan']}  all caught below "
                              f"{row[k + '.all_caught_below']:.4f}, largest caught {row[k + '.largest_caught']:.4f}")
    print(json.dumps({"wall_s": out["wall_s"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
