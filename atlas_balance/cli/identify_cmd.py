"""``atlas-balance identify``: reduce a URDF robot on one foot to the acrobot's parameters;
with ``--measure``, also measure them on the 3D simulation (MuJoCo) and compare."""

from __future__ import annotations

import math

from ..identification import STANCES, identify, load_robot
from ..identification.params_file import params_file_text
from ..identification.reduce import FIT_Q1, FIT_Q2, SWING_LIFT
from .common import UsageError, atomic_path, check_output, lift_arg, print_json


def register(sub) -> None:
    p = sub.add_parser("identify", help="acrobot parameters of a URDF robot standing on one foot")
    p.add_argument("--urdf", required=True, metavar="PATH", help="robot description (URDF)")
    p.add_argument("--stance", default="right", metavar="right|left", help="stance foot (default right)")
    p.add_argument("--posture", default="zero", metavar="zero|arms-down|FILE",
                   help="frozen posture: every joint at zero (default), arms down, or a TOML/JSON "
                        "file of joint angles [rad]")
    p.add_argument("--lift", type=lift_arg, default=SWING_LIFT, metavar="RAD",
                   help=f"bend the swing leg by this much (hip -lift, knee 2 lift, ankle -lift; default {SWING_LIFT}, "
                        "as the 3D loop of `atlas`)")
    p.add_argument("--out", metavar="FILE.toml|FILE.json", help="write the parameters (usable with --params)")
    p.add_argument("--measure", action="store_true",
                   help="also measure Kg1, Kg2 and the fast-move slope on the 3D simulation (MuJoCo)")
    p.add_argument("--plot", metavar="FILE.png", help="figure of the measurements (with --measure)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.stance not in STANCES:
        raise UsageError(f"--stance {args.stance!r}: unknown stance foot (choose right or left)")
    check_output("--out", args.out, ".toml", ".json")
    fmt = "." + args.out.rsplit(".", 1)[-1].lower() if args.out else None
    if args.plot is not None and not args.measure:
        raise UsageError("--plot needs --measure")
    check_output("--plot", args.plot, ".png")
    robot = load_robot(args.urdf, args.stance)
    ident = identify(robot, args.stance, args.posture, args.lift)
    out = ident.to_dict()
    if args.measure:
        from ..atlas.sim import AtlasBalance
        from ..atlas.experiments import compare, fast_moves, static_gravity_grid

        ab = AtlasBalance(robot=robot, stance=args.stance, posture=args.posture, lift=args.lift)
        static = static_gravity_grid(ab)
        moves = fast_moves(ab)
        out["measured"] = {
            "static": {k: v for k, v in static.items() if not isinstance(v, list)},
            "fast_moves": {k: v for k, v in moves.items() if not isinstance(v, list)},
            "comparison": compare(ab.ident, static, moves),
        }
        if args.plot:
            from ..plotting import close_figure
            from ..plotting.atlas_plots import plot_identification

            with atomic_path(args.plot) as tmp:
                close_figure(plot_identification(static, moves, tmp))
    if args.out:
        with atomic_path(args.out) as tmp:
            tmp.write_text(params_file_text(ident, fmt))
    if args.json:
        print_json(out)
        return 0
    p = ident.params
    print(f"robot {args.urdf} on the {args.stance} foot, posture {args.posture}"
          + f", swing leg lifted {args.lift:g} rad")
    print(f"  L1 {p.L1:.4f} m   m1 {p.m1:.3f} kg   Lc1 {p.Lc1:.4f} m   Ic1 {p.Ic1:.4f} kg m^2")
    print(f"  m2 {p.m2:.3f} kg   Lc2 {p.Lc2:.4f} m   Ic2 {p.Ic2:.4f} kg m^2   total mass {ident.total_mass:.3f} kg")
    print(f"  M12/M11 at q2=0 {ident.M12_M11:.4f} (multibody {ident.M12_M11_exact:.4f})")
    print(f"  Kg1 {ident.Kg1:.1f}  Kg2 {ident.Kg2:.1f} N m/rad (acrobot fit over the whole box q1 in "
          f"[{FIT_Q1[0]:g}, {FIT_Q1[1]:g}], q2 in [{FIT_Q2[0]:g}, {FIT_Q2[1]:g}] rad; multibody "
          f"{ident.Kg1_exact:.1f}, {ident.Kg2_exact:.1f})")
    w = ident.waist_limits
    print(f"  back_bkx limits [{w['lower']}, {w['upper']}] rad, effort {w['effort']} N m")
    print(f"  balanced posture offset (lean with the COM over the ankle) {ident.posture_offset:+.4f} rad"
          f"  (COM {ident.com_offset_at_posture:+.4f} m beside the ankle at the posture)")
    print(f"  COM leaves the foot at q1 = {ident.com_exit_lean[0]:+.4f} / {ident.com_exit_lean[1]:+.4f} rad")
    if args.measure:
        n = out["measured"]["static"]["n_poses"]
        print(f"  measured in MuJoCo (the computed Kg are fitted on the same {n} poses as the measured "
              "ones, those with the COM over the foot, so they differ from the whole-box fit above):")
        for k, row in out["measured"]["comparison"].items():
            print(f"  {k:<26} computed {row['computed']:10.4g}  measured {row['measured']:10.4g}"
                  f"  diff {row['rel_diff'] * 100:+.1f} %")
    if args.out:
        print(f"  wrote {args.out}")
    return 0
