"""The simulator node (rclpy): publishes /clock, /joint_states (every joint) and /imu/data
(pelvis), applies /back_bkx_controller/commands; a thin shell over ros.plants.

* ``lockstep``: after publishing the state of tick k it waits for the command answering it (the
  command's ``layout.dim[0].label`` carries the answered stamp), re-publishing the state every
  ``resend`` seconds (a lost best-effort message does not stall the loop), and gives up after
  ``give_up`` seconds without an answer; deterministic in sim time.
* otherwise: the wall clock at the control rate, holding the last command it has; a tick whose
  state's answer had not arrived by the next tick counts as a missed period.

The latency of a command is the wall time from publishing the state it answers to receiving
it (the controller's computation and both DDS hops).
"""

from __future__ import annotations

import math
import time

import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float64MultiArray, String

from ..identification.mapping import WaistCommand
from . import logic as L
from .controller_node import parse_label, ros_args_refusal
from .fastio import SubscriptionWaiter
from .parameters import ParameterRefused

#: the states' QoS (--state-qos): reliable by default, as /joint_states is in ROS (robot_state_publisher
#: and RViz subscribe reliable); the controller subscribes best effort, which takes either
STATE_QOS = {q: QoSProfile(reliability=r, history=HistoryPolicy.KEEP_LAST, depth=1)
             for q, r in (("reliable", ReliabilityPolicy.RELIABLE), ("best-effort", ReliabilityPolicy.BEST_EFFORT))}
STATE_QOS_NAMES = tuple(STATE_QOS)
#: /robot_description as robot_state_publisher offers it: latched (transient local), reliable
DESCRIPTION_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
# the simulator keeps every command it has not read yet (a hold arriving just after an answer
# must not replace it); depth is no part of QoS compatibility
COMMAND_SUB_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=16)
NODE_NAME = "atlas_balance_sim"


