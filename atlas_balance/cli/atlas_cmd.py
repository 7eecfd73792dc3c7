"""``atlas-balance atlas``: the whole robot on one foot in MuJoCo, balanced by back_bkx alone."""

from __future__ import annotations

from pathlib import Path

from ..controllers import get as get_controller, names
from ..identification import STANCES
from ..identification.reduce import SWING_LIFT
from .calibrate_cmd import add_upper_body_args, upper_body_from_args
from .common import (
    UsageError, add_controller_args, add_measurement_args, atomic_path, check_output, controller_from_args,
    duration_3d_arg, estimator_from_args, gains_from_args, lean_3d_arg, lean_bias_3d_arg, lift_arg, print_json, push_arg,
)


DEFAULT_LEAN = 0.01  # rad: recovered by sliding-pd on Atlas v5 (docs/atlas.md)


def register(sub) -> None:
    p = sub.add_parser("atlas", help="3D single-support balance of the URDF robot (MuJoCo)")
    p.add_argument("--urdf", required=True, metavar="PATH", help="robot description (URDF)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lean", type=lean_3d_arg, default=None, metavar="RAD",
                   help=f"initial lean from the balanced pose [rad] (+ = to the robot's left; default {DEFAULT_LEAN} "
                        "unless --push is given)")
    g.add_argument("--push", type=push_arg, default=None, metavar="N*S",
                   help="lateral impulse on the torso [N s] over 0.05 s (+ = toward the left)")
    p.add_argument("--duration", type=duration_3d_arg, default=6.0, metavar="S", help="simulated time [s] (default 6)")
    p.add_argument("--stance", default="right", metavar="right|left")
    p.add_argument("--posture", default="zero", metavar="zero|arms-down|FILE")
    p.add_argument("--lift", type=lift_arg, default=SWING_LIFT, metavar="RAD",
                   help=f"swing-leg lift (default {SWING_LIFT}, as identify's)")
    p.add_argument("--limits", action="store_true",
                   help="also find the largest recoverable lean and push (3D and acrobot, bisection)")
    p.add_argument("--robustness", action="store_true",
                   help="also find the largest recoverable lean toward each side with the lean measured from the "
                        "IMU under noise and bias, and with +-10 %% upper-body mass and COM height "
                        "(atlas_balance.atlas.robustness; a few minutes)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--out", metavar="FILE.npz", help="save the recorded run")
    p.add_argument("--plot", metavar="FILE.png", help="plot of the run")
    p.add_argument("--video", metavar="FILE.gif|FILE.mp4|FILE.png",
                   help="animation of the run (MuJoCo offscreen rendering when OpenGL/EGL works, "
                        "else a stick figure)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--lean-source", default="talus", metavar="talus|imu|ankle",
                   help="how the controller measures q1: the talus roll (default), the pelvis IMU or the stance "
                        "ankle angle with the foot flat, as the ROS node can (docs/ros2.md)")
    add_measurement_args(p, both_angles=False, lean_bias=lean_bias_3d_arg)
    p.add_argument("--params", metavar="FILE.toml|FILE.json",
                   help="the controller's model from this params file (identify --out, calibrate --out: its acrobot "
                        "parameters and [identification] posture_offset and waist_gravity_ff) instead of the URDF's "
                        "identification; the simulated robot stays the URDF's, and --lean is measured from the file's "
                        "balanced pose")
    add_upper_body_args(p, "the simulated robot changes, the controller keeps its model (the URDF's or --params)")
    add_controller_args(p, names(), robot=True)
    p.set_defaults(func=run)


def _video_target(path: str) -> tuple[Path, str]:
    """The file --video writes (an MP4 becomes a GIF without ffmpeg) and why it differs."""
    import shutil

    target = Path(path)
    if target.suffix.lower() == ".mp4" and shutil.which("ffmpeg") is None:
        return target.with_suffix(".gif"), "ffmpeg not found, wrote a GIF instead of MP4; "
    return target, ""


def _video(ab, frames, path: str) -> str:
    """MuJoCo offscreen rendering if an OpenGL context exists, else a stick figure."""
    from ..atlas.render import RenderUnavailable, render_run

    target, why = _video_target(path)
    try:
        with atomic_path(target) as tmp:
            note = render_run(ab, [(f[0], f[2]) for f in frames], tmp)
        return why + note.replace(str(tmp), str(target))
    except RenderUnavailable as exc:
        why += f"{exc}; "
    from ..plotting.atlas_plots import stick_animation

    with atomic_path(target) as tmp:
        note = stick_animation([(f[0], f[1]) for f in frames], list(ab.am.model.body_parentid), tmp)
    return why + note.replace(str(tmp), str(target))


