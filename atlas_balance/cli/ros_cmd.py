"""``atlas-balance ros controller|sim|demo``: the balance controller as a ROS 2 node, the
simulators as ROS 2 nodes, and both closing the loop over a real DDS bus (docs/ros2.md).

Everything is checked before rclpy starts (exit 2, one line); without the ROS 2 wheels the
command exits 2 with the install line."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys

from ..controllers import get as get_controller, names
from ..identification import STANCES
from ..identification.reduce import SWING_LIFT
from ..model.limits import planning_limits
from .. import rules
from ..ros.logic import COMMAND_INTERFACES, PAIR_TOLERANCE
from .common import (
    UsageError, add_controller_args, atomic_path, check_output, controller_from_args, duration_3d_arg,
    estimator_from_args, gain_flag, gains_from_args, lean_3d_arg, lift_arg, number_in, numbers, positive_at_most,
    positive_float, print_json, push_arg,
    whole_number,
)

LEAN_SOURCES = ("imu", "ankle")
COMMAND_INTERFACE_HELP = ("what back_bkx's ros2_control controller takes: pd (default: position, velocity, effort, "
                          "stiffness, damping for a MultiInterfaceForwardCommandController), effort (one torque for a "
                          "JointGroupEffortController: the PD servo computed in the node) or position (one set-point "
                          "for a JointGroupPositionController); docs/ros2.md")
STATE_QOS_NAMES = ("reliable", "best-effort")  # ros.sim_node.STATE_QOS's (that module imports rclpy)
DEMO_LEAN = {"acrobot": 0.02, "atlas": 0.01}  # rad: recovered by sliding-pd also with a few ms of delay (docs/ros2.md)


def register(sub) -> None:
    p = sub.add_parser("ros", help="the controller and the simulators as ROS 2 nodes (docs/ros2.md)")
    rs = p.add_subparsers(dest="ros_command", metavar="NODE", parser_class=type(p))

    c = rs.add_parser("controller", help="the balance controller node (lifecycle; /joint_states + /imu/data -> "
                                         "/back_bkx_controller/commands)")
    c.add_argument("--params", required=True, metavar="FILE|seed-example",
                   help="acrobot parameters (from identify: also the posture, posture offset and waist feed-forward)")
    c.add_argument("--stance", default=None, metavar="right|left", help="stance foot (default: the params file's)")
    c.add_argument("--lean-source", default="imu", metavar="imu|ankle",
                   help="q1 from the pelvis IMU (default) or the stance ankle angle with the foot flat")
    c.add_argument("--rate", type=positive_at_most(10000, "Hz"), default=None, metavar="HZ",
                   help="command on a timer at this rate (default: once per state received)")
    c.add_argument("--period", type=positive_at_most(1, "s"), default=None, metavar="S",
                   help="the control period the controller is reset with (default: from the first two state stamps)")
    c.add_argument("--timeout", type=positive_at_most(10, "s"), default=0.02, metavar="S",
                   help="watchdog: hold when no fresh state for this long, steady clock (default 0.02)")
    c.add_argument("--max-age", type=positive_float, default=None, metavar="S",
                   help="a state older than this (node clock) is stale (default: the timeout)")
    c.add_argument("--pair-tolerance", type=number_in(0, 1, unit="s"), default=PAIR_TOLERANCE, metavar="S",
                   help=f"joint_states and imu stamps this close make a pair (default {PAIR_TOLERANCE:g}: separate "
                        "drivers on one clock)")
    c.add_argument("--hold-damping", type=number_in(0, 1e9), default=None, metavar="NMS/RAD",
                   help="damping of a hold (default: the PD servo damping of the robot's default sliding-pd gains)")
    c.add_argument("--use-sim-time", action="store_true", help="the node clock is /clock")
    c.add_argument("--inactive", action="store_true",
                   help="stay inactive (configured, commanding nothing) until a lifecycle manager "
                        "activates the node")
    c.add_argument("--no-feed-forward", action="store_true",
                   help="leave out the params file's waist gravity feed-forward")
    c.add_argument("--duration", type=positive_float, default=None, metavar="S",
                   help="stop after this long (default: run until stopped)")
    c.add_argument("--io", default="waitset", metavar="waitset|executor",
                   help="how the states are waited for: rclpy's wait set alone (default, fastest) or rclpy's "
                        "executor (benchmarks/bench_ros.py)")
    _interface_args(c)
    c.add_argument("--joint-states-topic", default="joint_states", metavar="TOPIC",
                   help="relative names are in the node's namespace (default joint_states)")
    c.add_argument("--imu-topic", default="imu/data", metavar="TOPIC", help="(default imu/data)")
    c.add_argument("--command-topic", default="back_bkx_controller/commands", metavar="TOPIC",
                   help="(default back_bkx_controller/commands)")
    add_controller_args(c, names(), robot=True)
    c.epilog = ("ROS arguments follow --ros-args, as for any ROS 2 node: -p NAME:=VALUE (every flag above and every "
                "gain is a parameter; -p overrides the flag), --params-file FILE.yaml, -r __ns:=/robot1, "
                "-r joint_states:=/other (docs/ros2.md)")
    c.set_defaults(func=run_controller_cmd, takes_ros_args=True)

    s = rs.add_parser("sim", help="the 3D MuJoCo Atlas (--urdf) or the acrobot (--params) as a ROS 2 node")
    src = s.add_mutually_exclusive_group(required=True)
    src.add_argument("--urdf", metavar="PATH", help="robot description: the 3D MuJoCo model of `atlas-balance atlas`")
    src.add_argument("--params", metavar="FILE|seed-example", help="the acrobot plant instead")
    _sim_args(s)
    s.add_argument("--json", action="store_true", help="print the run's report as one JSON object")
    s.epilog = "ROS arguments follow --ros-args (-r __ns:=/robot1, remaps), as for any ROS 2 node"
    s.set_defaults(func=run_sim_cmd, takes_ros_args=True)

    d = rs.add_parser("demo", help="controller and simulator as two processes on their own ROS domain: recover a lean")
    d.add_argument("--urdf", metavar="PATH", help="the 3D Atlas (default: the note's example acrobot)")
    d.add_argument("--params", metavar="FILE|seed-example", default=None,
                   help="the acrobot's parameters (without --urdf; default seed-example)")
    _sim_args(d)
    d.add_argument("--lean-source", default="imu", metavar="imu|ankle")
    d.add_argument("--domain-id", type=whole_number(0, 200), default=None, metavar="N",
                   help="ROS domain (default: a random one in 1..200)")
    d.add_argument("--timeout", type=positive_at_most(10, "s"), default=None, metavar="S",
                   help="the controller's watchdog timeout (default 0.02 s; 1 s with --lockstep, where sim time "
                        "stops while the simulator waits)")
    d.add_argument("--json", action="store_true", help="print the report as one JSON object")
    add_controller_args(d, names(), robot=True)
    d.set_defaults(func=run_demo_cmd)
    p.set_defaults(func=lambda args: _no_node(p))


def _sim_args(s) -> None:
    g = s.add_mutually_exclusive_group()
    g.add_argument("--lean", type=lean_3d_arg, default=None, metavar="RAD",
                   help="initial lean [rad] (+ = left; default 0.02 on the acrobot, 0.01 on the Atlas)")
    g.add_argument("--push", type=push_arg, default=None, metavar="N*S",
                   help="lateral impulse on the torso [N s] (3D only)")
    s.add_argument("--duration", type=duration_3d_arg, default=4.0, metavar="S", help="simulated time [s] (default 4)")
    s.add_argument("--lockstep", action="store_true",
                   help="wait for the command answering each state (deterministic, sim time)")
    s.add_argument("--resend", type=positive_float, default=0.1, metavar="S",
                   help="lockstep: re-publish a state whose answer has not come within this long (default 0.1)")
    s.add_argument("--stance", default="right", metavar="right|left")
    s.add_argument("--posture", default="zero", metavar="zero|arms-down|FILE")
    s.add_argument("--lift", type=lift_arg, default=SWING_LIFT, metavar="RAD")
    s.add_argument("--out", metavar="FILE.npz", help="save the simulated trajectory (t, q, qd)")
    _interface_args(s)
    s.add_argument("--state-qos", default="reliable", metavar="reliable|best-effort",
                   help="the QoS of joint_states, imu/data and pelvis_pose (default reliable, as /joint_states in "
                        "ROS: robot_state_publisher and RViz subscribe reliable; the controller takes either)")
    s.add_argument("--io", default="waitset", metavar="waitset|executor",
                   help="how commands are waited for (and, in demo, the controller's states; executor: rclpy's "
                        "plain executors everywhere)")


def _interface_args(p) -> None:
    p.add_argument("--command-interface", default="pd", metavar="|".join(COMMAND_INTERFACES),
                   help=COMMAND_INTERFACE_HELP)
    p.add_argument("--position-gains", type=numbers(2, rules.NON_NEGATIVE), default=None, metavar="KP,KV",
                   help="with --command-interface position: the joint's own position servo, stiffness [N m/rad] and "
                        "damping [N m s/rad] (default: the robot's default sliding-pd kp and kv)")


def position_gains(args, params) -> tuple[float, float]:
    """--position-gains, checked (only with --command-interface position, stiffness > 0), or the
    default (:func:`default_position_gains`)."""
    if args.position_gains is None:
        return default_position_gains(params)
    if args.command_interface != "position":
        raise UsageError("--position-gains is the position servo's: give it with --command-interface position")
    kp, kv = args.position_gains
    if not kp > 0:
        raise UsageError(f"--position-gains {kp:g},{kv:g}: the stiffness must be > 0 (the set-point moves the joint "
                         "through it)")
    return float(kp), float(kv)


def _no_node(p) -> int:
    p.print_help()
    return 2


def _controller(args, params, terms=None):
    if ":" not in args.controller:
        get_controller(args.controller, names())
    return controller_from_args(args, params, names(), limits=None if terms is None else planning_limits(terms))


def behind_estimator(args, ctrl, params):
    """The controller behind the state estimator when --estimator resolves to kf (auto: a robot's
    sensors, so kf), with the whole robot's filter settings (estimation.ROBOT)."""
    if estimator_from_args(args, robot=True) != "kf":
        return ctrl
    from ..estimation import ROBOT, Estimated

    return Estimated(ctrl, params, ROBOT)