class SimNode(Node):
    def __init__(self, plant, command_topic="back_bkx_controller/commands", joint_states_topic="joint_states",
                 imu_topic="imu/data", state_qos: str = "reliable", description: str | None = None,
                 command_interface: str = "pd", position_gains: tuple[float, float] = (0.0, 0.0)):
        """``description``: the robot's URDF text, published once on ``robot_description``
        (latched) with the pelvis pose on ``pelvis_pose`` at every state (a plant with a pose).
        ``command_interface``: what the commands are (logic.COMMAND_INTERFACES), applied as the
        hardware would (logic.hardware_command; ``position`` with the joint servo's
        ``position_gains``, stiffness and damping)."""
        super().__init__(NODE_NAME, start_parameter_services=False)
        self.plant = plant
        self.interface, self.position_gains = command_interface, position_gains
        self.pub_js = self.create_publisher(JointState, joint_states_topic, STATE_QOS[state_qos])
        self.pub_imu = self.create_publisher(Imu, imu_topic, STATE_QOS[state_qos])
        self.pub_pose = None
        if description is not None:
            self.pub_desc = self.create_publisher(String, "robot_description", DESCRIPTION_QOS)
            self.pub_desc.publish(String(data=description))
        if hasattr(plant, "pelvis_pose"):
            self.pub_pose = self.create_publisher(PoseStamped, "pelvis_pose", STATE_QOS[state_qos])
        self.pub_clock = self.create_publisher(Clock, "/clock", 10)
        self.cmd_sub = self.create_subscription(Float64MultiArray, command_topic, self.on_command, COMMAND_SUB_QOS)
        self.latest: WaistCommand | None = None
        self.latest_answers: int | None = None
        self.answers: dict[int, WaistCommand] = {}
        self.sent_at: dict[int, float] = {}
        self.latencies: list[float] = []
        self.received = 0
        self.holds_received = 0
        self.last_kind = None
        self.sent = 0

    def on_command(self, msg: Float64MultiArray) -> None:
        now = time.perf_counter()
        self.received += 1
        try:
            cmd = L.hardware_command(self.interface, msg.data, self.position_gains)
        except ValueError as exc:
            self.get_logger().warning(f"ignored a command: {exc}")
            return
        label = msg.layout.dim[0].label if msg.layout.dim else ""
        stamp = parse_label(label)
        self.latest = cmd
        self.latest_answers = stamp
        self.last_kind = "hold" if stamp is None else "command"
        if stamp is None:
            self.holds_received += 1
            return
        self.answers[stamp] = cmd
        t0 = self.sent_at.pop(stamp, None)
        if t0 is not None:
            self.latencies.append(now - t0)

    def publish_state(self, stamp_ns: int) -> None:
        names, pos, vel, eff, quat, omega = self.plant.messages()
        st = Time(sec=stamp_ns // L.NS, nanosec=stamp_ns % L.NS)
        self.pub_clock.publish(Clock(clock=st))
        js = JointState()
        js.header.stamp = st
        js.header.frame_id = ""
        js.name, js.position, js.velocity, js.effort = names, pos, vel, eff
        imu = Imu()
        imu.header.stamp = st
        imu.header.frame_id = "pelvis"
        imu.orientation.w, imu.orientation.x, imu.orientation.y, imu.orientation.z = quat
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = omega
        imu.linear_acceleration_covariance[0] = -1.0  # no accelerometer data
        self.sent_at.setdefault(stamp_ns, time.perf_counter())
        self.pub_js.publish(js)
        self.pub_imu.publish(imu)
        if self.pub_pose is not None:
            pose = PoseStamped()
            pose.header.stamp, pose.header.frame_id = st, "world"
            (x, y, z), (w, qx, qy, qz) = self.plant.pelvis_pose()
            p, o = pose.pose.position, pose.pose.orientation
            p.x, p.y, p.z = x, y, z
            o.w, o.x, o.y, o.z = w, qx, qy, qz
            self.pub_pose.publish(pose)
        self.sent += 1


class NoAnswer(RuntimeError):
    pass


def run_sim(plant, duration: float, lockstep: bool, resend: float = 0.1, give_up: float = 10.0,
            wait_for_controller: float = 20.0, after: float = 0.0, io: str = "waitset",
            ros_args: list[str] | None = None, state_qos: str = "reliable", description: str | None = None,
            command_interface: str = "pd", position_gains: tuple[float, float] = (0.0, 0.0)) -> dict:
    """Run ``plant`` for ``duration`` s of sim time over ROS; returns the run's report. ``io``:
    ``waitset`` (fastio) or ``executor`` (rclpy's SingleThreadedExecutor) for the commands;
    ``ros_args`` (after ``--ros-args``: ``-r __ns:=/robot1``, remaps) go to rclpy; a bad one
    raises ParameterRefused with rcl's words."""
    try:
        rclpy.init(args=["atlas-balance", "--ros-args", *ros_args] if ros_args else None,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - rcl's parser: its words name the bad argument
        raise ParameterRefused(ros_args_refusal(ros_args, exc)) from None
    node = SimNode(plant, state_qos=state_qos, description=description, command_interface=command_interface,
                   position_gains=position_gains)
    ex = SingleThreadedExecutor()
    if io == "waitset":
        spin = SubscriptionWaiter(node.context, [node.cmd_sub]).spin_once
    else:
        ex.add_node(node)
        spin = ex.spin_once
    dt = plant.dt
    n = int(round(duration / dt))
    missed = 0
    resent = 0
    wall0 = time.perf_counter()
    try:
        # wait until the controller subscribes (discovery), so the first state is not lost
        end = time.monotonic() + wait_for_controller
        while node.pub_js.get_subscription_count() == 0 and time.monotonic() < end:
            time.sleep(0.01)
        if node.pub_js.get_subscription_count() == 0:
            raise NoAnswer(f"no subscriber of {node.pub_js.topic_name} within {wait_for_controller:g} s")
        t_start = time.perf_counter()
        c_start = time.process_time()
        for k in range(n + 1):
            stamp = int(round(k * dt * L.NS))
            status = plant.observe()
            if lockstep:
                node.publish_state(stamp)
                t_sent = last = time.monotonic()
                while stamp not in node.answers:
                    spin(resend / 4)
                    now = time.monotonic()
                    if stamp in node.answers:
                        break
                    if now - t_sent > give_up:
                        raise NoAnswer(f"no command answered the state at t = {k * dt:.3f} s within {give_up:g} s")
                    if now - last > resend:
                        node.publish_state(stamp)
                        resent += 1
                        last = now
                cmd = node.answers.pop(stamp)
                node.answers.clear()
            else:
                # wall clock: tick k at t_start + k dt; the command in force is the latest one
                target = t_start + k * dt
                while True:
                    left = target - time.perf_counter()
                    if left <= 0:
                        break
                    spin(min(left, dt))
                spin(0.0)
                if k > 0 and (node.latest_answers is None or node.latest_answers < int(round((k - 1) * dt * L.NS))):
                    missed += 1
                node.publish_state(stamp)
                cmd = node.latest
            if status >= 0 or k == n:
                break
            plant.step(cmd)
        wall = time.perf_counter() - t_start
        cpu = time.process_time() - c_start
        # let the controller's last commands (or holds) arrive
        end = time.monotonic() + after
        while time.monotonic() < end:
            spin(0.01)
    finally:
        summary = plant.finish()
        ex.shutdown()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    lat = L.percentiles(node.latencies, (0.5, 0.99))
    summary.update({
        "mode": "lockstep" if lockstep else "wall-clock",
        "states_sent": node.sent, "states_resent": resent, "commands_received": node.received,
        "holds_received": node.holds_received, "last_message": node.last_kind,
        "latency_ms": {k: v * 1e3 for k, v in lat.items()},
        "missed_periods": missed, "wall_time": wall,
        "cpu_ms_per_period": cpu / max(1, node.sent) * 1e3,  # this process, DDS threads included
        "rate_hz": (summary["duration"] / dt) / wall if wall > 0 else math.nan,
        "startup_s": t_start - wall0, "io": io,
    })
    return summary
