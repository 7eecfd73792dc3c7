"""A stand-in robot and command recorder for the ROS tests (run as its own process, on the
test's domain): ``listen S`` records every command for S seconds; ``stream S`` publishes good
states at 200 Hz (``--rate-hz``, ``--jitter-us``, ``--imu-offset-us``, ``--arm-joints``: a
second /joint_states publisher of an arm joint at 20 Hz) for S seconds and records; ``feed`` publishes
/joint_states and /imu/data at 200 Hz with wall-clock stamps through phases (good states, one
NaN state, one stale state, one stamped 2 s ahead, silence) and records the commands arriving in each phase. Prints
one JSON object."""

from __future__ import annotations

import json
import math
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

STATE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1)
CMD_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100)


def opt(name, default):
    """The value after ``name`` on the probe's command line, else ``default``."""
    if name not in sys.argv:
        return default
    v = sys.argv[sys.argv.index(name) + 1]
    return type(default)(v) if default is not None else v


#: the robot's namespace (--ns /robot1): the controller's topics and services under it
NS = opt("--ns", "")
#: --split-joints: the ankle and back_bkx in separate /joint_states messages
SPLIT = "--split-joints" in sys.argv


class Probe(Node):
    def __init__(self):
        super().__init__("atlas_balance_probe")
        self.phase = "start"
        self.log = []
        self.loop_heard = False
        self.create_subscription(Float64MultiArray, NS + "/back_bkx_controller/commands", self.on_cmd, CMD_QOS)
        self.js = self.create_publisher(JointState, NS + "/joint_states", STATE_QOS)
        self.imu = self.create_publisher(Imu, NS + "/imu/data", STATE_QOS)

    def on_cmd(self, msg):
        label = msg.layout.dim[0].label if msg.layout.dim else ""
        if label.startswith("stamp=") and not self.loop_heard:
            self.loop_heard = True
            # a test waiting for the loop reads this line (stderr, unbuffered): the loop's first
            # command, not a watchdog hold published before any state arrived
            print("first command", file=sys.stderr, flush=True)
        self.log.append({"t": time.monotonic(), "phase": self.phase, "label": label, "data": list(msg.data)})

    def state(self, stamp_ns, bkx=0.0, lean=0.0, imu_offset_ns=0):
        sec, ns = divmod(stamp_ns, 10**9)
        j = JointState()
        j.header.stamp.sec, j.header.stamp.nanosec = sec, ns
        j.name = ["r_leg_akx", "back_bkx"]
        j.position = [lean, bkx]
        j.velocity = [0.0, 0.0]
        if SPLIT:  # legs and torso from separate drivers: one joint per message, the same stamp
            legs = JointState()
            legs.header = j.header
            legs.name, legs.position, legs.velocity = ["r_leg_akx"], [lean], [0.0]
            self.js.publish(legs)
            j.name, j.position, j.velocity = ["back_bkx"], [bkx], [0.0]
        i = Imu()
        i.header.stamp.sec, i.header.stamp.nanosec = divmod(stamp_ns + imu_offset_ns, 10**9)
        i.orientation.w, i.orientation.x = math.cos(-lean / 2), math.sin(-lean / 2)
        self.js.publish(j)
        self.imu.publish(i)


STOP = []


def until_commanding(node, phase, every, good):
    """Wait for the controller's subscription, then stream good states (phase ``phase``) until its
    loop commands, and 0.3 s more; returns the deadline the waits kept to."""
    end = time.monotonic() + 60
    while node.js.get_subscription_count() == 0 and time.monotonic() < end and not STOP:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.phase = phase
    while not node.loop_heard and time.monotonic() < end and not STOP:
        spin_for(node, 0.05, every, good)
    spin_for(node, 0.3, every, good)
    return end


