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
import queue
import sys
import time

import numpy as np

import rclpy
from rclpy.callback_groups import CallbackGroup, MutuallyExclusiveCallbackGroup
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as Clock_
from sensor_msgs.msg import Imu, JointState
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ..identification.mapping import WaistCommand, hold_command, waist_command
from ..model.kernels import N_CMD, guard_command, plant_vector
from ..model.params import AcrobotParams, RobotTerms
from . import logic as L
from . import parameters as P
from .logic import ControllerConfig
from .fastio import SubscriptionWaiter

STATE_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=1)
#: /joint_states keeps 4: the messages of one instant may be several (legs and torso from separate
#: drivers, merged by name: logic.JointMerger), and with one kept the second overwrites the first
#: before it is read
JOINT_STATES_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=4)
COMMAND_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1)
#: ~/status: one stamped message per command or hold, for rosbag and plots (reliable: a recorder's default)
STATUS_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
#: /diagnostics as diagnostic_updater publishes it
DIAGNOSTICS_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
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


class _OffExecutor(CallbackGroup):
    """The group of the hot path's subscriptions: waited on by the node's own loop (fastio),
    never by an executor, which leaves out every entity its group says it cannot execute."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


class ControllerNode(LifecycleNode):
    """The one node: its lifecycle and parameter services (spun by an executor in a background
    thread) and the hot path (the state subscriptions and /clock in a group no executor takes,
    waited on by :func:`run_controller`'s loop; the command publisher).

    ``remake(gains) -> controller`` builds the controller anew with a full set of gains (a live
    gain parameter); ``gains`` are the running controller's (``parameters.gain_values``);
    ``info`` read-only parameters that say what runs (the controller's name, the params file)."""

    def __init__(self, controller, params: AcrobotParams, terms: RobotTerms, cfg: ControllerConfig, name: str,
                 *, remake=None, gains: dict | None = None, info: dict | None = None, io: str = "waitset"):
        super().__init__(NODE_NAME, start_parameter_services=True)
        self.hot_group = _OffExecutor() if io == "waitset" else MutuallyExclusiveCallbackGroup()
        self.ctrl, self.terms, self.ctrl_name = controller, terms, name
        self.remake = remake
        self.gains = dict(gains or {})
        self.cfg = cfg = self._declare_parameters(cfg, info or {})
        _refuse_unknown_overrides(self)
        self.requested_gains = dict(self.gains)  # the services thread's view (live changes queue up)
        self.changes: queue.SimpleQueue = queue.SimpleQueue()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.plant = plant_vector(params, tau_max=terms.waist_effort)
        self.cmdv, self.last = np.zeros(N_CMD), np.zeros(N_CMD)
        self.pairer = L.StampPairer(int(round(cfg.pair_tolerance * L.NS)), need_imu=cfg.lean_source == "imu")
        self.merger = L.JointMerger(terms, int(round(cfg.pair_tolerance * L.NS)))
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
        self.last_cmd: list[float] | None = None  # the data of the last answer (a repeat gets it again)
        self.warned: dict[str, float] = {}
        self.t_report = time.monotonic()
        self.pub = self.pub_status = self.pub_diag = None
        self.status_msg = JointState()
        self.status_msg.name = list(L.STATUS_FIELDS)
        self.status_row = [math.nan] * len(L.STATUS_FIELDS)
        self.hold_reason: str | None = None
        self.hot = []
        self.sim_ns = 0

    # --- parameters -----------------------------------------------------------------
    def _declare_parameters(self, cfg: ControllerConfig, info: dict) -> ControllerConfig:
        """Every setting and gain as a parameter, its initial value the command line's, overridden
        by --ros-args (-p, --params-file) as for any rclpy node; returns the settings in force
        and builds the controller anew if an override changed a gain. ParameterRefused names a
        bad override (the command exits 2 with it)."""
        from rcl_interfaces.msg import ParameterDescriptor
        from rclpy.exceptions import ParameterException
        from rclpy.parameter import Parameter

        init = P.initial_values(cfg)
        try:
            for s in P.SETTINGS:
                self.declare_parameter(s.name, init[s.name],
                                       ParameterDescriptor(description=P.description(s), read_only=not s.live))
            for k, v in self.gains.items():
                self.declare_parameter(k, v, ParameterDescriptor(
                    description=f"gain of {self.ctrl_name}; set live: the controller is built anew with it and "
                                "reset from the measured state at the next state"))
            for k, (v, text) in info.items():
                self.declare_parameter(k, v, ParameterDescriptor(description=text, read_only=True))
        except (ParameterException, TypeError, ValueError) as exc:
            raise P.ParameterRefused(f"a parameter override (--ros-args -p/--params-file): {exc}"
                                     " (a double parameter is written with a decimal point: 1.0, not 1)") from None
        # the flag --use-sim-time gives use_sim_time (rclpy's own parameter) its initial value
        # unless --ros-args overrides it
        if cfg.use_sim_time and P.USE_SIM_TIME not in getattr(self, "_parameter_overrides", {}):
            self.set_parameters([Parameter(P.USE_SIM_TIME, value=True)])
        values = {n: self.get_parameter(n).value for n in [*P.BY_NAME, P.USE_SIM_TIME]}
        cfg = P.config_with(cfg, values)
        gains = {k: P.as_gain(self.get_parameter(k).value) for k in self.gains}
        if gains != {k: P.as_gain(v) for k, v in self.gains.items()}:
            self.ctrl = self._rebuilt(gains)
            self.gains = gains
        return cfg

    def _rebuilt(self, gains: dict):
        """The controller built anew with ``gains``; ParameterRefused with the controller's words."""
        if self.remake is None:
            raise P.ParameterRefused(f"{self.ctrl_name} cannot be built anew here")
        try:
            return self.remake({k: P.as_gain(v) for k, v in gains.items()})
        except Exception as exc:  # noqa: BLE001 - the gains dataclass's own refusal, in its words
            raise P.ParameterRefused(str(exc)) from None

    def _on_set_parameters(self, parameters):
        """A live change (the services thread): checked here, applied by the loop at its next turn
        (:meth:`apply_changes`), so the control path never sees a half-made change."""
        from rcl_interfaces.msg import SetParametersResult

        settings, gains = {}, {}
        for p in parameters:
            if p.name == P.USE_SIM_TIME:
                return SetParametersResult(successful=False, reason=P.USE_SIM_TIME_LIVE)
            if p.name in P.BY_NAME:
                settings[p.name] = p.value
            elif p.name in self.requested_gains:
                gains[p.name] = P.as_gain(p.value)
        try:
            P.config_with(self.cfg, settings)
            ctrl = None
            if gains:
                wanted = {**self.requested_gains, **gains}
                ctrl = self._rebuilt(wanted)
                self.requested_gains = wanted
        except P.ParameterRefused as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.changes.put((settings, dict(self.requested_gains), ctrl, sorted(gains)))
        return SetParametersResult(successful=True)

    def apply_changes(self) -> None:
        """Apply the live parameter changes queued since the last turn of the loop: a setting at
        once, new gains by handing over to the controller built with them (reset from the
        measured state at the next state, as after a hold)."""
        while not self.changes.empty():
            settings, gains, ctrl, changed = self.changes.get_nowait()
            if settings:
                self.cfg = c = P.config_with(self.cfg, settings)
                self.watchdog.timeout = c.timeout
                self.max_age = c.max_age if c.max_age is not None else c.timeout
                self.pairer.tol = self.merger.tol = int(round(c.pair_tolerance * L.NS))
                self.get_logger().info("parameters set: " + ", ".join(f"{k}={v!r}" for k, v in settings.items()))
            if ctrl is not None:
                self.ctrl, self.gains = ctrl, gains
                self.armed = False  # the new controller is reset from the measured state at the next state
                self.get_logger().info(f"gains set ({', '.join(f'{k}={gains[k]!r}' for k in changed)}): "
                                       f"{self.ctrl_name} built anew, reset at the next state")

    # --- lifecycle ------------------------------------------------------------------
    def on_configure(self, state) -> TransitionCallbackReturn:
        """The hot path, made once (a configure after a cleanup finds it): the two state
        subscriptions and /clock in the group no executor takes, waited on by the loop apart from
        this node's services (fastio); the command publisher, gated by the lifecycle state."""
        c = self.cfg
        if self.pub is None:
            g = self.hot_group
            # in the hot group too: a publisher's QoS event handlers on the services' executor
            # would wake it at every command
            self.pub = self.create_publisher(Float64MultiArray, c.command_topic, COMMAND_QOS, callback_group=g)
            self.pub_status = self.create_publisher(JointState, "~/status", STATUS_QOS, callback_group=g)
            self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS, callback_group=g)
            self.hot = [self.create_subscription(JointState, c.joint_states_topic, self.on_joints, JOINT_STATES_QOS,
                                                 callback_group=g)]
            if c.lean_source == "imu":
                self.hot.append(self.create_subscription(Imu, c.imu_topic, self.on_imu, STATE_QOS, callback_group=g))
            if c.use_sim_time:  # rclpy's TimeSource subscribed to /clock: on the hot path too
                for sub in self.subscriptions:
                    if sub.topic_name == "/clock":
                        for entity in [sub, *getattr(sub, "event_handlers", [])]:  # and its QoS events'
                            entity.callback_group = g
                            g.add_entity(entity)
                        ros_clock = sub.callback
                        sub.callback = lambda msg, ros_clock=ros_clock: (ros_clock(msg), self.on_clock(msg))
                        self.hot.append(sub)
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        """Back to unconfigured: the controller restarts on the next state after a configure; the
        period is measured again from the stamps unless declared."""
        self.armed = False
        self.period_stamps = []
        if self.cfg.period is None and self.cfg.rate is None:
            self.period = None
        self.last_cmd = None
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
        hold = hold_command(self.last_bkx, self.cfg.hold_damping, self.terms)
        self._publish(self._hold_data(hold), None)
        self._publish_status(None, f"hold: {reason}", None, hold)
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
            s = self.merger.add(stamp, msg.name, msg.position, msg.velocity)
        except L.Rejected as exc:
            names = list(msg.name)
            if "back_bkx" in names and len(msg.position) == len(names):
                v = msg.position[names.index("back_bkx")]
                if math.isfinite(v):
                    self.last_bkx = float(v)
            return self._reject(exc.reason)
        if s is None:  # one of the two joints: waiting for the other's message (JointMerger)
            names = list(msg.name)
            if "back_bkx" in names:
                self.last_bkx = float(msg.position[names.index("back_bkx")])
            return
        self.last_bkx = s.bkx
        if self._stamp_ok(s.stamp):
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
                self._publish(self.last_cmd, stamp)  # the data sent last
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
    def _publish(self, data: list[float], stamp: int | None) -> None:
        """One command's data (the command interface's: logic.interface_data, interface_hold),
        with the stamp it answers in the layout's label."""
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=stamp_label(stamp), size=len(data), stride=len(data))]
        msg.data = data
        self.pub.publish(msg)

    def _hold_data(self, hold: WaistCommand) -> list[float]:
        return L.interface_hold(self.cfg.command_interface, hold)

    def _publish_status(self, stamp: int | None, why: str, x=None, cmd: WaistCommand | None = None,
                        data: list[float] | None = None) -> None:
        """One ~/status message: the measured state, the estimate and sigma when there are, the
        acrobot command and the joint command sent, stamped with the state's stamp (the node's
        clock for a hold without one) and ``why`` in frame_id."""
        row = self.status_row
        for i in range(len(row)):
            row[i] = math.nan
        if x is not None:
            row[0:4] = [float(v) for v in x[:4]]
            sigma, est = self._sigma_and_estimate()
            if est is not None:
                row[4:9] = [est.q[0], est.qd[0], est.offset, est.sd[0], est.sd[2]]
            if sigma is not None:
                row[9] = float(sigma)
            row[10:15] = self.cmdv[:5].tolist()
        if cmd is not None:
            row[15:20] = cmd.to_list()
        if data is not None and len(data) == 1:
            row[20] = data[0]
        msg = self.status_msg
        ns = stamp if stamp is not None else self._now_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = ns // L.NS, ns % L.NS
        msg.header.frame_id = why
        msg.position = row
        self.pub_status.publish(msg)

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
        bkx, bkx_dot = self.terms.waist_posture - float(x[1]), -float(x[3])  # the measured joint
        c, t = self.cfg, self.terms
        data = L.interface_data(c.command_interface, cmd, bkx, bkx_dot, t.waist_effort,
                                (c.position_stiffness, c.position_damping), (t.waist_lower, t.waist_upper))
        self._publish(data, stamp)
        self._publish_status(stamp, "command", x, cmd, data)
        self.last_cmd = data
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
        hold = hold_command(self.last_bkx, self.cfg.hold_damping, self.terms)
        self._publish(self._hold_data(hold), None)
        self._publish_status(None, f"hold: {reason}", None, hold)
        self.hold_reason = reason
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
        sigma, est = self._sigma_and_estimate()
        extra = f" q1 {x[0]:+.4f} q2 {x[1]:+.4f}" if x is not None else ""
        if sigma is not None and math.isfinite(sigma):
            extra += f" sigma {sigma:+.3g}"
        if est is not None:
            extra += (f" estimate q1 {est.q[0]:+.4f} +- {est.sd[0]:.4f} offset {est.offset:+.4f} +- {est.sd[2]:.4f}"
                      f" held {est.held}")
        drift = f", joint/imu stamps drifted apart {self.pairer.drifted}x" if self.pairer.drifted else ""
        self._publish_diagnostics(status, r, sigma, est)
        self.get_logger().info(
            f"{status}: {r['rate_hz']:.0f} commands/s, {r['holds']} holds, {r['rejected']} rejected, "
            f"latency p50 {r['latency_p50_ms']:.3f} ms max {r['latency_max_ms']:.3f} ms{extra}{drift}")


    def _sigma_and_estimate(self):
        """(sigma, estimate) of the controller now: its ``internals['sigma']`` if it has one, and the
        filter's last estimate behind the estimator (estimation.Estimated's ``last``); None each
        where there is none."""
        internals = getattr(self.ctrl, "internals", None) or {}
        sigma = internals.get("sigma") if hasattr(internals, "get") else None
        est = getattr(self.ctrl, "last", None)
        return sigma, (est if est is not None and hasattr(est, "offset") else None)

    def _publish_diagnostics(self, phase: str, report: dict, sigma, est) -> None:
        """/diagnostics once a second (logic.diagnosis): the watchdog's state, commands, holds,
        refusals, latency, the controller's phase, sigma and the estimate."""
        if self.pub_diag is None:
            return
        extra = {"controller": self.ctrl_name, "lean source": self.cfg.lean_source,
                 "control period [s]": self.period if self.period is not None else math.nan}
        if sigma is not None:
            extra["sigma"] = float(sigma)
        if est is not None:
            extra.update({"q1 estimate [rad]": est.q[0], "q1 sd [rad]": est.sd[0], "offset estimate [rad]": est.offset})
        d = L.diagnosis(phase, report, self.totals, self.hold_reason, extra)
        st = DiagnosticStatus(level=bytes([d.level]), name=f"{self.get_fully_qualified_name()}: back_bkx balance",
                              message=d.message, hardware_id="back_bkx",
                              values=[KeyValue(key=k, value=v) for k, v in d.values])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp.sec, arr.header.stamp.nanosec = divmod(self._now_ns(), L.NS)
        self.pub_diag.publish(arr)


