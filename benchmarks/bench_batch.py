"""Batch throughput of atlas-balance against MuJoCo's ``mujoco.rollout``, side by side.

    python benchmarks/bench_batch.py [--n 100000] [--duration 0.5] [--workers 2]
                                     [--mj-n 10000] [--mj-steps 100] [--memory] [--json]
                                     [--controller NAME] [--estimator none|kf]

Unit of work: a *state-step* is one physics step (RK4, at the package's physics step, default
0.25 ms = control period / 4 at 1 kHz) of one state.  Ours is the closed loop: sliding-mode
control through the PD interface (``sliding-pd``) at 1 kHz with the continuous servo and all
limit checks; MuJoCo's is the same two-link acrobot (hinges about x, the seed example's
masses and inertias, gravity, RK4, same timestep, no contact) rolled out *passively* (zero
control, so MuJoCo does less work) with ``mujoco.rollout.rollout`` on as many threads as
``--workers``.  Rates are state-steps per second of wall time, measured in the same run; the
MuJoCo rollout runs on fewer states/steps (its rate does not depend on the count, and it is
~100x slower).  Runs of ours stop at their first terminal status, and only integrated steps
count.

``--memory`` also runs, in a fresh subprocess, a 10^6-state sweep of 3 s at 1 kHz (a
1000 x 1000 grid of q1 x q1_dot) in chunks and reports its peak resident memory
(``resource.getrusage(RUSAGE_SELF).ru_maxrss``; with ``--workers`` > 1 also the largest worker's,
and self + workers x largest worker as a bound on the total).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np


def acrobot_mjcf(params, timestep: float) -> str:
    """MJCF of the acrobot: link 1 from the ankle hinge (world origin) up +z, link 2 hinged at
    L1; both hinges about x; centres of mass at Lc1, Lc2 along the links; roll inertia Ic."""
    p = params
    tiny = 1e-6  # third principal inertia (irrelevant for motion about x; A + B >= C must hold)
    return f"""<mujoco model="acrobot">
  <option timestep="{timestep!r}" integrator="RK4" gravity="0 0 {-p.g!r}">
    <flag contact="disable" constraint="disable"/>
  </option>
  <worldbody>
    <body name="link1">
      <joint name="q1" type="hinge" axis="1 0 0" pos="0 0 0"/>
      <inertial pos="0 0 {p.Lc1!r}" mass="{p.m1!r}" diaginertia="{p.Ic1!r} {p.Ic1!r} {tiny}"/>
      <body name="link2" pos="0 0 {p.L1!r}">
        <joint name="q2" type="hinge" axis="1 0 0" pos="0 0 0"/>
        <inertial pos="0 0 {p.Lc2!r}" mass="{p.m2!r}" diaginertia="{p.Ic2!r} {p.Ic2!r} {tiny}"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor name="waist" joint="q2"/></actuator>