def params_mode(node):
    """States at 200 Hz; once commands come: set kp (a gain: the controller built anew), then
    hold_damping and timeout (live settings), then values that must be refused (a read-only
    setting, use_sim_time, a gain and a setting out of their rules); then silence (the watchdog's
    holds carry the new damping). Records every command by phase and each call's result."""
    from rcl_interfaces.msg import Parameter as Msg, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    every = 0.005
    good = lambda: node.state(time.time_ns(), 0.01, 0.005)  # noqa: E731
    end = until_commanding(node, "before", every, good)
    srv = NS + "/atlas_balance_controller/"
    set_cli = node.create_client(SetParameters, srv + "set_parameters")
    get_cli = node.create_client(GetParameters, srv + "get_parameters")
    set_cli.wait_for_service(timeout_sec=30)

    def value(v):
        if isinstance(v, bool):
            return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=v)
        if isinstance(v, float):
            return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v)

    def call(cli, req):
        fut = cli.call_async(req)
        while not fut.done() and time.monotonic() < end:
            spin_for(node, 0.005, every, good if node.phase != "silence" else None)
        return fut.result()

    results = {}
    for phase, name, v in (("kp", "kp", 3000.0), ("settings", "hold_damping", 123.0), ("settings", "timeout", 0.05),
                           ("refused", "lean_source", "ankle"), ("refused", "use_sim_time", True),
                           ("refused", "kv", -1.0), ("refused", "timeout", 0.0), ("refused", "nope", 1.0)):
        r = call(set_cli, SetParameters.Request(parameters=[Msg(name=name, value=value(v))])).results[0]
        results[f"{name}={v}"] = {"successful": r.successful, "reason": r.reason}
        node.phase = f"after {phase}"
        spin_for(node, 0.3, every, good)
    names = ["kp", "hold_damping", "timeout", "lean_source", "use_sim_time", "controller"]
    got = call(get_cli, GetParameters.Request(names=names)).values
    node.got = {n: (v.double_value if v.type == ParameterType.PARAMETER_DOUBLE else
                    v.bool_value if v.type == ParameterType.PARAMETER_BOOL else v.string_value)
                for n, v in zip(names, got)}
    node.results = results
    node.phase = "silence"
    spin_for(node, 0.5)


def spin_for(node, seconds, every=None, publish=None):
    end = time.monotonic() + seconds
    nxt = time.monotonic()
    while time.monotonic() < end and not STOP:
        if publish is not None and time.monotonic() >= nxt:
            publish()
            nxt += every
        rclpy.spin_once(node, timeout_sec=0.002)