IO_PATHS = ("waitset", "executor")


def run_controller(controller, params, terms, cfg: ControllerConfig, name: str, io: str = "waitset", *,
                   ros_args: list[str] | None = None, remake=None, gains: dict | None = None,
                   info: dict | None = None) -> dict:
    """Spin the node until SIGINT/SIGTERM (or ``cfg.duration``); returns its totals.

    ``ros_args`` (what follows ``--ros-args`` on the command line: ``-p``, ``--params-file``,
    ``-r`` remaps and ``__ns``) go to rclpy as for any node; a bad one, or a parameter override
    that breaks its rule, raises ParameterRefused before anything is commanded.

    With ``io`` ``waitset`` (the default) the node's services are spun by an executor in a
    background thread, idle unless a service is called, and the hot path (states, /clock) is
    waited on by this loop with rclpy's bare wait set (fastio); with ``executor`` one
    SingleThreadedExecutor spins everything in this loop (benchmarks/bench_ros.py compares
    them). The watchdog, the ``rate`` timer (node time), the live parameter changes and the 1 Hz
    report are checked by this loop."""
    import threading

    try:
        rclpy.init(args=["atlas-balance", "--ros-args", *ros_args] if ros_args else None,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - rcl's parser: the words name the bad argument
        raise P.ParameterRefused(ros_args_refusal(ros_args, exc)) from None
    node = None
    ex = SingleThreadedExecutor()
    services = None
    try:
        node = ControllerNode(controller, params, terms, cfg, name, remake=remake, gains=gains, info=info, io=io)
        cfg = node.cfg
        ex.add_node(node)
        node.warm_up()
        node.trigger_configure()
        if io == "waitset":
            waiter = SubscriptionWaiter(node.context, node.hot)
            wait = waiter.spin_once
            services = threading.Thread(target=_spin_services, args=(ex,), name="atlas-balance-services", daemon=True)
            services.start()
        else:
            wait = ex.spin_once
        if not node.cfg.inactive:
            node.trigger_activate()
        end = time.monotonic() + cfg.duration if cfg.duration else math.inf
        c0 = time.process_time()
        next_dog = time.monotonic()
        next_report = next_dog + 1.0
        period_ns = int(round(L.NS / cfg.rate)) if cfg.rate else 0
        next_tick = None
        while rclpy.ok():
            now = time.monotonic()
            if now >= end:
                break
            dog = node.cfg.timeout / 2  # a live parameter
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
            if not node.changes.empty():
                node.apply_changes()
            now = time.monotonic()
            if now >= next_dog:
                node.on_watchdog()
                next_dog = now + dog
            if now >= next_report:
                node.on_report()
                next_report = now + 1.0
    finally:
        totals = {}
        if node is not None:
            _teardown("the last hold", node.stop_with_hold, "stopping")  # SIGINT, SIGTERM or --duration
            totals = dict(node.totals)
            totals["cpu_s"] = time.process_time() - c0 if "c0" in locals() else math.nan
            # the last line, also when stopped by SIGTERM (how demo stops it): demo reads it
            print("atlas-balance ros controller totals: " + json.dumps(totals), file=sys.stderr, flush=True)
        _teardown("the services' executor", ex.shutdown, timeout_sec=1.0)
        if services is not None:
            # the services' executor thread must have left rclpy's wait before the node and the
            # context go: a daemon thread still inside it at exit aborts the process ("terminate
            # called without an active exception", exit -6)
            services.join(timeout=2.0)
        if node is not None:
            _teardown("the node", node.destroy_node)
        if rclpy.ok():
            _teardown("rclpy", rclpy.shutdown)
    return totals


def ros_args_refusal(ros_args, exc) -> str:
    """The line for ROS arguments rclpy.init refused: rcl's words, or the unknown ones named."""
    if type(exc).__name__ == "UnknownROSArgsError":  # rclpy's: its text is the list of the unknown arguments
        import ast

        try:
            unknown = " ".join(map(str, ast.literal_eval(str(exc))))
        except (ValueError, SyntaxError):
            unknown = str(exc)
        return f"--ros-args: unknown ROS argument(s) {unknown} (ROS 2's: -p NAME:=VALUE, --params-file FILE, " \
               "-r FROM:=TO, --log-level LEVEL)"
    return f"--ros-args {' '.join(ros_args or [])}: {exc}"


#: parameters rclpy itself reads from overrides (not the node's to refuse)
_RCLPY_OVERRIDES = ("use_sim_time", "start_type_description_service", "qos_overrides.")


def _refuse_unknown_overrides(node) -> None:
    """A ``-p NAME:=VALUE`` (or a params file's entry) for a parameter the node does not have is a
    typo, not something to ignore (rclpy ignores it): ParameterRefused naming it."""
    unknown = sorted(n for n in getattr(node, "_parameter_overrides", {})
                     if not node.has_parameter(n) and not n.startswith(_RCLPY_OVERRIDES))
    if unknown:
        have = sorted(n for n in node.list_parameters([], 0).names if not n.startswith(_RCLPY_OVERRIDES))
        raise P.ParameterRefused(f"parameter {', '.join(map(repr, unknown))} is not a parameter of {NODE_NAME} "
                                 f"(its parameters: {', '.join(have)})")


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
