"""The compiled half of the controller interface: the kernel-law signature, the named layouts of
the vectors a law reads and writes, and the numerical pieces several laws share.

A compiled controller is a pair of C-callable functions (numba ``cfunc``) with the fixed
signatures :data:`STEP_SIG` and :data:`RESET_SIG`, declared with ``@law(STEP_SIG)`` and
``@law(RESET_SIG)`` in the controller's own module. The simulation loops take the pair as
first-class function arguments (numba ``FunctionType``), so one compiled loop runs every law,
is cached once on disk, and a new compiled controller needs no edit here or in the loops.

Vectors (float64, read through the index constants, never by bare numbers):

* ``cm`` (float64[N_CM]), the controller's model — which may differ from the plant's
  (robustness studies): ``CM_A`` … ``CM_E`` (a…e of eqs. 1-3), ``CM_KG1``, ``CM_KG2`` (the
  gravity-load model g = Kg1 q1 + Kg2 q2, eq. 4 with g = -g(1), docs/conventions.md), then
  what the state estimator leaves uncertain about the fall: ``CM_P_QQ``, ``CM_P_QH``,
  ``CM_P_HH``, the covariance of the reduced lean Q and the momentum h
  (estimation.kalman.mode_covariance; 0: the state is known exactly). The loop writes them
  each tick when an estimator runs.
* ``gains`` (float64[N_GAINS]): the controller's own layout, named by its ``gain_layout``
  (index constants in its module); unused entries are 0.
* ``cs`` (float64[N_CSTATE]): the controller's internal state between calls (its module names
  the entries); reset by the reset law at the start of a run.
* ``out`` (float64[N_OUT]): the servo command (``N_CMD`` entries: the waist block at
  ``OUT_TAU_FF`` … ``OUT_KV``, the ankle block after it, see :mod:`atlas_balance.model.kernels`)
  then the internals ``OUT_SIGMA``, ``OUT_D``, ``OUT_H``, ``OUT_G``, ``OUT_G_DOT``, ``OUT_U``
  (commanded q2_ddot), ``OUT_PHASE``, ``OUT_B4``, then the estimate ``OUT_ESTIMATE`` ...
  (estimation.kalman.ESTIMATE_NAMES, written by the loop when an estimator runs). Before each
  step the tick sets the command to 0 and the rest to NaN; a law writes what it has.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass

from numba import carray, cfunc, njit, types
from numba.extending import intrinsic

from ..model.kernels import CMD_WAIST, N_CMD, S_KP, S_KV, S_QD_REF, S_Q_REF, S_TAU_FF, inertia_terms

# controller model vector
CM_LAYOUT = ("a", "b", "c", "d", "e", "Kg1", "Kg2", "P_QQ", "P_QH", "P_HH")
CM_A, CM_B, CM_C, CM_D, CM_E, CM_KG1, CM_KG2, CM_P_QQ, CM_P_QH, CM_P_HH = range(len(CM_LAYOUT))
N_CM = len(CM_LAYOUT)

# output vector: command, then internals
OUT_TAU_FF = CMD_WAIST + S_TAU_FF
OUT_Q2_REF = CMD_WAIST + S_Q_REF
OUT_Q2D_REF = CMD_WAIST + S_QD_REF
OUT_KP = CMD_WAIST + S_KP
OUT_KV = CMD_WAIST + S_KV
INTERNAL_NAMES = ("sigma", "D", "h", "g", "g_dot", "u", "phase", "b4")
OUT_SIGMA, OUT_D, OUT_H, OUT_G, OUT_G_DOT, OUT_U, OUT_PHASE, OUT_B4 = range(N_CMD, N_CMD + 8)
#: the state estimate the loop hands the controller, and its uncertainty (estimation.kalman fills it)
ESTIMATE_NAMES = ("q1_hat", "q1_dot_hat", "offset_hat", "q1_sd", "q1_dot_sd", "offset_sd",
                  "P_QQ", "P_Qh", "P_Qbeta", "P_hh", "P_hbeta", "P_betabeta")  # then the filter's covariance of (Q, h, beta)
OUT_ESTIMATE = N_CMD + len(INTERNAL_NAMES)
N_OUT = OUT_ESTIMATE + len(ESTIMATE_NAMES)

N_GAINS = 20  # room in every gains vector (the largest layout, limit-aware's, has 17)
N_CSTATE = 8

_P = types.CPointer(types.float64)
_F = types.float64
#: step(cm, gains, cs, t, dt, q1, q2, q1_dot, q2_dot, out): one control call on the measured state
STEP_SIG = types.void(_P, _P, _P, _F, _F, _F, _F, _F, _F, _P)
#: reset(cm, gains, cs, t0, q1, q2, q1_dot, q2_dot): start of a run from the measured state
RESET_SIG = types.void(_P, _P, _P, _F, _F, _F, _F, _F)


def law(sig):
    """Decorator of a controller law: ``@law(STEP_SIG)`` or ``@law(RESET_SIG)`` compiles the
    function as a C-callable (numba ``cfunc``, cached, numpy error model). Inside, get numpy views
    of the pointers with :func:`arrays`."""
    return cfunc(sig, cache=True, error_model="numpy")


@njit(cache=True, error_model="numpy", inline="always")
def arrays(cm_p, gains_p, cs_p):
    """(cm, gains, cs) numpy views of a law's pointer arguments."""
    return carray(cm_p, (N_CM,)), carray(gains_p, (N_GAINS,)), carray(cs_p, (N_CSTATE,))