</mujoco>"""


def mujoco_model(params, timestep):
    try:
        import mujoco
    except ImportError:
        sys.exit("the MuJoCo comparison needs the extra: pip install 'atlas-balance[mujoco]'")
    return mujoco, mujoco.MjModel.from_xml_string(acrobot_mjcf(params, timestep))


def check_equivalence(params, timestep) -> float:
    """Max |state difference| of a passive 0.5 s fall, MuJoCo vs our kernel (same RK4 step)."""
    from atlas_balance import make_controller, simulate

    mujoco, m = mujoco_model(params, timestep)
    d = mujoco.MjData(m)
    x0 = np.array([0.05, 0.1, 0.0, 0.2])
    d.qpos[:] = x0[:2]
    d.qvel[:] = x0[2:]
    r = simulate(params, make_controller("none", params), x0, 0.5, control_rate=1.0 / (4 * timestep))
    n_sub = 4
    err = 0.0
    for k in range(1, len(r.t)):
        for _ in range(n_sub):
            mujoco.mj_step(m, d)
        ours = np.concatenate([r.q[k], r.qd[k]])
        err = max(err, float(np.max(np.abs(np.concatenate([d.qpos, d.qvel]) - ours))))
    return err


def bench_mujoco(params, timestep, n, nstep, threads) -> dict:
    mujoco, m = mujoco_model(params, timestep)
    from mujoco import rollout

    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(m, spec)
    rng = np.random.default_rng(1)
    x0 = np.zeros((n, nstate))
    d0 = mujoco.MjData(m)
    for i in range(n):
        d0.qpos[:] = (rng.uniform(-0.1, 0.1), 0.0)
        d0.qvel[:] = (rng.uniform(-0.5, 0.5), 0.0)
        mujoco.mj_getState(m, d0, x0[i], spec)
    ctrl = np.zeros((n, nstep, m.nu))
    datas = [mujoco.MjData(m) for _ in range(threads)]
    state = np.empty((n, nstep, nstate))
    rollout.rollout(m, datas, x0[: min(n, 16)], ctrl[: min(n, 16)], nstep=nstep)  # warm-up
    best = None
    # MuJoCo's default chunking and a coarser one; the faster counts (fair to MuJoCo)
    for chunk in (None, max(1, n // (4 * threads))):
        t0 = time.perf_counter()
        rollout.rollout(m, datas, x0, ctrl, nstep=nstep, state=state, chunk_size=chunk)
        el = time.perf_counter() - t0
        if best is None or el < best[0]:
            best = (el, chunk)
    el, chunk = best
    return {"n": n, "nstep": nstep, "threads": threads, "elapsed": el, "chunk_size": chunk,
            "state_steps": n * nstep, "state_steps_per_second": n * nstep / el}


def bench_ours(params, n, duration, workers, controller="sliding-pd", estimator="none") -> dict:
    from atlas_balance import SimulationOptions, make_controller, simulate_batch

    ctrl = make_controller(controller, params, limits={"q2_max": 0.6, "tau_max": 2000.0, "q2d_max": 100.0})
    rng = np.random.default_rng(0)
    x0 = np.zeros((n, 4))
    x0[:, 0] = rng.uniform(-0.1, 0.1, n)
    x0[:, 2] = rng.uniform(-0.5, 0.5, n)
    opts = SimulationOptions(control_rate=1000.0, estimator=estimator)
    # compile / load the cache, and start the worker processes (kept for later batches)
    simulate_batch(params, ctrl, x0[:64], 0.01, opts, workers=workers, chunk_size=8)
    r = simulate_batch(params, ctrl, x0, duration, opts, workers=workers)
    s = r.summary()
    return {k: s[k] for k in ("n_runs", "duration", "state_steps", "control_steps", "elapsed",
                              "state_steps_per_second", "control_steps_per_second", "workers",
                              "backend", "counts")}


_MEMORY_CHILD = r"""
import resource, sys, time, json
import numpy as np
from atlas_balance import AcrobotParams, SimulationOptions, make_controller, simulate_batch
from atlas_balance.simulation.executors import shutdown_pools
if __name__ == "__main__":
    workers, a, b = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    p = AcrobotParams.seed_example()
    c = make_controller("sliding-pd", p)
    q1 = np.linspace(-a, a, 1000)
    q1d = np.linspace(-b, b, 1000)
    Q1, Q1D = np.meshgrid(q1, q1d, indexing="ij")
    x0 = np.zeros((Q1.size, 4)); x0[:, 0] = Q1.ravel(); x0[:, 2] = Q1D.ravel()
    t = time.perf_counter()
    r = simulate_batch(p, c, x0, 3.0, SimulationOptions(control_rate=1000.0), workers=workers)
    el = time.perf_counter() - t
    shutdown_pools()  # reap the worker processes, so RUSAGE_CHILDREN covers them
    self_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    child_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    print(json.dumps({"n_runs": r.n_runs, "duration": 3.0, "elapsed": el, "workers": workers,
                      "grid": f"q1=-{a}:{a}:1000,q1d=-{b}:{b}:1000", "counts": r.counts(),
                      "state_steps": r.state_steps,
                      "state_steps_per_second": r.state_steps_per_second,
                      "success_fraction": float(r.success.mean()),
                      "peak_rss_self_MiB": self_kib / 1024, "peak_rss_largest_child_MiB": child_kib / 1024,
                      "peak_rss_bound_MiB": (self_kib + (workers if workers > 1 else 0) * child_kib) / 1024}))