# ------------------------------------------------------------------ controller


def controller_setup(args):
    """Everything the controller node needs, checked (UsageError) before rclpy starts."""
    from ..model.params import load_params, load_robot_terms
    from ..ros.logic import ControllerConfig

    if args.lean_source not in LEAN_SOURCES:
        raise UsageError(f"--lean-source {args.lean_source!r} must be imu or ankle")
    if args.io not in ("waitset", "executor"):
        raise UsageError(f"--io {args.io!r} must be waitset or executor")
    _check_interface(args.command_interface)
    rate, period, timeout, max_age = args.rate, args.period, args.timeout, args.max_age
    if rate is not None and period is not None:
        raise UsageError("--period is the timer's period with --rate: give one of them")
    tol, duration = args.pair_tolerance, args.duration
    params = load_params(args.params)
    terms = load_robot_terms(args.params)
    if args.stance is not None:
        if args.stance not in STANCES:
            raise UsageError(f"--stance {args.stance!r}: unknown stance foot (choose right or left)")
        if args.stance != terms.stance and args.params not in ("seed-example", "seed_example", "seed"):
            raise UsageError(f"--stance {args.stance!r} differs from the params file's stance {terms.stance!r} "
                             "(identify the robot on that foot)")
        from dataclasses import replace

        terms = replace(terms, stance=args.stance)
    name, ctrl = _controller(args, params, terms)
    ctrl = behind_estimator(args, ctrl, params)
    if args.hold_damping is not None:
        hold_damping = args.hold_damping
    else:
        hold_damping = float(get_controller("sliding-pd").default_gains(params)["kv"])
    pos_gains = position_gains(args, params)
    for flag, topic in (("--joint-states-topic", args.joint_states_topic), ("--imu-topic", args.imu_topic),
                        ("--command-topic", args.command_topic)):
        _check_topic(flag, topic)
    cfg = ControllerConfig(lean_source=args.lean_source, rate=rate, period=period, timeout=timeout, max_age=max_age,
                           pair_tolerance=tol, hold_damping=hold_damping, use_sim_time=args.use_sim_time,
                           inactive=args.inactive, duration=duration, joint_states_topic=args.joint_states_topic,
                           imu_topic=args.imu_topic, command_topic=args.command_topic,
                           feed_forward=not args.no_feed_forward, command_interface=args.command_interface,
                           position_stiffness=pos_gains[0], position_damping=pos_gains[1])
    return ctrl, params, terms, cfg, name


