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


class Probe(Node):
    def __init__(self):
        super().__init__("atlas_balance_probe")
        self.phase = "start"
        self.log = []
        self.loop_heard = False
        self.create_subscription(Float64MultiArray, "/back_bkx_controller/commands", self.on_cmd, CMD_QOS)
        self.js = self.create_publisher(JointState, "/joint_states", STATE_QOS)
        self.imu = self.create_publisher(Imu, "/imu/data", STATE_QOS)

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
        i = Imu()
        i.header.stamp.sec, i.header.stamp.nanosec = divmod(stamp_ns + imu_offset_ns, 10**9)
        i.orientation.w, i.orientation.x = math.cos(-lean / 2), math.sin(-lean / 2)
        self.js.publish(j)
        self.imu.publish(i)


STOP = []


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

        def opt(name, default):
            return float(sys.argv[sys.argv.index(name) + 1]) if name in sys.argv else default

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
            cli = node.create_client(ChangeState, "/atlas_balance_controller/change_state")
            cli.wait_for_service(timeout_sec=30)
            fut = cli.call_async(ChangeState.Request(transition=Transition(id=getattr(Transition, name))))
            while not fut.done() and time.monotonic() < end:
                spin_for(node, 0.005, every, good)
            node.activated = bool(fut.result() and fut.result().success)  # the transition's success
            node.phase = "after"
        spin_for(node, float(sys.argv[2]), every, good)
    else:
        # wait until the controller is there (its subscription and its command publisher)
        end = time.monotonic() + 60
        while (node.js.get_subscription_count() == 0 or node.count_publishers("/back_bkx_controller/commands") == 0) \
                and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        good = lambda: node.state(time.time_ns(), 0.01, 0.005)  # noqa: E731
        if "--activate" in sys.argv:  # the controller was started --inactive: states, then activate it
            node.phase = "inactive"
            spin_for(node, 0.5, 0.005, good)
            from lifecycle_msgs.msg import Transition
            from lifecycle_msgs.srv import ChangeState

            cli = node.create_client(ChangeState, "/atlas_balance_controller/change_state")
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
    print(json.dumps({"commands": node.log, "activated": getattr(node, "activated", None)}))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
