"""The watchdog's holds as a third subscriber (a monitor) sees them after the simulator is killed.

    python benchmarks/bench_ros_kills.py [--runs 14] [--transports UDPv4|DEFAULT|SHM]

Each run: the controller node (acrobot, sim time, 1 ms period), a monitor recording every command
(tests/ros_probe.py listen) and the simulator on the wall clock; after the loop's first command
and 1 s more the simulator is killed (SIGKILL: no goodbye). Printed per run: the time from the
kill to the monitor's first hold, the holds it got in 3 s and the largest gap between two of
them (every 10 ms at the default 20 ms timeout; a gap of a second is a burst delivered late).
``--transports`` sets FASTDDS_BUILTIN_TRANSPORTS for the nodes (docs/ros2.md, "DDS transport":
the package's default is UDPv4). Never fails on the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PY = [sys.executable, "-m", "atlas_balance", "ros"]


def one_run(transports: str) -> dict:
    from atlas_balance.ros import isolated_environment

    env = isolated_environment(random.randint(1, 200))
    env["PYTHONPATH"] = str(REPO)
    env["FASTDDS_BUILTIN_TRANSPORTS"] = transports
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example", "--use-sim-time", "--period", "0.001"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    monitor = subprocess.Popen([sys.executable, str(REPO / "tests" / "ros_probe.py"), "listen", "60"], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sim = None
    try:
        time.sleep(2)
        sim = subprocess.Popen(PY + ["sim", "--params", "seed-example", "--duration", "30"], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + 60
        while time.monotonic() < end and "first command" not in monitor.stderr.readline():
            pass
        time.sleep(1.0)
        t_kill = time.monotonic()
        sim.kill()
        sim.communicate()
        time.sleep(3.0)
        monitor.send_signal(signal.SIGINT)
        out, _ = monitor.communicate(timeout=30)
    finally:
        for p in (sim, monitor, ctrl):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.communicate(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
    holds = [c["t"] for c in json.loads(out)["commands"] if c["label"] == "hold" and c["t"] > t_kill]
    gaps = [b - a for a, b in zip(holds, holds[1:])]
    return {"kill_to_first_hold_ms": (holds[0] - t_kill) * 1e3 if holds else None, "holds": len(holds),
            "max_gap_ms": max(gaps) * 1e3 if gaps else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=14)
    ap.add_argument("--transports", default="UDPv4", help="FASTDDS_BUILTIN_TRANSPORTS for the nodes (default UDPv4)")
    args = ap.parse_args(argv)
    from atlas_balance.ros import find_rclpy

    if find_rclpy() is None:
        print("skip: the ROS 2 wheels are not installed (pip install 'atlas-balance[ros]')")
        return 0
    late = 0
    for k in range(args.runs):
        r = one_run(args.transports)
        late += bool(r["max_gap_ms"] and r["max_gap_ms"] > 100)
        print(f"run {k + 1:2d}: first hold {r['kill_to_first_hold_ms']:.1f} ms after the kill, {r['holds']} holds, "
              f"largest gap {r['max_gap_ms']:.1f} ms", flush=True)
    print(f"{late} of {args.runs} runs with a gap over 100 ms ({args.transports})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
