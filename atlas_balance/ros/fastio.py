"""Waiting for the hot subscriptions without rclpy's executor (its faster path).

rclpy's ``SingleThreadedExecutor`` rebuilds its wait set from every entity of its nodes on each
``spin_once`` (a lifecycle node brings its lifecycle, parameter and type-description services:
about 15 entities) and runs each callback through Python generators and context managers: about
1-2 ms of CPU per wake-up measured here on a loaded 2-core machine (benchmarks/bench_ros.py),
more than a 1 kHz period. :class:`SubscriptionWaiter` waits on a few subscriptions alone with
rclpy's own wait set (what ``rclpy.wait_for_message`` does) and calls their callbacks directly.
"""

from __future__ import annotations

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy


class SubscriptionWaiter:
    def __init__(self, context, subscriptions):
        """``subscriptions``: rclpy Subscription objects (not added to any executor)."""
        self.subs = list(subscriptions)
        self.context = context
        self.ws = _rclpy.WaitSet(len(self.subs), 0, 0, 0, 0, 0, context.handle)

    def spin_once(self, timeout_sec: float) -> int:
        """Wait up to ``timeout_sec`` for a message on any of the subscriptions, then take every
        message ready and call its callback; returns how many were handled."""
        ws = self.ws
        ws.clear_entities()
        for s in self.subs:
            ws.add_subscription(s.handle)
        ws.wait(int(timeout_sec * 1e9))
        ready = ws.get_ready_entities("subscription")
        n = 0
        if ready:
            for s in self.subs:
                if s.handle.pointer in ready:
                    info = s.handle.take_message(s.msg_type, s.raw)
                    if info is not None:
                        s.callback(info[0])
                        n += 1
        return n
