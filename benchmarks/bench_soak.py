"""Soak: one hour of the note's example at 1 kHz with sensor noise, sliding-pd through the PD
servo, recorded decimated. Reports whether it stayed upright within its limits for the hour
(simulation.status: ``upright`` is reported apart from ``settled``: with noise the true state
jitters outside the settle band, so a noisy robot is upright but "unsettled"), the wall time,
the real-time factor, the recorded rows and the peak memory of this process. Never fails on
speed.

    python benchmarks/bench_soak.py [--hours 1] [--record-every 100]
"""

from __future__ import annotations

import argparse
import resource
import time

from atlas_balance import AcrobotParams, make_controller, simulate


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--record-every", type=int, default=100, help="keep every N-th control tick (default 100)")
    ap.add_argument("--angle-noise", type=float, default=1e-4, help="rad std (default 1e-4)")
    ap.add_argument("--rate-noise", type=float, default=1e-3, help="rad/s std (default 1e-3)")
    args = ap.parse_args(argv)
    p = AcrobotParams.seed_example()
    c = make_controller("sliding-pd", p)
    kw = dict(tau_max=80.0, q2_limit=0.6, angle_noise=args.angle_noise, rate_noise=args.rate_noise, seed=1)
    simulate(p, c, (0.02, 0, 0, 0), 0.1, **kw)  # compile or load the kernels first
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    duration = 3600.0 * args.hours
    t0 = time.perf_counter()
    r = simulate(p, c, (0.02, 0, 0, 0), duration, record_every=args.record_every, **kw)
    wall = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    n_ticks = int(round(duration * 1000)) + 1
    print(f"soak: {duration:.0f} s simulated at 1 kHz, sliding-pd, noise {args.angle_noise:g} rad / "
          f"{args.rate_noise:g} rad/s, |q2| <= 0.6 rad, 80 N m")
    print(f"  status {r.status}: upright within its limits for the whole run: {r.upright}; "
          f"settled: {r.settled}; held commands {r.held_commands}")
    print(f"  max |q2| {r.max_abs_q2:.4f} rad, max |tau2| {r.max_abs_tau2:.2f} N m, final |q1| {abs(r.q[-1, 0]):.2e} rad")
    print(f"  wall {wall:.1f} s, {duration / wall:.0f}x real time ({n_ticks / wall:.3g} control ticks/s)")
    print(f"  recorded {len(r.t)} rows of {n_ticks} ticks (every {args.record_every}); "
          f"peak RSS {rss:.0f} MiB ({rss - rss0:+.0f} MiB during the run; full recording would add "
          f"~{n_ticks * 300 / 2**20:.0f} MiB)")


if __name__ == "__main__":
    main()
