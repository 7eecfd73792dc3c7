"""Wall and CPU time of `atlas-balance limit` and `compare` (issue 10: `limit` for one
direction <= 15 s, `compare` with its defaults <= 3 min, on 2 cores).

Each command runs as a subprocess (a fresh process, numba's cache warm: one untimed
`limit --intervals 10 --fine-time 0 --step 0.02` first loads the kernels, and one untimed
`limit --q2-limit 0.6` compiles the default grids' NLP libraries if they are not in the cache
yet, docs/physical-limit.md), so the figures include loading the NLPs, as a user pays them
after the first run on a machine. CPU time is the children's user + system time
(with --workers N it adds up the worker processes); on a shared machine the wall time
depends on the other jobs, the CPU time much less. Prints a table; --json for one object.

    python benchmarks/bench_limit.py                      # limit (symmetric, one search), compare (its
                                                          # defaults: no limits) and compare --q2-limit 0.6
    python benchmarks/bench_limit.py --only limit --repeats 3
    python benchmarks/bench_limit.py --compare-workers 2 --q2-limit 0.6
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

TARGETS = {"limit": 15.0, "limit --no-symmetry": 30.0, "compare": 180.0, "compare --q2-limit": 180.0}


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(args: list) -> dict:
    cmd = [sys.executable, "-m", "atlas_balance", *args]
    c0, t0 = _children_cpu(), time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if r.returncode != 0:
        raise SystemExit(f"bench_limit: {' '.join(args)} failed: {r.stderr.strip()[-400:]}")
    return {"command": "atlas-balance " + " ".join(args), "wall_s": wall, "cpu_s": cpu,
            "result": json.loads(r.stdout)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("limit", "compare"), default=None)
    ap.add_argument("--repeats", type=int, default=1, help="runs of each command (the minimum is reported)")
    ap.add_argument("--q2-limit", default="0.6")
    ap.add_argument("--compare-workers", default="2")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    subprocess.run([sys.executable, "-m", "atlas_balance", "limit", "--intervals", "10", "--fine-time", "0",
                    "--step", "0.02", "--quiet", "--json"], capture_output=True)  # warm numba's cache
    subprocess.run([sys.executable, "-m", "atlas_balance", "limit", "--q2-limit", args.q2_limit, "--quiet", "--json"],
                   capture_output=True)  # the compiled NLP libraries of the default grids
    runs = []
    if args.only in (None, "limit"):
        runs.append(("limit", ["limit", "--q2-limit", args.q2_limit, "--json", "--quiet"]))
        runs.append(("limit --no-symmetry", ["limit", "--q2-limit", args.q2_limit, "--no-symmetry", "--json", "--quiet"]))
    if args.only in (None, "compare"):
        runs.append(("compare", ["compare", "--workers", args.compare_workers, "--json", "--quiet", "--no-plot"]))
        runs.append(("compare --q2-limit", ["compare", "--q2-limit", args.q2_limit, "--workers", args.compare_workers,
                                            "--json", "--quiet", "--no-plot"]))
    rows = []
    for label, cmd in runs:
        best = min((timed(cmd) for _ in range(max(args.repeats, 1))), key=lambda r: r["wall_s"])
        res = best.pop("result")
        lean = res.get("max_lean_positive", (res.get("physical") or {}).get("max_lean_positive"))
        rows.append({"label": label, **best, "max_lean_positive": lean, "target_s": TARGETS[label],
                     "wall_over_target": best["wall_s"] / TARGETS[label]})
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(f"| command | wall [s] | CPU [s] | target [s] | wall / target | lean + [rad] |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| `{r['command']}` | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['target_s']:g} | "
              f"{r['wall_over_target']:.2f} | {r['max_lean_positive']:.5f} |")
    print("(min over repeats of the wall time; CPU = user + system of the process and its workers)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
