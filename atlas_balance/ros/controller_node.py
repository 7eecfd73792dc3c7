"""The controller node (rclpy): a thin shell over atlas_balance.ros.logic and identification.mapping.

Lifecycle node ``atlas_balance_controller``: subscriptions to /joint_states and /imu/data
(best-effort, keep-last 1), a lifecycle publisher of /back_bkx_controller/commands (reliable,
keep-last 1), commanding nothing until active. Each accepted (paired, validated, fresh) state
is answered once (event-driven) or the latest one on a timer (``rate``); the watchdog timer runs
on the steady clock and publishes holds; a steady 1 Hz timer logs rate, latency and status.

Every command carries, in ``layout.dim[0].label``, the stamp of the state it answers
(``stamp=SEC.NANOSEC``, or ``hold`` for a hold): ros2_control's forward command controller reads
only ``data``; the simulator uses the label to pair commands with states (lockstep, latency).
"""

from __future__ import annotations

import json
import math
import sys
import time
import numpy as np

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as Clock_
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ..identification.mapping import WaistCommand, hold_command, waist_command
from ..model.kernels import N_CMD, guard_command, plant_vector
from ..model.params import AcrobotParams, RobotTerms
from . import logic as L
from .logic import ControllerConfig
from .fastio import SubscriptionWaiter

STATE_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=1)
COMMAND_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1)
NODE_NAME = "atlas_balance_controller"
STOP_ACK = 0.5  # s the last hold waits for its acknowledgement (stop_with_hold)


def stamp_label(stamp: int | None) -> str:
    if stamp is None:
        return "hold"
    return f"stamp={stamp // L.NS}.{stamp % L.NS:09d}"


def parse_label(label: str) -> int | None:
    if not label.startswith("stamp="):
        return None
    sec, _, ns = label[6:].partition(".")
    return int(sec) * L.NS + int(ns)


