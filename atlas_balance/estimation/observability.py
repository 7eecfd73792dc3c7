"""Which model errors a Kalman filter can estimate: a rank test of the upright linearisation.

Conventions: ``docs/conventions.md``. The base state is x = (q1, q2, q1_dot, q2_dot), linearised
about upright (q = qd = 0, the balance with zero ankle torque) by the package's one upright
linearisation, :func:`atlas_balance.model.state_space.linearize_upright` (M0 x_ddot + dG/dq q =
[0, 1] tau2). Model errors are constant states (zero dynamics; a random walk in a filter, the same
A for the rank test), each entering as a generalised force f on the right-hand side of
M0 q_ddot = ... + f, or in the measurement (SI units, positive to the robot's left):

* ``lean_bias`` beta [rad]: the IMU's lean reads q1 + beta (the rate gyro is unbiased);
* ``com_offset`` delta [m]: the upper-body (link 2) centre of mass sits delta to the left of link
  2's axis. Its height carries -delta sin(q1 + q2), so V gains -m2 g delta sin(q1 + q2) and
  G = dV/dq gains -m2 g delta cos(q1 + q2) ~ -m2 g delta on G1 and G2 alike: f = m2 g delta (1, 1).
  (A lower-body COM offset adds to G1 alone, the same column as ``ankle_force``: not a state of
  its own.)
* ``ankle_force`` F [N m]: a constant external torque about the ankle (a push, the foot's
  contact), f = (F, 0), the q1 row only;
* ``waist_torque_bias`` w [N m]: a constant error of the waist torque (the servo's offset or
  friction), f = (0, w), the q2 row only.

Measurements: ``imu`` = (q1 + beta, q1_dot), ``encoder`` = (q2, q2_dot). ``torque_known``: True,
the commanded tau2 is an input of the model (B); False, the waist torque is unknown: tau2 is no
input and its deviation is an unknown constant (random-walk) state, the ``waist_torque_bias``
column (added if not listed). So torque_known=False and torque_known=True with
``waist_torque_bias`` listed give the same test. An arbitrary (not constant) unknown torque
leaves only the q1 row's information, which gives the same unobservable combinations here
(tests/test_observability.py checks the waist-driven form).

The closed form behind the results (q1 = y - beta with y the IMU lean; the robot at rest): the
q1 row observes (d + e) beta + m2 g delta + F, the q2 row (only if the torque is known)
e beta + m2 g delta + w. That is the rest line of docs/estimation.md: with zero ankle torque the
robot rests only where g(1) = 0, and a lean bias, a COM offset and an ankle force all shift that
line alike; the waist's torque balance is the second, independent look, lost with a waist torque
bias.

The rank is decided on the observability matrix O = [C; CA; ...; CA^(n-1)] in balanced units
(time in units of 1/omega, omega the spectral radius of A, and every column scaled to unit
2-norm; the same rank and null space as O), so its singular values, reported relative to the
largest, do not depend on the states' units (and the blocks C A^k do not grow with k); a
near-unobservable combination shows as a tiny relative singular value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.params import AcrobotParams
from ..model.state_space import linearize_upright

#: base state names (docs/conventions.md's state order)
BASE_STATES = ("q1", "q2", "q1_dot", "q2_dot")
#: the model errors this module knows (in the order they are appended to the state)
MODEL_ERRORS = ("lean_bias", "com_offset", "ankle_force", "waist_torque_bias")
#: measurement sets: name -> what they measure
MEASUREMENTS = {"imu": ("lean q1 + lean_bias", "lean rate q1_dot"), "encoder": ("q2", "q2_dot")}
#: relative singular value below which a direction counts as unobservable
RTOL = 1e-9


class ObservabilityError(InputError):
    """A model-error or measurement name, or a system, the rank test cannot use."""


@dataclass(frozen=True)
class ObservabilityResult:
    """The rank test of one system.

    rank / n_states: the observability matrix's (numerical) rank and the number of states;
    observable: rank == n_states; state_names: the states, in order; unobservable_directions:
    a basis of the null space of the observability matrix, one dict state -> coefficient per
    direction (SI units; entries below 1e-9 of the direction, in balanced units, zeroed;
    scaled so the first model error with a nonzero coefficient is 1, else the largest entry is
    1; several directions are in reduced echelon form); singular_values: the balanced
    observability matrix's singular values relative to the largest, descending. The case's
    model_errors, measurements, torque_known and label describe what was tested."""

    rank: int
    n_states: int
    state_names: tuple
    unobservable_directions: tuple
    singular_values: tuple
    model_errors: tuple = ()
    measurements: tuple = ()
    torque_known: bool = True
    label: str = ""

    @property
    def observable(self) -> bool:
        return self.rank == self.n_states

    @property
    def smallest_singular_value(self) -> float:
        """The smallest relative singular value: how near to unobservable the system is."""
        return self.singular_values[-1]

    def combination(self, direction: int = 0, precision: int = 4) -> str:
        """A direction as text, e.g. ``q1 = -1, lean_bias = 1, com_offset = 2``."""
        d = self.unobservable_directions[direction]
        return ", ".join(f"{k} = {v:.{precision}g}" for k, v in d.items())


def observability_matrix(A, C) -> np.ndarray:
    """O = [C; C A; ...; C A^(n-1)] of x_dot = A x, y = C x."""
    A = np.asarray(A, dtype=float)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    n = A.shape[0]
    if A.shape != (n, n) or C.shape[1] != n:
        raise ObservabilityError(f"system shapes A {A.shape} and C {C.shape} do not fit (A n x n, C m x n)")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(C))):
        raise ObservabilityError("system matrices A and C must be finite")
    blocks, row = [], C
    for _ in range(n):
        blocks.append(row)
        row = row @ A
    return np.vstack(blocks)


def _equilibrate(A, C):
    """(W, S): the observability matrix in balanced units, W = T O S with the same rank and
    null space as O (null(O) = S null(W)): time measured in 1/omega, omega the spectral radius
    of A (1 if A is nilpotent), so the blocks C (A/omega)^k do not grow with k (T, a row scaling);
    then every column scaled to unit 2-norm (S), so W does not depend on the states' units."""
    A = np.asarray(A, dtype=float)
    radius = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
    omega = radius if radius > 0 and np.isfinite(radius) else 1.0
    W = observability_matrix(A / omega, C)
    cn = np.linalg.norm(W, axis=0)
    cn[cn == 0] = 1.0
    return W / cn, 1.0 / cn