@njit(cache=True, error_model="numpy", inline="always")
def out_array(out_p):
    return carray(out_p, (N_OUT,))


@dataclass(frozen=True)
class KernelLaw:
    """A compiled controller's laws by import path ("module:name"), so that worker processes
    and Dask workers can find them (compiled functions themselves cannot be pickled)."""

    step: str
    reset: str

    @classmethod
    def of(cls, step, reset) -> "KernelLaw":
        return cls(_path_of(step), _path_of(reset))

    @property
    def functions(self):
        """(step, reset) compiled functions."""
        return _resolve(self.step), _resolve(self.reset)


def _path_of(fn) -> str:
    py = getattr(fn, "_pyfunc", fn)
    return f"{py.__module__}:{py.__name__}"


_RESOLVED: dict = {}


def _resolve(path: str):
    fn = _RESOLVED.get(path)
    if fn is None:
        module, _, name = path.partition(":")
        fn = getattr(importlib.import_module(module), name)
        _RESOLVED[path] = fn
    return fn


# ------------------------------------------------------------------ the tick


@njit(cache=True, error_model="numpy", inline="always")
def clear_out(out):
    """Command 0, internals NaN: what a law that writes nothing leaves."""
    for j in range(N_CMD):
        out[j] = 0.0
    for j in range(N_CMD, N_OUT):
        out[j] = math.nan


@intrinsic
def data_pointer(typingctx, arr):
    """The data pointer of a float64 array, as a law's pointer argument. Not ``arr.ctypes``:
    that builds an object holding a reference to the array, and the atomic increment and
    decrement of four arrays' reference counts around each law call were most of what the
    plug-in call cost the lane loop (benchmarks/README.md, "The cost of the plug-in call"). The
    pointer is valid while the caller holds the array, which it does for the call."""
    if not (isinstance(arr, types.Array) and arr.dtype == types.float64 and arr.layout == "C"):
        return None

    def codegen(context, builder, sig, args):
        return context.make_array(sig.args[0])(context, builder, args[0]).data

    return types.CPointer(types.float64)(arr), codegen


@njit(cache=True, error_model="numpy", inline="always")
def kernel_step(step, cm, gains, cs, t, dt, q1, q2, qd1, qd2, out):
    """One call of a compiled step law (``out`` cleared first); the one control call of every
    compiled loop and of :meth:`KernelController.__call__`."""
    clear_out(out)
    step(data_pointer(cm), data_pointer(gains), data_pointer(cs), t, dt, q1, q2, qd1, qd2, data_pointer(out))


@njit(cache=True, error_model="numpy", inline="always")
def kernel_reset(reset, cm, gains, cs, t0, q1, q2, qd1, qd2):
    for i in range(cs.shape[0]):
        cs[i] = 0.0
    reset(data_pointer(cm), data_pointer(gains), data_pointer(cs), t0, q1, q2, qd1, qd2)


# ------------------------------------------------------------------ shared numerics


@njit(cache=True, error_model="numpy", inline="always")
def transformed_state(cm, q1, q2, qd1, qd2, out):
    """Fill D, h, g, g_dot, b4 of eqs. 12/15 into out; return (m11, m12, b4, a43)."""
    a, b, c = cm[CM_A], cm[CM_B], cm[CM_C]
    Kg1, Kg2 = cm[CM_KG1], cm[CM_KG2]
    m11, m12, _ = inertia_terms(a, b, c, math.cos(q2))
    out[OUT_D] = m11 * q1 + m12 * q2  # D, eq. 10
    out[OUT_H] = m11 * qd1 + m12 * qd2  # h, eq. 5
    out[OUT_G] = Kg1 * q1 + Kg2 * q2  # g = -g(1), eq. 4/12
    out[OUT_G_DOT] = Kg1 * qd1 + Kg2 * qd2  # g_dot
    a43 = Kg1 / m11  # eq. 15
    b4 = Kg2 - Kg1 * m12 / m11  # eq. 15
    out[OUT_B4] = b4
    return m11, m12, b4, a43


@njit(cache=True, error_model="numpy", inline="always")
def waist_bias(a, b, c, d, e, q1, q2, qd1, qd2):
    """(beta, minv22) of q2_ddot = beta + minv22 tau2 for the model a..e (eq. 8's bias and gain)."""
    s2 = math.sin(q2)
    m11, m12, det = inertia_terms(a, b, c, math.cos(q2))
    cv1 = -c * s2 * (2.0 * qd1 * qd2 + qd2 * qd2)
    cv2 = c * s2 * qd1 * qd1
    s12 = e * math.sin(q1 + q2)
    g1 = d * math.sin(q1) + s12
    g2 = s12
    minv21 = -m12 / det
    minv22 = m11 / det
    return minv21 * (-cv1 - g1) + minv22 * (-cv2 - g2), minv22


@njit(cache=True, error_model="numpy")
def computed_torque(cm, q1, q2, qd1, qd2, q2dd):
    """tau2 achieving q2_ddot = q2dd under the controller's model (eq. 8)."""
    beta, minv22 = waist_bias(cm[CM_A], cm[CM_B], cm[CM_C], cm[CM_D], cm[CM_E], q1, q2, qd1, qd2)
    return (q2dd - beta) / minv22