def live_gains(args, params, terms):
    """(remake, gains) for the node's gain parameters: the running controller's gains (the
    robot's defaults, the run's planning limits, the gain flags) and how to build the controller
    anew with a full set of them, behind the estimator as at start. (None, {}) for a
    ``module:factory`` controller: its gains are its own."""
    if ":" in args.controller:
        return None, {}
    from ..ros.parameters import gain_values

    spec = get_controller(args.controller, names())
    limits = planning_limits(terms)
    gains = gain_values(spec, params, limits, gains_from_args(args.controller, args))

    def remake(g: dict):
        return behind_estimator(args, spec.make(params, limits=limits, **g), params)

    return remake, gains


def _check_interface(interface):
    if interface not in COMMAND_INTERFACES:
        raise UsageError(f"--command-interface {interface!r} must be one of {', '.join(COMMAND_INTERFACES)}")


def _check_topic(flag, topic):
    from ..ros.parameters import TOPIC

    if not TOPIC.fullmatch(topic or ""):
        raise UsageError(f"{flag} {topic!r} is not a ROS topic name")


def run_controller_cmd(args) -> int:
    from ..ros import ensure_ros_environment

    setup = controller_setup(args)
    remake, gains = live_gains(args, setup[1], setup[2])
    info = {"controller": (setup[4], "the controller running (--controller)"),
            "estimator": (estimator_from_args(args, robot=True), "the state estimator (--estimator)"),
            "params_file": (args.params, "the acrobot parameters and robot terms (--params)"),
            "stance": (setup[2].stance, "the stance foot (--stance)")}
    ensure_ros_environment()
    from ..ros.controller_node import run_controller

    # a bad ROS argument or parameter override: ParameterRefused, an input error (exit 2, one line)
    totals = run_controller(*setup, io=args.io, ros_args=getattr(args, "ros_args", []), remake=remake,
                            gains=gains, info=info)
    print_json({"controller": setup[4], **totals})
    return 0


