"""``atlas-balance demo``: the note's example through the PD interface from (0.05, 0), a summary
table, and the figures in ./atlas-balance-output/."""

from __future__ import annotations


OUT = "atlas-balance-output"
FILES = ("demo_sliding_pd_run.png", "demo_sliding_pd_run.csv", "demo_sliding_pd_run.meta.json",
         "demo_summary.json")  # beside the figures


def register(sub) -> None:
    p = sub.add_parser("demo", help="the main job: the note's example balanced through the PD interface")
    p.add_argument("--out", default=OUT, metavar="DIR", help=f"output folder (default ./{OUT})")
    p.set_defaults(func=run)


def run(args) -> int:
    import json

    from ..analysis import experiments as ex
    from ..analysis.reproduce import reproduce
    from ..model.params import AcrobotParams
    from ..plotting.figures import note_figures, run_figure, save_figures
    from ..simulation import SimulationOptions
    from ..simulation.io import save_result
    from .common import atomic_path, check_output_folder, json_clean

    out = check_output_folder(args.out, "--out", FILES)  # before any work; its parent must exist
    params = AcrobotParams.seed_example()
    # settle_time in the package's settle band, as `simulate` reports it; the note's "upright
    # within 1 mrad" under a name of its own
    torque, pd = ex.sliding_mode_runs(params, options=SimulationOptions())
    s = pd.summary()
    s["upright_1mrad_time"] = ex.upright_1mrad_time(pd)
    s["upright_1mrad_band"] = {"angle": ex.UPRIGHT_ANGLE_TOL, "rate": ex.UPRIGHT_RATE_TOL,
                               "hold": s["settle_band"]["hold"]}
    print("atlas-balance demo: the note's acrobot (m = 1 kg, L1 = 1 m) leaning 0.05 rad left, at rest,")
    print("recovered by the waist alone through PD position/velocity commands (eqs. 26-28)\n")
    rows = [
        ("status", s["status"], ""),
        ("reach time (sigma ~ 0)", f"{pd.reach_time:.3f}", "s"),
        (f"settle time (into |q| <= {s['settle_band']['angle']:g} rad, |qd| <= {s['settle_band']['rate']:g} rad/s)",
         f"{pd.settle_time:.3f}", "s"),
        (f"upright within 1 mrad (|q| <= {ex.UPRIGHT_ANGLE_TOL:g} rad, |qd| <= {ex.UPRIGHT_RATE_TOL:g} rad/s)",
         f"{s['upright_1mrad_time']:.3f}", "s"),
        ("first waist motion", "into the fall" if ex.first_waist_motion_sign(pd) > 0 else "away", ""),
        ("max |q2|", f"{pd.max_abs_q2:.3f}", "rad"),
        ("max |tau2|", f"{pd.max_abs_tau2:.2f}", "N m"),
        ("max |q| difference vs torque law", f"{max(ex.max_trajectory_difference(torque, pd)['max_abs_dq1'], ex.max_trajectory_difference(torque, pd)['max_abs_dq2']):.2e}", "rad"),
        ("gains", ", ".join(f"{k}={v}" for k, v in s["gains"].items() if k in ("lam", "uhat", "sigma_lin", "kp", "kv")), ""),
    ]
    w = max(len(r[0]) for r in rows)
    for name, value, unit in rows:
        print(f"  {name.ljust(w)}  {value} {unit}".rstrip())
    claims = reproduce(params)
    print(f"\n  note claims reproduced: {sum(c.passed for c in claims)}/{len(claims)} (atlas-balance reproduce)")
    figs = note_figures(params)
    figs["demo_sliding_pd_run.png"] = run_figure(pd, "demo: sliding mode through PD commands from q1 = 0.05 rad")
    out.mkdir(exist_ok=True)
    written = save_figures(figs, out)
    save_result(pd, out / "demo_sliding_pd_run.csv")
    with atomic_path(out / "demo_summary.json") as tmp:
        tmp.write_text(json.dumps(json_clean({"run": s, "claims": [c.to_dict() for c in claims]}), indent=2))
    print(f"\n  wrote {len(written)} figures, the run (CSV) and a summary (JSON) to {out}/")
    return 0
