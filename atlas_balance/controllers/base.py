"""One small controller interface (docs/conventions.md, "Controllers"; docs/extending.md).

A controller is **any object** with two methods:

* ``reset(t0, q, qd, dt)``: start of a run at time t0 [s] from the measured state
  q = (q1, q2) [rad], qd = (q1_dot, q2_dot) [rad/s]; dt is the control period [s];
* ``__call__(t, q, qd) -> Command``: one call per control period on the measured state.

Optional: ``internals`` (a mapping with any of sigma, D, h, g, g_dot, u, phase, b4, read after
each call and recorded), ``name`` and ``describe() -> dict`` (recorded with the run).

The :class:`Command` is what a joint servo of the robot accepts: for the waist (joint 2) a
feed-forward torque and a PD set-point,

    tau2 = tau_ff + kp (q2_ref - q2) + kv (q2d_ref - q2d),   saturated at the torque limit,

so torque controllers set kp = kv = 0 and the PD-interface controller sets tau_ff = 0; and the
same for the stance ankle (joint 1) in ``Command.ankle`` (zero: the note's passive ankle).

Subclassing :class:`Controller` is optional. The built-in controllers are
:class:`KernelController` subclasses: thin objects over a compiled law (``law``), so the
simulators run them in their compiled loops; their ``__call__`` runs the same compiled law.
Any other object runs in the simulators' Python loop, which calls ``reset`` and ``__call__``.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import asdict, field
from typing import ClassVar, NamedTuple

import numpy as np

from ..errors import InputError
from ..model.gravity import GravityModel, fit_gravity_model
from ..model.kernels import S_KP, S_KV, S_QD_REF, S_Q_REF, S_TAU_FF, CMD_ANKLE, CMD_WAIST, N_CMD
from ..model.params import AcrobotParams
from . import kernels as K


class JointCommand(NamedTuple):
    """The servo command of one joint: feed-forward torque [N m], position [rad] and velocity
    [rad/s] set-points, stiffness [N m/rad] and damping [N m s/rad]. All zero: no torque."""

    tau_ff: float = 0.0
    q_ref: float = 0.0
    qd_ref: float = 0.0
    kp: float = 0.0
    kv: float = 0.0

    def torque(self, q: float, qd: float, tau_max: float = math.inf) -> float:
        """The servo's torque at (q, qd): the PD law, a non-finite result commanding no torque,
        clipped to +-tau_max (as the kernels' servo, model.kernels.servo_scalar)."""
        tau = self.tau_ff + self.kp * (self.q_ref - q) + self.kv * (self.qd_ref - qd)
        if not math.isfinite(tau):
            return 0.0
        return float(min(max(tau, -tau_max), tau_max))


PASSIVE = JointCommand()


class Command(NamedTuple):
    """Joint-servo command, held over one control period: the waist (back_bkx, joint 2) fields
    first, then the stance ankle's :class:`JointCommand` (default: passive)."""

    tau_ff: float  # N m
    q2_ref: float  # rad
    q2d_ref: float  # rad/s
    kp: float  # N m/rad
    kv: float  # N m s/rad
    ankle: JointCommand = PASSIVE

    @property
    def waist(self) -> JointCommand:
        return JointCommand(self.tau_ff, self.q2_ref, self.q2d_ref, self.kp, self.kv)

    def torque(self, q2: float, qd2: float, tau_max: float = math.inf) -> float:
        """The waist servo's torque at (q2, q2_dot)."""
        return self.waist.torque(q2, qd2, tau_max)

    def to_vector(self, out=None) -> np.ndarray:
        """The kernels' command vector (model.kernels layout: waist block, ankle block)."""
        v = np.zeros(N_CMD) if out is None else out
        for base, j in ((CMD_WAIST, self.waist), (CMD_ANKLE, self.ankle)):
            v[base + S_TAU_FF], v[base + S_Q_REF], v[base + S_QD_REF] = j.tau_ff, j.q_ref, j.qd_ref
            v[base + S_KP], v[base + S_KV] = j.kp, j.kv
        return v

    @classmethod
    def from_vector(cls, v) -> "Command":
        w, a = CMD_WAIST, CMD_ANKLE
        ankle = JointCommand(*(float(v[a + i]) for i in range(5)))
        return cls(float(v[w + S_TAU_FF]), float(v[w + S_Q_REF]), float(v[w + S_QD_REF]),
                   float(v[w + S_KP]), float(v[w + S_KV]), ankle)


_CLEARED_OUT = np.concatenate([np.zeros(N_CMD), np.full(K.N_OUT - N_CMD, math.nan)])  # what the tick clears to


class GainError(InputError):
    """A controller gain that is out of its admissible range."""


class ControllerInterfaceError(InputError):
    """An object given as a controller that does not have the controller interface."""


def gain(default, unit: str, help: str, *, length: int | None = None, flag: str | None = None):
    """A field of a gains dataclass with its unit and meaning (read by the command line, which
    makes a flag of every gain, and by docs/reports). ``length``: a tuple of that many numbers;
    ``flag``: an extra spelling of the command-line flag."""
    meta = {"unit": unit, "help": help}
    if length is not None:
        meta["length"] = length
    if flag is not None:
        meta["flag"] = flag
    return field(default=default, metadata=meta)


def _positive(name, value, allow_zero=False, allow_inf=False):
    v = float(value)
    if np.isnan(v) or (np.isinf(v) and not allow_inf):
        raise GainError(f"gain {name}={value!r} is not finite")
    if v < 0 or (v == 0 and not allow_zero):
        raise GainError(f"gain {name}={value!r} must be {'>= 0' if allow_zero else '> 0'}")
    return v


def controller_model(params: AcrobotParams, gravity: GravityModel | None = None):
    """The controller's model vector (controllers.kernels ``CM_*`` layout) and its gravity model."""
    if gravity is None:
        gravity = fit_gravity_model(params).model
    cm = np.zeros(K.N_CM)
    cm[K.CM_A], cm[K.CM_B], cm[K.CM_C], cm[K.CM_D], cm[K.CM_E] = params.constants
    cm[K.CM_KG1], cm[K.CM_KG2] = gravity.Kg1, gravity.Kg2
    return cm, gravity


class Controller:
    """Optional base of controllers: documents the interface (see the module docstring).

    A subclass implements ``__call__`` (and ``reset`` if it keeps state); ``stateful`` says
    whether it carries internal state between calls."""

    name: ClassVar[str] = "custom"
    stateful: ClassVar[bool] = True

    def reset(self, t0: float, q, qd, dt: float) -> None:
        """Start a run at time t0 from the measured state; dt is the control period [s]."""

    def __call__(self, t: float, q, qd) -> Command:  # pragma: no cover - interface
        raise NotImplementedError(f"{type(self).__name__} must implement __call__(t, q, qd) -> Command")

    def describe(self) -> dict:
        return {"controller": getattr(self, "name", type(self).__name__)}


class KernelController(Controller):
    """A controller whose law is compiled (:mod:`.kernels`): ``law`` names its step and reset
    functions, ``gain_layout`` the entries of its gains vector, read by the law through index
    constants of the controller's module. The simulators run it in their compiled loops;
    ``__call__`` runs the very same law, so both agree bit for bit."""

    law: ClassVar[K.KernelLaw]
    gain_layout: ClassVar[tuple[str, ...]] = ()
    stateful = False

    def __init__(self, params: AcrobotParams, gains, gravity: GravityModel | None = None):
        self.params = params
        self.gains = gains
        self.model_vector, self.gravity = controller_model(params, gravity)
        self.gain_vector = self._gain_vector()
        self.cstate = np.zeros(K.N_CSTATE)
        self.out = np.zeros(K.N_OUT)
        self.dt = 1e-3

    def kernel_gains(self) -> dict[str, float]:
        """Values of the gains vector by name (default: the gains dataclass fields)."""
        g = self.gains
        return {n: float(getattr(g, n)) for n in self.gain_layout}

    def _gain_vector(self) -> np.ndarray:
        named = self.kernel_gains()
        missing = [n for n in self.gain_layout if n not in named]
        if missing or len(named) != len(self.gain_layout):
            raise GainError(f"{type(self).__name__}: kernel gains {sorted(named)} do not match "
                            f"gain_layout {self.gain_layout}")
        v = np.zeros(K.N_GAINS)
        for i, n in enumerate(self.gain_layout):
            v[i] = named[n]
        return v

    @property
    def kernel(self):
        """(law, model vector, gains vector) for the compiled loops."""
        return self.law, self.model_vector, self.gain_vector

    def _bound(self):
        """The laws as ctypes functions with pointers to this controller's arrays (calling a
        C-callable through ctypes costs ~2 us; through a numba dispatcher ~13 us, most of it
        typing the function argument). Rebound when an array is replaced."""
        b = self.__dict__.get("_binding")
        if b is not None:
            a = b[0]
            if a[0] is self.model_vector and a[1] is self.gain_vector and a[2] is self.cstate and a[3] is self.out:
                return b
        arrays = (self.model_vector, self.gain_vector, self.cstate, self.out)
        for a, n in zip(arrays, (K.N_CM, K.N_GAINS, K.N_CSTATE, K.N_OUT)):
            if a.dtype != np.float64 or not a.flags.c_contiguous or a.shape != (n,):
                raise GainError(f"{type(self).__name__}: kernel arrays must be contiguous float64 of the layouts' sizes")
        step, reset = self.law.functions
        ptrs = tuple(a.ctypes.data_as(ctypes.POINTER(ctypes.c_double)) for a in arrays)
        b = self._binding = (arrays, step.ctypes, reset.ctypes, ptrs)
        return b

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("_binding", None)  # ctypes pointers: rebuilt on first use
        return state

    def reset(self, t0: float, q, qd, dt: float) -> None:
        self.dt = float(dt)
        _, _, c_reset, (cm, gains, cs, _) = self._bound()
        self.cstate[:] = 0.0
        c_reset(cm, gains, cs, float(t0), float(q[0]), float(q[1]), float(qd[0]), float(qd[1]))

    def step_into(self, t: float, q1: float, q2: float, qd1: float, qd2: float) -> np.ndarray:
        """One call of the compiled law on scalars, into ``self.out`` (command then internals,
        controllers.kernels layout), returned: what ``__call__`` does without building a
        Command, for Python loops that read the vector (the 3D Atlas loop)."""
        _, c_step, _, (cm, gains, cs, out) = self._bound()
        np.copyto(self.out, _CLEARED_OUT)
        c_step(cm, gains, cs, t, self.dt, q1, q2, qd1, qd2, out)
        return self.out

    def __call__(self, t: float, q, qd) -> Command:
        v = self.step_into(float(t), float(q[0]), float(q[1]), float(qd[0]), float(qd[1]))[:N_CMD].tolist()
        if v[5] or v[6] or v[7] or v[8] or v[9]:
            return Command(v[0], v[1], v[2], v[3], v[4], JointCommand(v[5], v[6], v[7], v[8], v[9]))
        return Command(v[0], v[1], v[2], v[3], v[4])

    @property
    def internals(self) -> dict[str, float]:
        """Internals of the last call: sigma, x = [D, h, g, g_dot], u, phase, b4."""
        return {n: float(self.out[K.OUT_SIGMA + i]) for i, n in enumerate(K.INTERNAL_NAMES)}

    def describe(self) -> dict:
        g = self.gains
        gains = asdict(g) if g is not None and hasattr(g, "__dataclass_fields__") else {}
        return {
            "controller": self.name,
            "gains": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in gains.items()},
            "gravity_model": {"Kg1": self.gravity.Kg1, "Kg2": self.gravity.Kg2},
            "model_params": self.params.to_dict(),
        }