# ------------------------------------------------------------------ simulator


def sim_setup(args):
    """(plant factory, duration, lockstep, resend) with every flag checked."""
    if args.stance not in STANCES:
        raise UsageError(f"--stance {args.stance!r}: unknown stance foot (choose right or left)")
    if args.io not in ("waitset", "executor"):
        raise UsageError(f"--io {args.io!r} must be waitset or executor")
    _check_interface(args.command_interface)
    if args.position_gains is not None:
        position_gains(args, None)  # checked here; the default needs the plant's parameters
    if args.state_qos not in STATE_QOS_NAMES:
        raise UsageError(f"--state-qos {args.state_qos!r} must be {' or '.join(STATE_QOS_NAMES)}")
    duration, resend, push = args.duration, args.resend, args.push
    check_output("--out", args.out, ".npz")
    urdf = getattr(args, "urdf", None)
    kind = "atlas" if urdf else "acrobot"
    lean = args.lean
    if lean is None:
        lean = 0.0 if push is not None else DEMO_LEAN[kind]
    if urdf:
        from ..atlas.model import import_mujoco
        from ..identification import load_urdf

        import_mujoco()
        robot = load_urdf(urdf)

        def make():
            from ..atlas.sim import AtlasBalance
            from ..ros.plants import AtlasPlant

            ab = AtlasBalance(robot=robot, stance=args.stance, posture=args.posture, lift=args.lift)
            return AtlasPlant(ab, lean=lean, push=push or 0.0)
    else:
        if push is not None:
            raise UsageError("--push needs the 3D Atlas (--urdf); give the acrobot a --lean")
        from ..model.params import load_params, load_robot_terms
        from ..ros.plants import AcrobotPlant, acrobot_options

        spec = getattr(args, "params", None) or "seed-example"
        params, terms = load_params(spec), load_robot_terms(spec)

        def make():
            return AcrobotPlant(params, terms, (lean, 0.0, 0.0, 0.0), acrobot_options(params, terms))
    return make, duration, args.lockstep, resend, lean, push or 0.0