def run(args) -> int:
    if ":" not in args.controller:
        get_controller(args.controller, names())
    gains = gains_from_args(args.controller, args)
    if args.stance not in STANCES:
        raise UsageError(f"--stance {args.stance!r}: unknown stance foot (choose right or left)")
    from ..atlas.sim import LEAN_SOURCES, check_measurement

    if args.lean_source not in LEAN_SOURCES:
        raise UsageError(f"--lean-source {args.lean_source!r} must be one of {', '.join(LEAN_SOURCES)}")
    measurement = {"lean_noise": args.lean_noise, "lean_rate_noise": args.lean_rate_noise,
                   "lean_bias": args.lean_bias, "seed": args.seed, "delay": args.delay}
    check_measurement(**measurement)
    measurement["estimator"] = estimator_from_args(args, robot=True)  # at AtlasBalance's control rate, before the robot is built
    # with neither --lean nor --push, a lean the robot recovers (from upright "balanced" would say nothing)
    lean = args.lean if args.lean is not None else (DEFAULT_LEAN if args.push is None else 0.0)
    push = args.push if args.push is not None else 0.0
    duration = args.duration
    check_output("--out", args.out, ".npz")
    check_output("--plot", args.plot, ".png")
    check_output("--video", args.video, ".gif", ".mp4", ".png")
    if args.video is not None and _video_target(args.video)[0] != Path(args.video):  # the GIF written instead
        check_output("--video", str(_video_target(args.video)[0]))
    mass_scale, com_scale = upper_body_from_args(args)
    model = None
    if args.params is not None:  # read (and so checked) before any work; AtlasBalance.use_params checks the rest
        from ..model.params import load_params, load_robot_terms

        if not args.params.strip():
            raise UsageError("--params is empty (give a params file)")
        model = (load_params(args.params), load_robot_terms(args.params))
    import os

    if args.video:
        os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering, if available
    from ..atlas.model import import_mujoco
    from ..atlas.sim import AtlasBalance, acrobot_prediction, recovery_limits
    from ..identification import load_robot

    from ..atlas.robustness import perturb_upper_body

    import_mujoco()
    robot = load_robot(args.urdf, args.stance)
    ab = AtlasBalance(robot=robot, stance=args.stance, posture=args.posture, lift=args.lift)
    if model is not None:
        ab.use_params(args.params)
    ctrl = controller_from_args(args, ab.params, names())[1] if ":" in args.controller else args.controller
    with perturb_upper_body(ab, mass_scale, com_scale):
        res = ab.run(ctrl, lean=lean, push=push, duration=duration, gains=gains,
                     record_frames=60 if args.video else 0, lean_source=args.lean_source, **measurement)
        summary = res.summary()
        frames = summary.pop("frames", None)
        summary["acrobot_prediction"] = acrobot_prediction(ab, ctrl, lean, push, duration, gains=gains)
        summary["identified_params"] = ab.params.to_dict()
        summary["controller_model"] = {"source": args.params if args.params is not None else "URDF identification",
                                       "params": ab.params.to_dict(), "posture_offset": ab.theta0,
                                       "waist_gravity_ff": ab.waist_gravity}
        summary["upper_body"] = {"mass_scale": mass_scale, "com_height_scale": com_scale}
        if args.limits:
            summary["limits"] = {
                "lean": recovery_limits(ab, ctrl, "lean", duration, gains=gains),
                "push": recovery_limits(ab, ctrl, "push", duration, gains=gains),
            }
        if args.robustness:
            from ..atlas.robustness import atlas_robustness
            from .common import stderr_progress

            summary["robustness"] = atlas_robustness(ab, ctrl, gains=gains,
                                                     progress=stderr_progress("robustness", args.quiet)).to_json()
    if args.out:
        with atomic_path(args.out) as tmp:
            res.save_npz(tmp, summary)
    if args.plot:
        from ..plotting import close_figure
        from ..plotting.atlas_plots import plot_atlas_run

        with atomic_path(args.plot) as tmp:
            close_figure(plot_atlas_run(res, tmp, summary["acrobot_prediction"], torque_limit=ab.am.waist_effort))
    if args.video:
        summary["video"] = _video(ab, frames, args.video)
    if args.json:
        print_json(summary)
        return 0
    s = summary
    a = s["acrobot_prediction"]
    print(f"{args.controller} on the {args.stance} foot, lean {lean:+.4f} rad, push {push:+.2f} N s, {duration:g} s")
    if args.params is not None or (mass_scale, com_scale) != (1.0, 1.0):
        print(f"  controller's model: {s['controller_model']['source']}; simulated upper body: mass x{mass_scale:g}, "
              f"centre-of-mass height x{com_scale:g}")
    print(f"  3D       status {s['status']} ({s['message']})")
    print(f"  acrobot  status {a['status']}")
    print(f"  max |back_bkx| {s['max_abs_back_bkx']:.4f} rad (limit {s['waist_limits'][1]:.4f}), "
          f"acrobot max |q2| {a['max_abs_q2']:.4f}")
    print(f"  max |back torque| {s['max_abs_back_torque']:.1f} N m, acrobot {a['max_abs_tau2']:.1f}")
    print(f"  max |ankle torque| {s['max_abs_ankle_torque']:.3g} N m")
    print(f"  real-time factor {s['real_time_factor']:.1f}")
    if args.limits:
        for kind in ("lean", "push"):
            lim = s["limits"][kind]
            print(f"  largest recoverable {kind} [{lim['unit']}]: 3D left {lim['3d_left']:.4g} right "
                  f"{lim['3d_right']:.4g}; acrobot left {lim['acrobot_left']:.4g} right {lim['acrobot_right']:.4g}")
    if args.robustness:
        rob = s["robustness"]
        print(f"  largest recoverable lean [rad] under sensor and model errors (resolution {rob['resolution']:.2g}; "
              "the lean measured from the IMU):")
        for row in rob["cases"]:
            print(f"    {row['name']:32s} left {row['left']:.4f}  right {row['right']:.4f}")
    for k in ("out", "plot"):
        if getattr(args, k):
            print(f"  wrote {getattr(args, k)}")
    if args.video:
        print(f"  {summary['video']}")
    return 0
