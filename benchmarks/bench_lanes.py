"""CPU time per state-step of the batch lane kernel (``simulation.kernels.run_lanes``), one core.

Each registered compiled balance controller (or those named) runs ``run_lanes`` directly over
``--n`` states from random leans (q1 in [-0.1, 0.1] rad, q1_dot in [-0.3, 0.3] rad/s, seed 1) for
``--duration`` s at 1 kHz control with 0.25 ms RK4 physics; the figure is the minimum over
``--repeats`` of process CPU time / physics steps taken (a state-step: one 0.25 ms step of
one state, control tick included every 4th). Process time, and the minimum, because the
machine is shared: wall-clock time and single runs are noisy. With ``--callgrind`` the
measured call runs once between callgrind's instrumentation toggles (run it under
``valgrind --tool=callgrind --trace-children=yes --instr-atstart=no --collect-atstart=no``;
needs ``--cgctl``, a shared library exposing ``cg_start``/``cg_stop`` built from
valgrind/callgrind.h): instruction counts are repeatable under load. Prints figures; never
fails on speed.

    python benchmarks/bench_lanes.py [--n 2000] [--duration 1.0] [--repeats 5] [NAME ...]
"""

from __future__ import annotations

import argparse
import ctypes
import time

import numpy as np

from atlas_balance import AcrobotParams, SimulationOptions, make_controller
from atlas_balance.controllers import registry
from atlas_balance.simulation import kernels as SK
from atlas_balance.simulation.status import R_STEPS


def setup(name, n, duration):
    params = AcrobotParams.seed_example()
    ctrl = make_controller(name, params)
    options = SimulationOptions()
    law, cm, gains = ctrl.kernel
    rng = np.random.default_rng(1)
    x0 = np.zeros((n, 4))
    x0[:, 0] = rng.uniform(-0.1, 0.1, n)
    x0[:, 2] = rng.uniform(-0.3, 0.3, n)
    args = (*law.functions, cm, gains, options.plant(params), options.option_vector(), options.sensor_vector())
    return args, x0, int(round(duration * options.control_rate)), options.n_sub


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="controllers (default: every compiled balance controller)")
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--callgrind", action="store_true", help="one call between callgrind toggles")
    ap.add_argument("--cgctl", default="", help="shared library with cg_start/cg_stop (--callgrind)")
    a = ap.parse_args(argv)
    names = a.names or registry.names(compiled=True)
    cg = ctypes.CDLL(a.cgctl) if a.callgrind else None
    print(f"run_lanes, {a.n} states, {a.duration:g} s, 1 kHz control, 0.25 ms RK4, one core")
    for name in names:
        args, x0, n_steps, n_sub = setup(name, a.n, a.duration)
        final = np.zeros((a.n, 4))
        res = np.zeros((a.n, SK.N_RES))
        SK.run_lanes(*args, x0[:16], 1, final[:16], res[:16])  # warm-up / cache load
        if cg is not None:
            cg.cg_start()
            SK.run_lanes(*args, x0, n_steps, final, res)
            cg.cg_stop()
            print(f"{name:16s} state-steps {res[:, R_STEPS].sum() * n_sub:.0f} (divide callgrind's Ir by this)")
            continue
        best = np.inf
        for _ in range(a.repeats):
            t0 = time.process_time()
            SK.run_lanes(*args, x0, n_steps, final, res)
            best = min(best, time.process_time() - t0)
        steps = res[:, R_STEPS].sum() * n_sub
        print(f"{name:16s} {best / steps * 1e9:6.1f} ns CPU per state-step (min of {a.repeats}, {steps:.3g} state-steps)")


if __name__ == "__main__":
    main()