def default_position_gains(params) -> tuple[float, float]:
    """The simulated joint's position servo (--command-interface position): the stiffness and
    damping of the robot's default sliding-pd gains, the servo the controller's model assumes."""
    g = get_controller("sliding-pd").default_gains(params)
    return float(g["kp"]), float(g["kv"])


def robot_description(args) -> str | None:
    """The URDF text the simulator publishes on robot_description (the 3D Atlas; None for the
    acrobot, which has no URDF)."""
    urdf = getattr(args, "urdf", None)
    if not urdf:
        return None
    with open(urdf, encoding="utf-8") as f:
        return f.read()


def _save_run(path, summary, traj):
    import json

    import numpy as np

    from ..output import json_clean

    with atomic_path(path) as tmp:
        np.savez(tmp, t=traj[:, 0], q=traj[:, 1:3], qd=traj[:, 3:5],
                 header=np.array(json.dumps(json_clean({"format": "atlas-balance ros sim run v1", **summary}))))


def run_sim_cmd(args) -> int:
    from ..ros import ensure_ros_environment

    make, duration, lockstep, resend, lean, push = sim_setup(args)
    ensure_ros_environment()
    from ..ros.sim_node import NoAnswer, run_sim

    plant = make()
    try:
        summary = run_sim(plant, duration, lockstep, resend=resend, after=0.3, io=args.io,
                          ros_args=getattr(args, "ros_args", []), state_qos=args.state_qos,
                          description=robot_description(args), command_interface=args.command_interface,
                          position_gains=position_gains(args, plant.params))
    except NoAnswer as exc:
        raise UsageError(f"the controller did not answer: {exc}") from None
    summary.update({"lean": lean, "push": push, "plant": type(plant).__name__})
    if args.out:
        _save_run(args.out, summary, plant.trajectory())
    if args.json:
        print_json(summary)
    else:
        _print_report(summary)
    return 0


def _print_report(s) -> None:
    lat = s["latency_ms"]
    print(f"{s['plant']} over ROS 2 ({s['mode']}): status {s['status']} ({s['message']}) after {s['duration']:.3f} s")
    print(f"  max |q1| {s['max_abs_q1']:.4f} rad, max |q2| {s['max_abs_q2']:.4f} rad, "
          f"max |back_bkx torque| {s['max_abs_back_torque']:.1f} N m")
    print(f"  states sent {s['states_sent']} (resent {s['states_resent']}), commands received "
          f"{s['commands_received']} ({s['holds_received']} holds), missed periods {s['missed_periods']}")
    print(f"  latency state -> command: p50 {lat['p50']:.3f} ms, p99 {lat['p99']:.3f} ms, max {lat['max']:.3f} ms; "
          f"loop {s['rate_hz']:.0f} Hz")


# ------------------------------------------------------------------ demo


