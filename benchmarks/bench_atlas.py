"""Speed of the 3D Atlas balance loop (1 kHz control, 1 ms physics step, one core).

    python benchmarks/bench_atlas.py [--urdf PATH] [--duration S] [--repeat N]

Target (issue 4): at least 10x real time. Reports the wall-clock real-time factor (affected by
other load on a shared machine) and the CPU-time one (this process only), best of N runs, plus
the cost of one bare ``mj_step`` for reference. Skips with a message when MuJoCo or the URDF is
absent.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_URDF = Path(os.environ.get("ATLAS_BALANCE_SHARED", REPO.parent / "shared")) / "atlas" / "atlas_v5.urdf"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--urdf", default=str(DEFAULT_URDF))
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--controller", default="sliding-pd")
    args = ap.parse_args(argv)
    try:
        import mujoco
    except ImportError:
        print("skip: MuJoCo extra not installed (pip install atlas-balance[mujoco])")
        return 0
    if not Path(args.urdf).is_file():
        print(f"skip: URDF {args.urdf} is absent")
        return 0
    from atlas_balance.atlas import AtlasBalance, place

    t = time.perf_counter()
    ab = AtlasBalance(args.urdf)
    build = time.perf_counter() - t
    ab.run(args.controller, lean=0.005, duration=0.2)  # warm up the compiled kernels
    runs = []
    for _ in range(args.repeat):
        r = ab.run(args.controller, lean=0.005, duration=args.duration)
        runs.append((r.real_time_factor, r.extra["cpu_real_time_factor"], r.status, float(r.t[-1])))
    m, d = ab.am.model, ab.am.new_data()
    place(ab.am, d, ab.theta0, 0.0)
    n = 2000
    c0 = time.process_time()
    for _ in range(n):
        mujoco.mj_step(m, d)
    step_us = (time.process_time() - c0) / n * 1e6
    best = max(runs, key=lambda x: x[1])
    out = {
        "controller": args.controller, "control_rate_hz": 1.0 / ab.control_dt,
        "physics_dt": float(m.opt.timestep), "simulated_s": best[3], "status": best[2],
        "real_time_factor_wall": best[0], "real_time_factor_cpu": best[1],
        "all_runs_wall_cpu": [(round(a, 2), round(b, 2)) for a, b, _, _ in runs],
        "mj_step_cpu_us": step_us, "model_build_s": build, "target": 10.0,
        "meets_target_cpu": best[1] >= 10.0,
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