class ControllerNode(LifecycleNode):
    def __init__(self, controller, params: AcrobotParams, terms: RobotTerms, cfg: ControllerConfig, name: str):
        # use_sim_time is honoured by this node's own /clock subscription on the hot path (see
        # on_configure), not by rclpy's TimeSource, whose executor wake-up per clock message costs
        # ~0.4 ms of CPU at 1 kHz (benchmarks/bench_ros.py); the parameter says which clock is used
        super().__init__(NODE_NAME, start_parameter_services=True)
        self.declare_parameter("sim_time", cfg.use_sim_time)
        self.ctrl, self.terms, self.cfg, self.ctrl_name = controller, terms, cfg, name
        for pname, value in (("joint_states_topic", cfg.joint_states_topic), ("imu_topic", cfg.imu_topic),
                             ("command_topic", cfg.command_topic), ("timeout", cfg.timeout),
                             ("lean_source", cfg.lean_source), ("hold_damping", cfg.hold_damping)):
            self.declare_parameter(pname, value)
        self.plant = plant_vector(params, tau_max=terms.waist_effort)
        self.cmdv, self.last = np.zeros(N_CMD), np.zeros(N_CMD)
        self.pairer = L.StampPairer(int(round(cfg.pair_tolerance * L.NS)), need_imu=cfg.lean_source == "imu")
        self.watchdog = L.Watchdog(cfg.timeout)
        self.max_age = cfg.max_age if cfg.max_age is not None else cfg.timeout
        self.stats = L.LoopStats()
        self.totals = {"commands": 0, "holds": 0, "states": 0, "rejected": 0, "resets": 0, "catch_up": 0,
                       "ignored": 0}
        self.last_paired = time.monotonic()  # steady time of the last pair (or of one stream alone)
        self.last_done = -1
        self.active = False
        self.armed = False
        self.period_stamps: list[int] = []  # the first stamps, for the period (no --period)
        self.period = cfg.period if cfg.rate is None else 1.0 / cfg.rate
        self.last_used = -1
        self.last_bkx = math.nan
        self.pending = None  # latest pair (timer mode)
        self.arrival = 0.0
        self.last_state = None
        self.last_cmd: WaistCommand | None = None
        self.warned: dict[str, float] = {}
        self.t_report = time.monotonic()
        self.pub = None
        self.io = None
        self.hot = []
        self.sim_ns = 0

    # --- lifecycle ------------------------------------------------------------------
    def on_configure(self, state) -> TransitionCallbackReturn:
        """The hot path lives on a plain node of its own (``io``: the two state subscriptions and
        the command publisher, nothing else), so it can be waited on apart from this node's
        services (fastio); what it publishes is gated by this node's lifecycle state."""
        c = self.cfg
        self.io = rclpy.create_node(NODE_NAME + "_io", context=self.context, start_parameter_services=False,
                                    enable_rosout=False)
        self.pub = self.io.create_publisher(Float64MultiArray, c.command_topic, COMMAND_QOS)
        self.hot = [self.io.create_subscription(JointState, c.joint_states_topic, self.on_joints, STATE_QOS)]
        if c.lean_source == "imu":
            self.hot.append(self.io.create_subscription(Imu, c.imu_topic, self.on_imu, STATE_QOS))
        if c.use_sim_time:
            self.hot.append(self.io.create_subscription(Clock_, "/clock", self.on_clock, STATE_QOS))
        return TransitionCallbackReturn.SUCCESS

    def on_clock(self, msg) -> None:
        self.sim_ns = L.stamp_ns(msg.clock.sec, msg.clock.nanosec)

    def on_activate(self, state) -> TransitionCallbackReturn:
        self.active = True
        self.armed = False
        self.get_logger().info(f"active: {self.ctrl_name}, lean source {self.cfg.lean_source}, "
                               + (f"timer {self.cfg.rate:g} Hz" if self.cfg.rate else "event-driven"))
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.stop_with_hold("deactivated")
        return super().on_deactivate(state)

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self.stop_with_hold("shutting down")
        return TransitionCallbackReturn.SUCCESS

    def stop_with_hold(self, reason: str) -> None:
        """The last word of an active node: one hold (the measured back_bkx, damping only, as the
        watchdog's), then nothing: a forward command controller keeps applying the last command
        it got, so it must not be a full command. Waits up to STOP_ACK s for the subscribers to
        acknowledge it (reliable QoS), so a process that exits right after still delivers it."""
        if not self.active:
            return
        self.active = False
        if self.pub is None or not math.isfinite(self.last_bkx):
            return  # nothing measured, nothing commanded: the robot's own hold is in force
        self._publish(hold_command(self.last_bkx, self.cfg.hold_damping, self.terms), None)
        self.totals["holds"] += 1
        self.get_logger().info(f"{reason}: holding back_bkx at {self.last_bkx:+.4f} rad, no more commands")
        try:
            self.pub.wait_for_all_acked(Duration(seconds=STOP_ACK))
        except Exception:  # the context is going away under it
            pass

    def warm_up(self) -> None:
        """Run the control path a few periods on the balanced pose before the node goes active, so
        numba compiles (or loads) the controller's and the filter's kernels now and the first
        state is answered in a period, not in the second a first compile takes (a robot falls
        meanwhile). The controller is reset again on the first real state; nothing is published."""
        dt = self.period or 1e-3
        q, qd = (0.0, 0.0), (0.0, 0.0)
        cmdv, last = np.zeros(N_CMD), np.zeros(N_CMD)
        self.ctrl.reset(0.0, q, qd, dt)
        for i in range(3):
            self.ctrl(i * dt, q, qd).to_vector(cmdv)
            guard_command(self.plant, cmdv, last)

    # --- inputs ---------------------------------------------------------------------
    def _now_ns(self) -> int:
        """The node's time: /clock with use_sim_time (0 before the first), else the system clock."""
        return self.sim_ns if self.cfg.use_sim_time else time.time_ns()

    def _reject(self, reason: str) -> None:
        self.watchdog.rejected(reason)
        self.stats.rejected += 1
        self.totals["rejected"] += 1
        self._hold(reason)

    def on_joints(self, msg: JointState) -> None:
        self.arrival = time.monotonic()
        stamp = L.stamp_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
        if not L.needs_joints(self.terms, msg.name):  # another publisher's joints (an arm, a hand)
            self.totals["ignored"] += 1
            return
        try:
            s = L.joint_sample(self.terms, stamp, msg.name, msg.position, msg.velocity)
        except L.Rejected as exc:
            names = list(msg.name)
            if "back_bkx" in names and len(msg.position) == len(names):
                v = msg.position[names.index("back_bkx")]
                if math.isfinite(v):
                    self.last_bkx = float(v)
            return self._reject(exc.reason)
        self.last_bkx = s.bkx
        if self._stamp_ok(stamp):
            self._offer(self.pairer.add_joints(s))

    def on_imu(self, msg: Imu) -> None:
        self.arrival = time.monotonic()
        stamp = L.stamp_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
        o, w = msg.orientation, msg.angular_velocity
        try:
            s = L.imu_sample(stamp, (o.w, o.x, o.y, o.z), (w.x, w.y, w.z))
        except L.Rejected as exc:
            return self._reject(exc.reason)
        if self._stamp_ok(stamp):
            self._offer(self.pairer.add_imu(s))

    def _stamp_ok(self, stamp: int) -> bool:
        """Fresh: pair it. A repeat of the state answered last: the same answer again. Stale: hold."""
        why = L.stamp_check(stamp, self._now_ns(), self.max_age, self.last_used,
                            None if self.cfg.use_sim_time else self.max_age)
        if why is None:
            return True
        if why == L.REPEAT:  # a re-sent state (its answer lost): alive, and answered the same way
            if self.last_cmd is not None and self.active:
                self.watchdog.fresh(time.monotonic())
                self._publish(self.last_cmd, stamp)
            elif self.period is None and self.active:  # a lockstep simulator waits: no second stamp comes
                self._warn("lockstep", "the same state stamp is re-sent while the control period is measured from "
                                       "the stamps (a lockstep simulator waits for an answer): declare --period")
        else:
            hint = L.clock_hint(stamp, self.cfg.use_sim_time)
            if hint:
                self._warn("clock", hint)
            self._reject(why)
        return False

    def _offer(self, pair) -> None:
        now = time.monotonic()
        if pair is None:
            # both streams flowing and nothing paired for a timeout: say what to set
            if self.pairer.joints is not None and self.pairer.imu is not None:
                if now - self.last_paired > self.cfg.timeout:
                    self._warn("pairing", f"/joint_states and /imu/data stamps are {abs(self.pairer.drift) / 1e6:.3f} "
                                          f"ms apart, more than --pair-tolerance {self.cfg.pair_tolerance * 1e3:g} ms: "
                                          "no state is paired; set --pair-tolerance to at least that")
            else:
                self.last_paired = now
            return
        self.last_paired = now
        joints, imu = pair
        stamp = max(joints.stamp, imu.stamp) if imu is not None else joints.stamp
        try:
            x = L.measured_state(self.terms, joints, imu, self.cfg.lean_source)
        except L.Rejected as exc:
            return self._reject(exc.reason)
        self.watchdog.fresh(time.monotonic())
        self.stats.states += 1
        self.totals["states"] += 1
        if self.cfg.rate is None:
            self._control(stamp, x)
        else:
            self.pending = (stamp, x)

    def on_timer(self) -> None:
        if self.pending is not None:
            stamp, x = self.pending
            self.pending = None
            self._control(stamp, x)

    # --- outputs --------------------------------------------------------------------
    def _publish(self, cmd: WaistCommand, stamp: int | None) -> None:
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=stamp_label(stamp), size=5, stride=5)]
        msg.data = cmd.to_list()
        self.pub.publish(msg)

    def _control(self, stamp: int, x) -> None:
        if not self.active:
            return
        self.last_used = stamp
        t = stamp / L.NS
        q, qd = (x[0], x[1]), (x[2], x[3])
        if not self.armed:
            if self.period is None:  # the period: the median interval of the first stamps
                self.period_stamps.append(stamp)
                if len(self.period_stamps) <= L.PERIOD_SAMPLES:
                    return self._hold("measuring the control period from the state stamps", warn=False)
                self.period = L.control_period(self.period_stamps)
                self.get_logger().info(f"control period {self.period * 1e3:.3f} ms (the median interval of "
                                       f"{L.PERIOD_SAMPLES} state stamps; --period declares it)")
            self.ctrl.reset(t, q, qd, self.period)
            self.last[:] = 0.0
            self.armed = True
            self.totals["resets"] += 1
        else:
            # states not answered (lost, overwritten, or arrived while busy): the controller is
            # called once per control period of the stamps, so its integrators keep time
            gap = L.periods_between(self.last_done, stamp, self.period)
            if gap > L.MAX_CATCH_UP:
                self.get_logger().warning(f"{gap} control periods without a state: restarting the controller")
                self.ctrl.reset(t, q, qd, self.period)
                self.totals["resets"] += 1
            else:
                for i in range(gap - 1, 0, -1):
                    self.ctrl(t - i * self.period, q, qd)
                self.totals["catch_up"] += gap - 1
        self.last_done = stamp
        self.ctrl(t, q, qd).to_vector(self.cmdv)
        guard_command(self.plant, self.cmdv, self.last)  # non-finite held, every entry bounded
        tau_ff, q2r, q2dr, kp, kv = self.cmdv[:5].tolist()
        cmd = waist_command(self.terms, tau_ff, q2r, q2dr, kp, kv, self.cfg.feed_forward)
        self._publish(cmd, stamp)
        self.last_cmd = cmd
        self.last_state = x
        self.stats.commands += 1
        self.totals["commands"] += 1
        self.stats.latencies.append(time.monotonic() - self.arrival)

    def _hold(self, reason: str, warn: bool = True) -> None:
        if not self.active:
            return
        self.last_cmd = None  # a repeat of an answered state after a hold is not answered again
        if self.armed:
            self.armed = False  # the controller restarts from the measured state when states resume
        self._publish(hold_command(self.last_bkx, self.cfg.hold_damping, self.terms), None)
        self.stats.holds += 1
        self.totals["holds"] += 1
        if warn:
            self._warn(L.reason_kind(reason), f"holding back_bkx: {reason}")

    def _warn(self, kind: str, text: str) -> None:
        """A warning, once a second per kind."""
        now = time.monotonic()
        if now - self.warned.get(kind, -math.inf) > 1.0:
            self.warned[kind] = now
            self.get_logger().warning(text)

    def on_watchdog(self) -> None:
        reason = self.watchdog.check(time.monotonic())
        if reason is not None and self.active:
            if reason == "no state received yet":
                return  # nothing measured to hold yet: the robot's own hold is in force
            self.watchdog.reason = None  # a rejection holds once; staleness again on the next check
            self._hold(reason)

    def on_report(self) -> None:
        now = time.monotonic()
        r = self.stats.report(now - self.t_report)
        self.t_report = now
        status = "inactive" if not self.active else ("running" if self.armed else "holding")
        x = self.last_state
        internals = getattr(self.ctrl, "internals", None) or {}
        sigma = internals.get("sigma") if hasattr(internals, "get") else None
        extra = f" q1 {x[0]:+.4f} q2 {x[1]:+.4f}" if x is not None else ""
        if sigma is not None and math.isfinite(sigma):
            extra += f" sigma {sigma:+.3g}"
        est = getattr(self.ctrl, "last", None)  # behind the estimator (estimation.Estimated)
        if est is not None and hasattr(est, "offset"):
            extra += (f" estimate q1 {est.q[0]:+.4f} +- {est.sd[0]:.4f} offset {est.offset:+.4f} +- {est.sd[2]:.4f}"
                      f" held {est.held}")
        drift = f", joint/imu stamps drifted apart {self.pairer.drifted}x" if self.pairer.drifted else ""
        self.get_logger().info(
            f"{status}: {r['rate_hz']:.0f} commands/s, {r['holds']} holds, {r['rejected']} rejected, "
            f"latency p50 {r['latency_p50_ms']:.3f} ms max {r['latency_max_ms']:.3f} ms{extra}{drift}")