def run_demo_cmd(args) -> int:
    from ..ros import ensure_ros_environment, isolated_environment

    if args.urdf and args.params:
        raise UsageError("--params is the acrobot's; with --urdf the parameters are identified from the URDF")
    if args.lean_source not in LEAN_SOURCES:
        raise UsageError(f"--lean-source {args.lean_source!r} must be imu or ankle")
    sim_setup(args)  # every simulator flag checked here, before any process starts
    timeout = args.timeout
    gains = gains_from_args(args.controller, args)
    if ":" not in args.controller:
        get_controller(args.controller, names())
    ensure_ros_environment()
    import tempfile

    domain = args.domain_id if args.domain_id is not None else random.randint(1, 200)
    env = isolated_environment(domain)
    py = [sys.executable, "-m", "atlas_balance", "ros"]
    with tempfile.TemporaryDirectory(prefix="atlas-balance-ros-") as tmp:
        if args.urdf:
            params_file = os.path.join(tmp, "params.toml")
            _identify_to(args, params_file)
        else:
            params_file = args.params or "seed-example"
        ctrl_cmd = py + ["controller", "--params", params_file, "--controller", args.controller,
                         "--lean-source", args.lean_source, "--use-sim-time", "--period", "0.001",
                         "--io", args.io, "--estimator", args.estimator, "--command-interface", args.command_interface]
        if timeout is not None:
            ctrl_cmd += ["--timeout", str(timeout)]
        elif args.lockstep:
            ctrl_cmd += ["--timeout", "1.0"]  # sim time stops while the simulator waits: no hold meanwhile
        for k, v in gains.items():
            ctrl_cmd += [f"{gain_flag(k)}={','.join(map(str, v)) if isinstance(v, tuple) else v}"]
        sim_cmd = py + ["sim", "--json", "--duration", repr(args.duration), "--resend", repr(args.resend),
                        "--io", args.io, "--state-qos", args.state_qos, "--command-interface", args.command_interface]
        if args.position_gains is not None:
            gains = ["--position-gains", ",".join(map(repr, args.position_gains))]
            sim_cmd += gains
            ctrl_cmd += gains
        sim_cmd += ["--urdf", args.urdf, "--stance", args.stance, "--posture", args.posture, "--lift", str(args.lift)] \
            if args.urdf else ["--params", params_file]
        for flag in ("lean", "push", "out"):
            if getattr(args, flag) is not None:
                sim_cmd += [f"--{flag}={getattr(args, flag)}"]
        if args.lockstep:
            sim_cmd.append("--lockstep")
        report = run_pair(ctrl_cmd, sim_cmd, env)
    report["domain_id"] = domain
    report["controller"] = args.controller
    if args.json:
        print_json(report)
    else:
        _print_report(report)
        print(f"  ROS domain {domain}, controller {args.controller}; controller exit {report['controller_exit']}")
    return 0 if report.get("status") else 2


def _identify_to(args, path) -> None:
    from ..identification import identify, load_urdf
    from .identify_cmd import params_file_text

    ident = identify(load_urdf(args.urdf), args.stance, args.posture, args.lift)
    with open(path, "w") as f:
        f.write(params_file_text(ident, ".toml"))


def run_pair(ctrl_cmd, sim_cmd, env, timeout: float = 600.0) -> dict:
    """Start the controller, then the simulator; when the simulator ends stop the controller
    (SIGTERM, its orderly stop: exit 143); the simulator's JSON report with the exit codes."""
    import json

    ctrl = subprocess.Popen(ctrl_cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        sim = subprocess.run(sim_cmd, env=env, capture_output=True, text=True, timeout=timeout)
    finally:
        if ctrl.poll() is None:
            ctrl.send_signal(signal.SIGTERM)
        try:
            c_out, c_err = ctrl.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            ctrl.kill()
            c_out, c_err = ctrl.communicate()
    if sim.returncode != 0:
        line = (sim.stderr.strip().splitlines() or ["(no message)"])[-1]
        cline = (c_err.strip().splitlines() or [""])[-1]
        raise UsageError(f"the simulator failed (exit {sim.returncode}): {line}"
                         + (f"; controller: {cline}" if cline else ""))
    report = json.loads(sim.stdout)
    report["controller_exit"] = ctrl.returncode
    mark = "atlas-balance ros controller totals: "
    totals = [ln[len(mark):] for ln in c_err.splitlines() if ln.startswith(mark)]
    if totals:
        t = json.loads(totals[-1])
        report["controller_totals"] = t
        report["controller_cpu_ms_per_command"] = t["cpu_s"] / max(1, t["commands"] + t["holds"]) * 1e3
    c_err = "\n".join(ln for ln in c_err.splitlines() if not ln.startswith(mark))
    report["controller_log_tail"] = [ln for ln in c_err.strip().splitlines() if ln][-3:]
    return report