def _echelon(N, tol=1e-12):
    """Columns of N (a null-space basis) recombined into reduced echelon form (deterministic)."""
    M = N.T.copy()
    k, n = M.shape
    r = 0
    for c in range(n):
        if r == k:
            break
        p = r + int(np.argmax(np.abs(M[r:, c])))
        if abs(M[p, c]) <= tol:
            continue
        M[[r, p]] = M[[p, r]]
        M[r] /= M[r, c]
        for i in range(k):
            if i != r:
                M[i] -= M[i, c] * M[r]
        r += 1
    return M.T


def rank_test(A, C, state_names=None, rtol: float = RTOL) -> ObservabilityResult:
    """The observability rank test of x_dot = A x, y = C x (any linear system).

    Rank = the number of relative singular values of the balanced observability matrix
    above ``rtol``; the unobservable directions span its null space (see ObservabilityResult).
    """
    n = observability_matrix(A, C).shape[1]  # checks the shapes

    names = tuple(state_names) if state_names is not None else tuple(f"x{i + 1}" for i in range(n))
    if len(names) != n:
        raise ObservabilityError(f"state_names has {len(names)} names for {n} states")
    if not 0 < rtol < 1:
        raise ObservabilityError(f"rtol={rtol!r} must be in (0, 1)")
    W, S = _equilibrate(A, C)
    _, s, Vt = np.linalg.svd(W)
    s_full = np.zeros(n)
    s_full[: len(s)] = s
    rel = s_full / s_full[0] if s_full[0] > 0 else s_full
    rank = int(np.sum(rel > rtol))
    N = Vt[rank:].T  # balanced null-space basis, n x (n - rank)
    directions = []
    if N.shape[1]:
        E = _echelon(N)
        for j in range(E.shape[1]):
            v = E[:, j]
            v = np.where(np.abs(v) < 1e-9 * np.max(np.abs(v)), 0.0, v) * S  # SI units
            errs = [i for i in range(n) if names[i] not in BASE_STATES and v[i] != 0.0]
            v = v / (v[errs[0]] if errs else v[int(np.argmax(np.abs(v)))])
            directions.append({names[i]: float(v[i]) for i in range(n) if v[i] != 0.0})
    return ObservabilityResult(rank=rank, n_states=n, state_names=names,
                               unobservable_directions=tuple(directions),
                               singular_values=tuple(float(x) for x in rel))


def _names(values, allowed, what):
    if isinstance(values, str):
        values = (values,)
    values = tuple(values)
    bad = [v for v in values if v not in allowed]
    if bad:
        raise ObservabilityError(f"unknown {what} {bad[0]!r} (use {', '.join(allowed)})")
    dup = sorted({v for v in values if values.count(v) > 1})
    if dup:
        raise ObservabilityError(f"{what} {dup[0]!r} is listed twice")
    return values


