"""The loop over ROS 2 (rclpy, Fast DDS on loopback): what a message costs, how fast the lockstep
loop turns, and whether the wall-clock loop sustains 1 kHz with what latency.

    python benchmarks/bench_ros.py [--duration S] [--json]

Three parts, each on its own ROS domain, discovery on this machine only:

1. CPU cost of building and publishing the simulator's messages (no subscriber), and of one
   wake-up of rclpy's SingleThreadedExecutor against rclpy's bare wait set (fastio) with a
   lifecycle node's services around (what the controller node has);
2. the lockstep loop on the note's acrobot (the controller answers each state before the next):
   round trips per second and the state -> command latency, for both ways of waiting (``--io``);
3. the wall-clock loop at 1 kHz (the simulator ticks on the wall clock and holds the last
   command): the rate it sustains, latency p50/p99/max, missed periods, the run's status; the
   p99 is compared with the delay sliding-pd tolerates in ``atlas-balance robustness``
   (docs/robustness.md: success 1 up to 30 ms).

Never fails on speed; prints figures and ratios. Timings on a shared machine are noisy: each
figure is the best of ``--repeat`` runs (CPU figures are process time).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ROBUSTNESS_DELAY_OK = 0.030  # s: sliding-pd's success stays 1 up to this delay (docs/robustness.md)


def _env(domain):
    from atlas_balance.ros import isolated_environment

    env = isolated_environment(domain)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


MICRO = r'''
import json, time, rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from sensor_msgs.msg import JointState, Imu
from rosgraph_msgs.msg import Clock
from atlas_balance.ros.fastio import SubscriptionWaiter
rclpy.init()
n = LifecycleNode("bench_micro")
be = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=1)
pj, pi, pc = n.create_publisher(JointState, "/js", be), n.create_publisher(Imu, "/imu", be), n.create_publisher(Clock, "/clock", 10)
names = [f"j{i}" for i in range(30)]
def js():
    m = JointState(); m.name = names; m.position = [0.1] * 30; m.velocity = [0.0] * 30; m.effort = [0.0] * 30; return m
out = {}
for label, f, N in (("build JointState (30 joints)", js, 3000), ("build Imu", Imu, 3000)):
    c0 = time.process_time()
    for _ in range(N): f()
    out[label] = (time.process_time() - c0) / N * 1e6
m, i, c = js(), Imu(), Clock()
for label, f in (("publish JointState", lambda: pj.publish(m)), ("publish Imu", lambda: pi.publish(i)), ("publish Clock", lambda: pc.publish(c))):
    c0 = time.process_time()
    for _ in range(3000): f()
    out[label] = (time.process_time() - c0) / 3000 * 1e6
sub = n.create_subscription(JointState, "/js", lambda msg: None, be)
ex = SingleThreadedExecutor(); ex.add_node(n)
for _ in range(50): ex.spin_once(timeout_sec=0)
N = 500
c0 = time.process_time()
for _ in range(N):
    pj.publish(m); ex.spin_once(timeout_sec=0.01)
out["executor: publish + spin_once taking it"] = (time.process_time() - c0) / N * 1e6 - out["publish JointState"]
ex.remove_node(n)
w = SubscriptionWaiter(n.context, [sub])
c0 = time.process_time()
for _ in range(N):
    pj.publish(m); w.spin_once(0.01)
out["wait set: publish + wait taking it"] = (time.process_time() - c0) / N * 1e6 - out["publish JointState"]
print(json.dumps(out))
'''


def micro(domain) -> dict:
    r = subprocess.run([sys.executable, "-c", MICRO], env=_env(domain), capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        raise SystemExit(f"micro benchmark failed: {r.stderr.strip().splitlines()[-1:]}")
    return json.loads(r.stdout)


def demo(domain, duration, lockstep, io) -> dict:
    cmd = [sys.executable, "-m", "atlas_balance", "ros", "demo", "--json", "--duration", str(duration),
           "--domain-id", str(domain), "--io", io] + (["--lockstep"] if lockstep else [])
    r = subprocess.run(cmd, env=_env(domain), capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {r.stderr.strip().splitlines()[-1:]}")
    return json.loads(r.stdout)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3.0, help="simulated seconds per loop run (default 3)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from atlas_balance.ros import find_rclpy

    if find_rclpy() is None:
        print("skip: the ROS 2 wheels are not installed (pip install 'atlas-balance[ros]')")
        return 0
    base = 150 + os.getpid() % 40
    out = {"micro_us": micro(base)}
    runs = {}
    for k, (lockstep, io) in enumerate(((True, "waitset"), (True, "executor"), (False, "waitset"), (False, "executor"))):
        best = None
        for rep in range(args.repeat):
            d = demo(base + 1 + k, args.duration, lockstep, io)
            key = d["rate_hz"]
            if best is None or key > best["rate_hz"]:
                best = d
        runs[f"{'lockstep' if lockstep else 'wall-clock'} {io}"] = {
            k2: best.get(k2) for k2 in ("status", "rate_hz", "latency_ms", "missed_periods", "states_sent",
                                        "commands_received", "holds_received", "wall_time", "cpu_ms_per_period",
                                        "controller_cpu_ms_per_command")}
    out["loops"] = runs
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print("CPU per operation [us] (process time, one process):")
    for k, v in out["micro_us"].items():
        print(f"  {k:<44} {v:8.1f}")
    print(f"\nloops on the note's acrobot, {args.duration:g} s simulated, best of {args.repeat} "
          "(rate = control periods per wall second; target 1000 Hz):")
    print(f"  {'loop':<22} {'rate Hz':>8} {'/1000':>6} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'missed':>7} "
          f"{'holds':>6}  status   p99/30 ms  CPU ms/period sim, controller")
    for k, r in runs.items():
        lat = r["latency_ms"]
        print(f"  {k:<22} {r['rate_hz']:8.0f} {r['rate_hz'] / 1000:6.2f} {lat['p50']:7.2f} {lat['p99']:7.2f} "
              f"{lat['max']:7.1f} {r['missed_periods']:7d} {r['holds_received']:6d}  {r['status']:<8} "
              f"{lat['p99'] / 1e3 / ROBUSTNESS_DELAY_OK:6.2f}     {r['cpu_ms_per_period']:.2f}, "
              f"{r['controller_cpu_ms_per_command'] or float('nan'):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
