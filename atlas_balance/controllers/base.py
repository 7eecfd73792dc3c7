"""One small controller interface (see docs/conventions.md, "Controllers").

Every controller is called as ``controller(t, q, qd) -> Command`` once per control period,
after ``controller.reset(t0, q, qd, dt)``. The :class:`Command` is what a joint servo of the
robot accepts: a feed-forward torque and a PD set-point,

    tau2 = tau_ff + kp (q2_ref - q2) + kv (q2d_ref - q2d),   saturated at the torque limit,

so torque controllers set kp = kv = 0 and the PD-interface controller sets tau_ff = 0.
Controllers are thin wrappers over compiled kernels (:mod:`.kernels`); ``stateful`` says
whether they carry internal state between calls.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import NamedTuple

import numpy as np

from ..errors import InputError
from ..model.gravity import GravityModel, fit_gravity_model
from ..model.params import AcrobotParams
from . import kernels as K


class Command(NamedTuple):
    """Joint-servo command for the waist (back_bkx), held over one control period."""

    tau_ff: float  # N m
    q2_ref: float  # rad
    q2d_ref: float  # rad/s
    kp: float  # N m/rad
    kv: float  # N m s/rad

    def torque(self, q2: float, qd2: float, tau_max: float = float("inf")) -> float:
        tau = self.tau_ff + self.kp * (self.q2_ref - q2) + self.kv * (self.q2d_ref - qd2)
        return float(min(max(tau, -tau_max), tau_max))


class GainError(InputError):
    """A controller gain that is out of its admissible range."""


def _positive(name, value, allow_zero=False, allow_inf=False):
    v = float(value)
    if np.isnan(v) or (np.isinf(v) and not allow_inf):
        raise GainError(f"gain {name}={value!r} is not finite")
    if v < 0 or (v == 0 and not allow_zero):
        raise GainError(f"gain {name}={value!r} must be {'>= 0' if allow_zero else '> 0'}")
    return v


def controller_model(params: AcrobotParams, gravity: GravityModel | None = None):
    """The controller's model vector (a, b, c, d, e, Kg1, Kg2) and the gravity model used."""
    if gravity is None:
        gravity = fit_gravity_model(params).model
    return np.array([*params.constants, gravity.Kg1, gravity.Kg2], dtype=np.float64), gravity


class Controller:
    """Base of all controllers: holds the kernel kind, model, gains and internal state."""

    name = "base"
    kind = K.KIND_NONE
    stateful = False

    def __init__(self, params: AcrobotParams, gains, gravity: GravityModel | None = None):
        self.params = params
        self.gains = gains
        self.model_vector, self.gravity = controller_model(params, gravity)
        self.gain_vector = np.asarray(self._gain_vector(), dtype=np.float64)
        self.cstate = np.zeros(K.N_CSTATE)
        self.out = np.zeros(K.N_OUT)
        self.dt = 1e-3

    def _gain_vector(self):
        return [0.0]

    def reset(self, t0: float, q, qd, dt: float) -> None:
        """Start a run at time t0 from the measured state; dt is the control period [s]."""
        self.dt = float(dt)
        K.control_reset(
            self.kind, self.model_vector, self.gain_vector, self.cstate, float(t0),
            float(q[0]), float(q[1]), float(qd[0]), float(qd[1]),
        )

    def __call__(self, t: float, q, qd) -> Command:
        K.control_step(
            self.kind, self.model_vector, self.gain_vector, self.cstate, float(t), self.dt,
            float(q[0]), float(q[1]), float(qd[0]), float(qd[1]), self.out,
        )
        o = self.out
        return Command(o[0], o[1], o[2], o[3], o[4])

    @property
    def internals(self) -> dict[str, float]:
        """Internals of the last call: sigma, x = [D, h, g, g_dot], u, phase, b4."""
        return {n: float(self.out[5 + i]) for i, n in enumerate(K.INTERNAL_NAMES)}

    def describe(self) -> dict:
        g = self.gains
        gains = asdict(g) if g is not None and hasattr(g, "__dataclass_fields__") else {}
        return {
            "controller": self.name,
            "gains": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in gains.items()},
            "gravity_model": {"Kg1": self.gravity.Kg1, "Kg2": self.gravity.Kg2},
            "model_params": self.params.to_dict(),
        }


class Passive(Controller):
    """No control: zero waist torque ("none")."""

    name = "none"
    kind = K.KIND_NONE

    def __init__(self, params: AcrobotParams, gains=None, gravity=None):
        super().__init__(params, gains, gravity)
