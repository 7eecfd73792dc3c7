"""A controller object for tests that command nothing and keep what the controller measured."""

from __future__ import annotations


class Recorder:
    """Commands no torque; ``seen`` holds each call's measured (q1, q2, q1_dot, q2_dot)."""

    def __init__(self):
        self.seen = []

    def reset(self, t0, q, qd, dt):
        pass

    def __call__(self, t, q, qd):
        from atlas_balance.controllers import Command

        self.seen.append((*q, *qd))
        return Command(0.0, 0.0, 0.0, 0.0, 0.0)
