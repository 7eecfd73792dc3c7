"""Controllers, all with one call signature ``controller(t, q, qd) -> Command``."""

from ..errors import InputError
from .base import Command, Controller, GainError, Passive
from .lqr import LQR, LQRGains, linearize_upright, lqr_gain
from .open_loop import Oscillation, OscillationGains
from .sliding_mode import SlidingModeGains, SlidingModePD, SlidingModeTorque
from .switching import Switching, SwitchingGains

CONTROLLERS = {
    "none": (Passive, None),
    "lqr": (LQR, LQRGains),
    "switching": (Switching, SwitchingGains),
    "sliding-torque": (SlidingModeTorque, SlidingModeGains),
    "sliding-pd": (SlidingModePD, SlidingModeGains),
    "oscillation": (Oscillation, OscillationGains),
}


class UnknownControllerError(InputError):
    pass


def make_controller(name: str, params, gravity=None, **gains) -> Controller:
    """Build a controller by its command-line name with optional gain overrides."""
    if name not in CONTROLLERS:
        raise UnknownControllerError(
            f"unknown controller {name!r} (choose from {', '.join(CONTROLLERS)})"
        )
    cls, gains_cls = CONTROLLERS[name]
    if gains_cls is None:
        if gains:
            raise GainError(f"controller {name!r} takes no gains, got {', '.join(gains)}")
        return cls(params, None, gravity)
    unknown = set(gains) - set(gains_cls.__dataclass_fields__)
    if unknown:
        raise GainError(f"controller {name!r} has no gain(s) {', '.join(sorted(unknown))}")
    if hasattr(gains_cls, "for_model"):  # defaults scaled to the robot
        return cls(params, gains_cls.for_model(params, **gains), gravity)
    return cls(params, gains_cls(**gains), gravity)


__all__ = [
    "Command", "Controller", "GainError", "Passive", "LQR", "LQRGains", "Oscillation",
    "OscillationGains", "SlidingModeGains", "SlidingModePD", "SlidingModeTorque", "Switching",
    "SwitchingGains", "CONTROLLERS", "make_controller", "linearize_upright", "lqr_gain",
    "UnknownControllerError",
]