def linearised_system(params: AcrobotParams, model_errors=(), measurements=("imu", "encoder"),
                      torque_known: bool = True):
    """(A, B, C, state_names) of the upright linearisation augmented with ``model_errors``.

    States: q1, q2, q1_dot, q2_dot, then the model errors in ``MODEL_ERRORS`` order (with
    ``waist_torque_bias`` added when ``torque_known`` is False). B is the tau2 column (n x 1),
    or n x 0 when the torque is not known. C stacks the measurement sets' rows in the order
    given. ObservabilityError naming an unknown model error or measurement."""
    if not isinstance(params, AcrobotParams):
        raise ObservabilityError(f"params must be AcrobotParams, got {type(params).__name__}")
    errors = _names(model_errors, MODEL_ERRORS, "model error")
    meas = _names(measurements, tuple(MEASUREMENTS), "measurement")
    if not meas:
        raise ObservabilityError("measurements is empty (use imu and/or encoder)")
    if not torque_known and "waist_torque_bias" not in errors:
        errors = errors + ("waist_torque_bias",)
    errors = tuple(e for e in MODEL_ERRORS if e in errors)
    A0, B0 = linearize_upright(params)
    a, b, c, _, _ = params.constants
    Minv = np.linalg.inv(np.array([[a + b + 2 * c, b + c], [b + c, b]]))  # M0^-1, as linearize_upright's
    force = {"com_offset": params.m2 * params.g * np.array([1.0, 1.0]),
             "ankle_force": np.array([1.0, 0.0]), "waist_torque_bias": np.array([0.0, 1.0])}
    n = 4 + len(errors)
    A = np.zeros((n, n))
    A[:4, :4] = A0
    for k, name in enumerate(errors):
        if name in force:
            A[2:4, 4 + k] = Minv @ force[name]
    B = np.zeros((n, 1)) if torque_known else np.zeros((n, 0))
    if torque_known:
        B[:4] = B0
    rows = []
    for m in meas:
        if m == "imu":
            lean = np.zeros(n)
            lean[0] = 1.0
            if "lean_bias" in errors:
                lean[4 + errors.index("lean_bias")] = 1.0
            rate = np.zeros(n)
            rate[2] = 1.0
            rows += [lean, rate]
        else:
            rows += [np.eye(n)[1], np.eye(n)[3]]
    return A, B, np.array(rows), BASE_STATES + errors


def observability(params: AcrobotParams, model_errors=(), measurements=("imu", "encoder"),
                  torque_known: bool = True, label: str = "", rtol: float = RTOL) -> ObservabilityResult:
    """The rank test of :func:`linearised_system` (see the module docstring for the model)."""
    A, _, C, names = linearised_system(params, model_errors, measurements, torque_known)
    r = rank_test(A, C, names, rtol)
    return ObservabilityResult(rank=r.rank, n_states=r.n_states, state_names=r.state_names,
                               unobservable_directions=r.unobservable_directions,
                               singular_values=r.singular_values,
                               model_errors=_names(model_errors, MODEL_ERRORS, "model error"),
                               measurements=_names(measurements, tuple(MEASUREMENTS), "measurement"),
                               torque_known=bool(torque_known), label=label)


#: the design doc's cases: label -> (model errors, torque known); measured with imu + encoder
TABLE_CASES = (
    ("a", ("lean_bias",), True),
    ("b", ("lean_bias", "com_offset"), True),
    ("c", ("lean_bias", "ankle_force"), True),
    ("d", ("lean_bias", "com_offset", "ankle_force"), True),
    ("e", ("lean_bias", "com_offset"), False),
)


def observability_table(params: AcrobotParams, measurements=("imu", "encoder")) -> list:
    """The cases (a)-(e) of docs/estimation.md, in order (``TABLE_CASES``)."""
    return [observability(params, errs, measurements, known, label=lab) for lab, errs, known in TABLE_CASES]


def closed_form_directions(params: AcrobotParams) -> dict:
    """The unobservable directions the closed form predicts (module docstring), per unit of
    lean_bias, for the rank-deficient cases: (d) q1 = -1, com_offset = Lc2, ankle_force = -d;
    (e) q1 = -1, com_offset = -(d + e)/(m2 g), waist_torque_bias = d."""
    _, _, _, d, e = params.constants
    m2g = params.m2 * params.g
    return {
        "d": {"q1": -1.0, "lean_bias": 1.0, "com_offset": -e / m2g, "ankle_force": -d},
        "e": {"q1": -1.0, "lean_bias": 1.0, "com_offset": -(d + e) / m2g, "waist_torque_bias": d},
    }


def format_table(results) -> str:
    """A markdown table of results: case, model errors, torque, rank / n, the smallest relative
    singular value, the unobservable combination."""
    lines = ["| case | model errors | torque | rank / n | smallest rel. s.v. | unobservable direction |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in results:
        errs = ", ".join(r.model_errors) + ("" if r.torque_known else " (+ waist_torque_bias)")
        sv = r.singular_values[-1]
        combo = "; ".join(r.combination(i) for i in range(len(r.unobservable_directions))) or "none"
        lines.append(f"| ({r.label}) | {errs} | {'known' if r.torque_known else 'unknown'} | "
                     f"{r.rank} / {r.n_states} | {sv:.2g} | {combo} |")
    return "\n".join(lines)