def compiled_kernel(controller):
    """The controller's (law, model vector, gains vector) when the compiled loops may run it:
    a :class:`KernelController` whose ``reset`` and ``__call__`` are the kernel's own. A
    subclass that overrides either runs in the Python loop, calling what it defines."""
    cls = type(controller)
    if (isinstance(controller, KernelController) and cls.__call__ is KernelController.__call__
            and cls.reset is KernelController.reset):
        return controller.kernel
    return None


_INTERFACE = {"reset": ("t0", "q", "qd", "dt"), "__call__": ("t", "q", "qd")}


def check_controller(controller) -> None:
    """ControllerInterfaceError naming what ``controller`` lacks of the interface: a method, or
    a method that cannot be called with the interface's arguments."""
    if isinstance(controller, str):
        raise ControllerInterfaceError(f"controller {controller!r} is a name, not a controller object: "
                                       f"make_controller({controller!r}, params) builds it")
    if isinstance(controller, type):
        raise ControllerInterfaceError(f"controller {controller.__name__} is a class, not a controller object: "
                                       f"build one, e.g. {controller.__name__}(params)")
    missing = [m for m in _INTERFACE if not callable(getattr(controller, m, None))]
    if missing:
        raise ControllerInterfaceError(
            f"controller {controller!r} ({type(controller).__name__}) lacks {' and '.join(missing)}: a controller "
            "needs reset(t0, q, qd, dt) and __call__(t, q, qd) -> Command (docs/extending.md)")
    if compiled_kernel(controller) is not None:  # the kernel's own methods
        return
    import inspect

    for method, args in _INTERFACE.items():
        try:
            sig = inspect.signature(getattr(controller, method))
        except (TypeError, ValueError):  # no signature to read (a builtin): it is tried at run time
            continue
        try:
            sig.bind(*args)
        except TypeError:
            raise ControllerInterfaceError(
                f"controller {type(controller).__name__}: {method}{sig} cannot be called as "
                f"{method}({', '.join(args)}) (docs/extending.md)") from None


def describe_controller(controller) -> dict:
    """What is recorded about a controller with a run."""
    d = getattr(controller, "describe", None)
    if callable(d):
        out = dict(d())
    else:
        out = {}
    out.setdefault("controller", getattr(controller, "name", type(controller).__name__))
    return out


# ------------------------------------------------------------------ passive: no control


@K.law(K.STEP_SIG)
def passive_step(cm_p, gains_p, cs_p, t, dt, q1, q2, qd1, qd2, out_p):
    cm, _, _ = K.arrays(cm_p, gains_p, cs_p)
    K.transformed_state(cm, q1, q2, qd1, qd2, K.out_array(out_p))


@K.law(K.RESET_SIG)
def no_reset(cm_p, gains_p, cs_p, t0, q1, q2, qd1, qd2):
    pass


class Passive(KernelController):
    """No control: zero waist torque ("none")."""

    name = "none"
    law = K.KernelLaw.of(passive_step, no_reset)

    def __init__(self, params: AcrobotParams, gains=None, gravity=None):
        super().__init__(params, gains, gravity)
