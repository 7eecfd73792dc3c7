"""Controllers, all with one call signature ``controller(t, q, qd) -> Command``, and the
registry that lists them (:mod:`.registry`). The built-in controllers register here, once each."""

from .base import (
    Command, Controller, ControllerInterfaceError, GainError, JointCommand, KernelController, Passive,
    check_controller, compiled_kernel,
)
from .limit_aware import LIMIT_GAINS as _LA_LIMITS
from .limit_aware import LimitAware, LimitAwareGains
from .limit_aware import atlas_defaults as _la_atlas
from .limit_aware import model_defaults as _la_model
from .lqr import LQR, LQRGains, linearize_upright, lqr_gain
from .lqr import atlas_defaults as _lqr_atlas
from .open_loop import Oscillation, OscillationGains
from .registry import (
    ControllerSpec, GainRange, UnknownControllerError, default_gains, drives_waist, get, make_controller, names,
    register, spec_of, specs, tune_space, waist_limits,
)
from .sliding_mode import SlidingModeGains, SlidingModePD, SlidingModeTorque
from .sliding_mode import atlas_defaults as _sm_atlas
from .sliding_mode import model_defaults as _sm_model
from .switching import Switching, SwitchingGains

_SLIDING_SPACE = (
    GainRange("lam", 0.5, 20.0, unit="1/s"),
    GainRange("uhat", 1.0, 1000.0, unit="rad/s^2"),
    GainRange("sigma_lin", 0.1, 200.0, unit="sigma units"),
)

register(ControllerSpec(
    "none", Passive, None, "no control: zero waist torque", drives_waist=False))
register(ControllerSpec(
    "lqr", LQR, LQRGains, "torque LQR on the upright linearisation",
    tune_space=(GainRange("Q_q1", 1e-2, 1e4), GainRange("Q_q2", 1e-2, 1e4), GainRange("Q_q1d", 1e-2, 1e4),
                GainRange("Q_q2d", 1e-2, 1e4), GainRange("R", 1e-3, 1e2)),
    defaults={"atlas": _lqr_atlas}))
register(ControllerSpec(
    "sliding-torque", SlidingModeTorque, SlidingModeGains,
    "the note's sliding-mode law (eqs. 19-26) as waist torque by computed torque (eq. 8)",
    has_sigma=True, tune_space=_SLIDING_SPACE,
    defaults={"acrobot": _sm_model, "atlas": lambda p: _sm_atlas(p, servo=False)}))
register(ControllerSpec(
    "sliding-pd", SlidingModePD, SlidingModeGains,
    "the note's sliding-mode law through the joint PD position/velocity interface (eqs. 27-28)",
    servo=True, has_sigma=True,
    tune_space=_SLIDING_SPACE + (GainRange("kp", 100.0, 20000.0, unit="N m/rad"),
                                 GainRange("kv", 2.0, 300.0, unit="N m s/rad")),
    defaults={"acrobot": _sm_model, "atlas": _sm_atlas}))
register(ControllerSpec(
    "switching", Switching, SwitchingGains, "the note's switching strategy of Fig 8 (lean, freeze, reverse, ...)"))
register(ControllerSpec(
    "limit-aware", LimitAware, LimitAwareGains,
    "the waist to the capture posture as fast as its angle, rate and torque limits allow (docs/limit-aware.md)",
    servo=True,
    tune_space=(GainRange("aim", 0.5, 1.0), GainRange("capture_rate", 0.2, 3.0),
                GainRange("bandwidth", 10.0, 200.0, unit="rad/s")),
    defaults={"acrobot": _la_model, "atlas": _la_atlas}, limit_gains=_LA_LIMITS))
register(ControllerSpec(
    "oscillation", Oscillation, OscillationGains,
    "open-loop square-wave waist torque of Figs 6-7 (an experiment, not a balance controller)", balance=False))

__all__ = [
    "Command", "JointCommand", "Controller", "KernelController", "ControllerInterfaceError", "GainError", "Passive",
    "LimitAware", "LimitAwareGains", "LQR", "LQRGains", "Oscillation", "OscillationGains", "SlidingModeGains", "SlidingModePD", "SlidingModeTorque",
    "Switching", "SwitchingGains", "make_controller", "linearize_upright", "lqr_gain", "UnknownControllerError",
    "ControllerSpec", "GainRange", "register", "specs", "names", "get", "default_gains", "spec_of", "drives_waist",
    "tune_space", "waist_limits",
    "check_controller", "compiled_kernel",
]