"""


def bench_memory(workers, q1_range=0.6, q1d_range=3.0) -> dict:
    out = subprocess.run([sys.executable, "-c", _MEMORY_CHILD, str(workers), str(q1_range), str(q1d_range)],
                         capture_output=True, text=True)
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1:]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000, help="states in our closed-loop batch")
    ap.add_argument("--duration", type=float, default=0.5, help="seconds simulated per state (ours)")
    ap.add_argument("--workers", type=int, default=2, help="processes (ours) and rollout threads (MuJoCo)")
    ap.add_argument("--mj-n", type=int, default=10_000, help="states in the MuJoCo rollout")
    ap.add_argument("--mj-steps", type=int, default=100, help="steps per MuJoCo rollout")
    ap.add_argument("--rounds", type=int, default=3,
                    help="alternate ours and MuJoCo this many times; the ratio is the median (a shared "
                         "machine's load then hits both alike)")
    ap.add_argument("--memory", action="store_true", help="also the 1e6 x 3 s peak-memory sweep")
    ap.add_argument("--memory-only", action="store_true", help="only the peak-memory sweep")
    ap.add_argument("--memory-grid", type=float, nargs=2, default=(0.6, 3.0), metavar=("Q1", "Q1D"),
                    help="half-widths of the 1000 x 1000 q1 x q1_dot grid of the memory sweep")
    ap.add_argument("--controller", default="sliding-pd", help="registered controller of our batch (default sliding-pd)")
    ap.add_argument("--estimator", choices=("none", "kf"), default="none",
                    help="our batch behind the state estimator (kf: the filter in every run's tick)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from atlas_balance import AcrobotParams, SimulationOptions

    params = AcrobotParams.seed_example()
    step = SimulationOptions(control_rate=1000.0).step
    report = {"machine_cpus": os.cpu_count(), "physics_dt": step,
              "state_step": "one RK4 physics step of one state"}
    if args.memory_only:
        report["memory_1e6_x_3s"] = bench_memory(args.workers, *args.memory_grid)
        print(json.dumps(report, indent=2))
        return 0
    report["mujoco_vs_ours_passive_max_abs_diff"] = check_equivalence(params, step)
    rounds = []
    for _ in range(max(1, args.rounds)):
        o = bench_ours(params, args.n, args.duration, args.workers, args.controller, args.estimator)
        m = bench_mujoco(params, step, args.mj_n, args.mj_steps, args.workers)
        rounds.append({"ours": o, "mujoco": m,
                       "ratio": o["state_steps_per_second"] / m["state_steps_per_second"]})
    med = sorted(range(len(rounds)), key=lambda i: rounds[i]["ratio"])[len(rounds) // 2]
    report["rounds"] = [{"ours_state_steps_per_second": r["ours"]["state_steps_per_second"],
                         "mujoco_state_steps_per_second": r["mujoco"]["state_steps_per_second"],
                         "ratio": r["ratio"]} for r in rounds]
    report["ours"] = rounds[med]["ours"]
    report["mujoco"] = rounds[med]["mujoco"]
    report["ratio"] = rounds[med]["ratio"]
    try:
        report["load_average"] = os.getloadavg()
    except OSError:
        pass
    if args.memory:
        report["memory_1e6_x_3s"] = bench_memory(args.workers, *args.memory_grid)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    o, m = report["ours"], report["mujoco"]
    print(f"physics step {step * 1e3:.3g} ms, {report['machine_cpus']} CPUs; "
          f"passive MuJoCo vs ours max |dx| over 0.5 s: {report['mujoco_vs_ours_passive_max_abs_diff']:.2e}")
    print(f"ours   {args.controller} closed loop (estimator {args.estimator}): {o['n_runs']} states x {o['duration']} s, {o['workers']} worker(s) "
          f"({o['backend']}): {o['state_steps']:.3e} state-steps in {o['elapsed']:.2f} s = "
          f"{o['state_steps_per_second']:.3e} state-steps/s ({o['control_steps_per_second']:.3e} control steps/s)")
    print(f"mujoco passive rollout RK4:    {m['n']} states x {m['nstep']} steps, {m['threads']} thread(s): "
          f"{m['state_steps']:.3e} state-steps in {m['elapsed']:.2f} s = {m['state_steps_per_second']:.3e} state-steps/s")
    print(f"ratio ours / mujoco: {report['ratio']:.1f}x (median of {len(report['rounds'])} alternating rounds: "
          + ", ".join(f"{r['ratio']:.1f}x" for r in report["rounds"]) + "; target >= 50x)")
    if "load_average" in report:
        print("load average (1, 5, 15 min): " + ", ".join(f"{v:.2f}" for v in report["load_average"]))
    if args.memory:
        mm = report["memory_1e6_x_3s"]
        if "error" in mm:
            print(f"memory sweep failed: {mm['error']}")
        else:
            print(f"1e6 states x 3 s sweep: {mm['elapsed']:.1f} s, {mm['state_steps']:.3e} state-steps, "
                  f"peak RSS {mm['peak_rss_self_MiB']:.0f} MiB (largest worker {mm['peak_rss_largest_child_MiB']:.0f} MiB; "
                  f"bound on the total {mm['peak_rss_bound_MiB']:.0f} MiB, target 1024)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