def main():
    import signal

    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):  # stop listening, print what was recorded
        signal.signal(sig, lambda *_: STOP.append(1))
    node = Probe()
    mode = sys.argv[1]
    if mode == "listen":
        spin_for(node, float(sys.argv[2]))
    elif mode == "stream":  # good states at 200 Hz for S seconds, recording (a test stops the controller meanwhile)
        import random

        every = 1.0 / opt("--rate-hz", 200.0)
        offset = int(opt("--imu-offset-us", 0.0) * 1e3)  # the IMU stamped by another driver
        jitter = int(opt("--jitter-us", 0.0) * 1e3)  # the stamps' jitter (uniform, seeded)
        rng = random.Random(1)
        arm = JointState()
        arm.name, arm.position, arm.velocity = ["l_arm_shz"], [0.3], [0.0]
        arm_pub = node.create_publisher(JointState, "/joint_states", STATE_QOS) if "--arm-joints" in sys.argv else None
        tick = [0]

        t0 = [None]

        def good():  # stamped on the schedule, as a driver's clock stamps: k periods from the first
            if t0[0] is None:
                t0[0] = time.time_ns()
            node.state(t0[0] + int(tick[0] * every * 1e9) + rng.randint(-jitter, jitter), 0.01, 0.005, offset)
            tick[0] += 1
            if arm_pub is not None and tick[0] % max(1, int(round(0.05 / every))) == 0:  # an arm at 20 Hz
                arm.header.stamp.sec, arm.header.stamp.nanosec = divmod(time.time_ns(), 10**9)
                arm_pub.publish(arm)

        if "--observe" in sys.argv:  # the controller's /diagnostics and ~/status too
            from diagnostic_msgs.msg import DiagnosticArray

            node.diagnostics, node.status = [], []
            node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: node.diagnostics.append(
                {"phase": node.phase, "stamp": m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec,
                 "status": [{"level": s.level[0] if isinstance(s.level, bytes) else s.level, "name": s.name,
                             "message": s.message, "values": {kv.key: kv.value for kv in s.values}}
                            for s in m.status]}), CMD_QOS)
            node.create_subscription(JointState, NS + "/atlas_balance_controller/status", lambda m: node.status.append(
                {"phase": node.phase, "stamp": m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                 "why": m.header.frame_id, "fields": dict(zip(m.name, m.position))}), CMD_QOS)
        end = time.monotonic() + 60  # the controller's subscription first (its discovery)
        while node.js.get_subscription_count() == 0 and time.monotonic() < end and not STOP:
            rclpy.spin_once(node, timeout_sec=0.05)
        node.phase = "stream"
        if "--transition" in sys.argv:  # ... or, once commands come, asks its lifecycle for a transition
            from lifecycle_msgs.msg import Transition
            from lifecycle_msgs.srv import ChangeState

            name = sys.argv[sys.argv.index("--transition") + 1]
            end = time.monotonic() + 60
            while not node.loop_heard and time.monotonic() < end and not STOP:
                spin_for(node, 0.05, every, good)
            spin_for(node, 0.5, every, good)
            cli = node.create_client(ChangeState, NS + "/atlas_balance_controller/change_state")
            cli.wait_for_service(timeout_sec=30)
            fut = cli.call_async(ChangeState.Request(transition=Transition(id=getattr(Transition, name))))
            while not fut.done() and time.monotonic() < end:
                spin_for(node, 0.005, every, good)
            node.activated = bool(fut.result() and fut.result().success)  # the transition's success
            node.phase = "after"
        spin_for(node, float(sys.argv[2]), every, good)
    elif mode == "viewer":  # as robot_state_publisher and RViz subscribe: reliable, the description latched
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import DurabilityPolicy
        from std_msgs.msg import String

        got = {"joint_states": 0, "pelvis_pose": []}
        latched = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(JointState, NS + "/joint_states",
                                 lambda m: got.__setitem__("joint_states", got["joint_states"] + 1), STATE_QOS)
        node.create_subscription(String, NS + "/robot_description", lambda m: got.__setitem__("description", m.data),
                                 latched)
        node.create_subscription(PoseStamped, NS + "/pelvis_pose", lambda m: got["pelvis_pose"].append(
            [m.header.frame_id, m.pose.position.x, m.pose.position.y, m.pose.position.z, m.pose.orientation.w]),
            STATE_QOS)
        spin_for(node, float(sys.argv[2]))
        node.viewer = {"joint_states": got["joint_states"], "description": got.get("description", "")[:200],
                       "description_chars": len(got.get("description", "")), "poses": len(got["pelvis_pose"]),
                       "last_pose": got["pelvis_pose"][-1] if got["pelvis_pose"] else None}
    elif mode == "cycle":  # deactivate, clean up, configure, activate again while states flow
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        every = 0.005
        good = lambda: node.state(time.time_ns(), 0.01, 0.005)  # noqa: E731
        end = until_commanding(node, "first", every, good)
        cli = node.create_client(ChangeState, NS + "/atlas_balance_controller/change_state")
        cli.wait_for_service(timeout_sec=30)
        node.cycle = {}
        for name in ("TRANSITION_DEACTIVATE", "TRANSITION_CLEANUP", "TRANSITION_CONFIGURE", "TRANSITION_ACTIVATE"):
            node.phase = "calling " + name  # the phase named after a transition: after it succeeded
            fut = cli.call_async(ChangeState.Request(transition=Transition(id=getattr(Transition, name))))
            while not fut.done() and time.monotonic() < end:
                spin_for(node, 0.005, every, good)
            node.cycle[name] = bool(fut.result() and fut.result().success)
            node.phase = name
            spin_for(node, 0.3, every, good)
        node.cycle["nodes"] = sorted(f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces())
    elif mode == "params":  # the controller's parameters set live, and what each change did
        params_mode(node)
    else:
        # wait until the controller is there (its subscription and its command publisher)
        end = time.monotonic() + 60
        while (node.js.get_subscription_count() == 0 or node.count_publishers(NS + "/back_bkx_controller/commands") == 0) \
                and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        good = lambda: node.state(time.time_ns(), 0.01, 0.005)  # noqa: E731
        if "--activate" in sys.argv:  # the controller was started --inactive: states, then activate it
            node.phase = "inactive"
            spin_for(node, 0.5, 0.005, good)
            from lifecycle_msgs.msg import Transition
            from lifecycle_msgs.srv import ChangeState

            cli = node.create_client(ChangeState, NS + "/atlas_balance_controller/change_state")
            cli.wait_for_service(timeout_sec=30)
            fut = cli.call_async(ChangeState.Request(transition=Transition(id=Transition.TRANSITION_ACTIVATE)))
            rclpy.spin_until_future_complete(node, fut, timeout_sec=30)
            node.activated = bool(fut.result() and fut.result().success)
        node.phase = "good"
        spin_for(node, 1.0, 0.005, good)
        node.phase = "nan"
        node.state(time.time_ns(), math.nan, 0.005)
        spin_for(node, 0.1)
        node.phase = "good2"
        spin_for(node, 0.5, 0.005, good)
        node.phase = "stale"
        node.state(time.time_ns() - 10**9, 0.01, 0.005)
        spin_for(node, 0.1)
        node.phase = "good3"
        spin_for(node, 0.5, 0.005, good)
        node.phase = "future"  # one state stamped 2 s ahead of the wall clock: refused, it locks nothing out
        node.state(time.time_ns() + 2 * 10**9, 0.01, 0.005)
        spin_for(node, 0.1)
        node.phase = "good4"
        spin_for(node, 0.5, 0.005, good)
        node.phase = "silence"
        spin_for(node, 1.0)
    print(json.dumps({"commands": node.log, "activated": getattr(node, "activated", None),
                      "diagnostics": getattr(node, "diagnostics", None), "status": getattr(node, "status", None),
                      "viewer": getattr(node, "viewer", None), "cycle": getattr(node, "cycle", None),
                      "results": getattr(node, "results", None), "parameters": getattr(node, "got", None)}))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