IO_PATHS = ("waitset", "executor")


def run_controller(controller, params, terms, cfg: ControllerConfig, name: str, io: str = "waitset") -> dict:
    """Spin the node until SIGINT/SIGTERM (or ``cfg.duration``); returns its totals.

    The lifecycle node (its lifecycle and parameter services) is spun by an executor in a
    background thread, idle unless a service is called; the hot path (states, /clock, commands)
    by this loop, with ``io``: ``waitset`` (fastio, the default) or ``executor`` (a
    SingleThreadedExecutor of the io node; benchmarks/bench_ros.py compares them). The watchdog,
    the ``--rate`` timer (node time) and the 1 Hz report are checked by this loop."""
    import threading

    rclpy.init(args=None, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = ControllerNode(controller, params, terms, cfg, name)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    services = None
    try:
        node.warm_up()
        node.trigger_configure()
        if io == "waitset":
            wait = SubscriptionWaiter(node.context, node.hot).spin_once
        else:
            io_ex = SingleThreadedExecutor()
            io_ex.add_node(node.io)
            wait = io_ex.spin_once
        services = threading.Thread(target=_spin_services, args=(ex,), name="atlas-balance-services", daemon=True)
        services.start()
        if not cfg.inactive:
            node.trigger_activate()
        end = time.monotonic() + cfg.duration if cfg.duration else math.inf
        c0 = time.process_time()
        dog = cfg.timeout / 2
        next_dog = time.monotonic()
        next_report = next_dog + 1.0
        period_ns = int(round(L.NS / cfg.rate)) if cfg.rate else 0
        next_tick = None
        while rclpy.ok():
            now = time.monotonic()
            if now >= end:
                break
            timeout = min(dog, 0.01)
            if period_ns:
                t_ns = node._now_ns()
                if next_tick is None:
                    next_tick = t_ns + period_ns
                elif t_ns >= next_tick:
                    node.on_timer()
                    next_tick += period_ns * max(1, (t_ns - next_tick) // period_ns + 1)
                if not cfg.use_sim_time:
                    timeout = max(0.0, min(timeout, (next_tick - time.time_ns()) / L.NS))
            wait(timeout)
            now = time.monotonic()
            if now >= next_dog:
                node.on_watchdog()
                next_dog = now + dog
            if now >= next_report:
                node.on_report()
                next_report = now + 1.0
    finally:
        _teardown("the last hold", node.stop_with_hold, "stopping")  # SIGINT, SIGTERM or --duration
        totals = dict(node.totals)
        totals["cpu_s"] = time.process_time() - c0 if "c0" in locals() else math.nan
        # the last line, also when stopped by SIGTERM (how demo stops it): demo reads it
        print("atlas-balance ros controller totals: " + json.dumps(totals), file=sys.stderr, flush=True)
        _teardown("the services' executor", ex.shutdown, timeout_sec=1.0)
        if services is not None:
            # the services' executor thread must have left rclpy's wait before the nodes and the
            # context go: a daemon thread still inside it at exit aborts the process ("terminate
            # called without an active exception", exit -6)
            services.join(timeout=2.0)
        if getattr(node, "io", None) is not None:
            _teardown("the io node", node.io.destroy_node)
        _teardown("the node", node.destroy_node)
        if rclpy.ok():
            _teardown("rclpy", rclpy.shutdown)
    return totals


def _teardown(what: str, fn, *args, **kw) -> None:
    """One step of the node's teardown; its failure (rclpy interrupted mid-call by the signal that
    stops the node) is one line on stderr, never a traceback that replaces the orderly stop's
    exit status."""
    try:
        fn(*args, **kw)
    except Exception as exc:  # noqa: BLE001 - teardown goes on whatever failed
        print(f"atlas-balance: ros controller teardown: {what}: {type(exc).__name__}: {exc}", file=sys.stderr,
              flush=True)


def _spin_services(ex) -> None:
    try:
        ex.spin()
    except Exception:  # the context shut down under it at exit
        pass
