"""``atlas-balance calibrate``: the measurement routine a real robot runs before it balances on the
waist alone (atlas_balance.atlas.calibration), on the 3D simulation of the URDF robot, possibly
with its upper body changed (the robot differs from the URDF the calibration starts from); writes
the params file every ``--params`` reads."""

from __future__ import annotations

import argparse
import math

from ..identification import STANCES
from ..identification.reduce import SWING_LIFT
from .common import UsageError, check_output, print_json, stderr_progress

#: upper-body flags: the simulated robot's upper body (everything above back_bkx) differs from the URDF's
UPPER_BODY_FLAGS = {"mass_scale": "--upper-mass-scale", "com_height_scale": "--upper-com-scale"}


def add_upper_body_args(p: argparse.ArgumentParser, what: str) -> None:
    """--upper-mass-scale, --upper-com-scale (read by :func:`upper_body_from_args`)."""
    p.add_argument("--upper-mass-scale", dest="upper_mass_scale", type=str, default="1", metavar="S",
                   help="the simulated robot's upper body (above back_bkx) has S times the URDF's mass and inertia "
                        f"(atlas.robustness.perturb_upper_body; {what}; in [0.5, 1.5], default 1)")
    p.add_argument("--upper-com-scale", dest="upper_com_scale", type=str, default="1", metavar="S",
                   help="the simulated robot's upper-body centre of mass is S times the URDF's height above the "
                        f"back_bkx axis ({what}; in [0.5, 1.5], default 1)")


def upper_body_from_args(args) -> tuple[float, float]:
    """(mass scale, centre-of-mass height scale), checked (UsageError naming the flag)."""
    from ..atlas.robustness import UPPER_BODY_SCALE_RANGE

    lo, hi = UPPER_BODY_SCALE_RANGE
    out = []
    for attr, flag in (("upper_mass_scale", "--upper-mass-scale"), ("upper_com_scale", "--upper-com-scale")):
        text = getattr(args, attr)
        try:
            v = float(text)
        except (TypeError, ValueError):
            raise UsageError(f"{flag} {text!r} is not a number") from None
        if not (math.isfinite(v) and lo <= v <= hi):
            raise UsageError(f"{flag} {text!r} must be a number in [{lo}, {hi}]")
        out.append(v)
    return out[0], out[1]


def register(sub) -> None:
    from ..atlas.calibration import TORQUE_NOISE

    p = sub.add_parser("calibrate", help="measure the acrobot's terms on the (simulated) robot and write a params file")
    p.add_argument("--urdf", required=True, metavar="PATH", help="robot description (URDF) the calibration starts from")
    p.add_argument("--out", metavar="FILE.toml|FILE.json",
                   help="write the calibrated params file (identify --out's format: usable with every --params)")
    p.add_argument("--stance", default="right", metavar="right|left", help="stance foot (default right)")
    p.add_argument("--posture", default="zero", metavar="zero|arms-down|FILE",
                   help="frozen posture, as identify's (default zero)")
    p.add_argument("--lift", type=float, default=SWING_LIFT, metavar="RAD",
                   help=f"swing-leg lift (default {SWING_LIFT}, as identify's and atlas's)")
    add_upper_body_args(p, "the robot calibrated; the calibration starts from the URDF")
    p.add_argument("--torque-noise", type=str, default=repr(TORQUE_NOISE), metavar="NM",
                   help=f"std of the joint torque sensing's white noise per 1 ms sample [N m] (default {TORQUE_NOISE})")
    p.add_argument("--seed", type=str, default="0", metavar="N", help="seed of the torque noise (default 0)")
    p.add_argument("--plot", metavar="FILE.png", help="measured against fitted: the static poses and the waist moves")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def _noise(text: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise UsageError(f"--torque-noise {text!r} is not a number") from None
    if not (math.isfinite(v) and 0.0 <= v <= 100.0):
        raise UsageError(f"--torque-noise {text!r} must be a standard deviation in [0, 100] N m")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise UsageError(f"--seed {text!r} is not a whole number") from None
    if v < 0:
        raise UsageError(f"--seed {text!r} must be >= 0")
    return v


def run(args) -> int:
    check_output("--out", args.out, ".toml", ".json")
    check_output("--plot", args.plot, ".png")
    if args.stance not in STANCES:
        raise UsageError(f"--stance {args.stance!r}: unknown stance foot (choose right or left)")
    if not math.isfinite(args.lift) or abs(args.lift) > 1.0:
        raise UsageError(f"--lift {args.lift!r} must be a finite angle within +-1 rad")
    mass_scale, com_scale = upper_body_from_args(args)
    noise, seed = _noise(args.torque_noise), _seed(args.seed)
    from ..atlas.calibration import calibrate
    from ..atlas.model import import_mujoco
    from ..atlas.robustness import perturb_upper_body
    from ..atlas.sim import AtlasBalance
    from ..identification import load_robot

    import_mujoco()
    robot = load_robot(args.urdf, args.stance)
    ab = AtlasBalance(robot=robot, stance=args.stance, posture=args.posture, lift=args.lift)
    progress = stderr_progress("calibrate", args.quiet)
    with perturb_upper_body(ab, mass_scale, com_scale):
        cal = calibrate(ab, torque_noise=noise, seed=seed, progress=progress)
    if args.out:
        cal.write(args.out)
    if args.plot:
        from ..output import atomic_path
        from ..plotting import close_figure
        from ..plotting.calibration_plots import plot_calibration

        with atomic_path(args.plot) as tmp:
            close_figure(plot_calibration(cal, tmp))
    out = cal.to_json()
    out["upper_body"] = {"mass_scale": mass_scale, "com_height_scale": com_scale}
    if args.json:
        print_json(out)
        return 0
    print(f"calibrated {args.urdf} on the {args.stance} foot, posture {args.posture}, swing leg lifted {args.lift:g} rad"
          + (f"; simulated upper body: mass x{mass_scale:g}, centre-of-mass height x{com_scale:g}"
             if (mass_scale, com_scale) != (1.0, 1.0) else ""))
    r = cal.residuals
    print(f"  {r['poses']} of {r['poses_tried']} static poses at rest (torque noise {noise:g} N m, seed {seed}); "
          f"fit rms ankle {r['static_ankle_rms']:.2f}, waist {r['static_waist_rms']:.2f} N m; "
          f"waist moves rms {r['moves_momentum_rms']:.3g} kg m^2/s")
    print(f"  {'':18s} {'fitted':>11s} {'std':>9s} {'URDF':>11s}")
    for k, est in cal.estimates.items():
        print(f"  {k:18s} {est.value:11.5g} {est.std:9.2g} {est.urdf:11.5g}")
    p = cal.params
    print(f"  written (gauge: {cal.GAUGE}):")
    print(f"    L1 {p.L1:.4f} m  m1 {p.m1:.3f} kg  Lc1 {p.Lc1:.4f} m  Ic1 {p.Ic1:.4f} kg m^2")
    print(f"    m2 {p.m2:.3f} kg  Lc2 {p.Lc2:.4f} m  Ic2 {p.Ic2:.4f} kg m^2")
    print(f"  took {cal.cpu_time:.1f} s of CPU")
    for k in ("out", "plot"):
        if getattr(args, k):
            print(f"  wrote {getattr(args, k)}")
    return 0
