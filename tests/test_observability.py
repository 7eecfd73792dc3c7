"""estimation.observability: the rank test of the upright linearisation with model-error states
(docs/estimation.md). The results are checked against the closed form of the module docstring:
the q1 row observes (d + e) beta + m2 g delta + F, the q2 row (torque known) e beta + m2 g delta + w."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atlas_balance import AcrobotParams
from atlas_balance.errors import InputError
from atlas_balance.estimation import (
    MODEL_ERRORS, ObservabilityError, linearised_system, observability, observability_matrix,
    observability_table, rank_test,
)
from atlas_balance.estimation.observability import closed_form_directions
from atlas_balance.model.state_space import linearize_upright

#: an Atlas-like acrobot (the v5 URDF's identification, rounded) for when the URDF is absent
ATLAS_LIKE = AcrobotParams(m1=46.39, m2=125.508, L1=1.0798, Lc1=0.6249, Lc2=0.3033, Ic1=4.407, Ic2=14.098,
                           robot="atlas")


def _kernel_residual(A, C, v):
    """|O v| relative to sum |O_ij| |v_j|: ~1e-16 for a true null direction, whatever the units."""
    O = observability_matrix(A, C)
    return np.max(np.abs(O @ v) / (np.abs(O) @ np.abs(v) + 1e-300))


def _vector(result, direction):
    return np.array([direction.get(n, 0.0) for n in result.state_names])


# ----------------------------------------------------------------------------- the rank function


def test_observability_matrix_by_hand():
    A = np.array([[0.0, 1.0], [-2.0, -3.0]])
    C = np.array([[1.0, 0.0]])
    assert np.array_equal(observability_matrix(A, C), np.array([[1.0, 0.0], [0.0, 1.0]]))
    C2 = np.array([[0.0, 1.0]])
    assert np.array_equal(observability_matrix(A, C2), np.array([[0.0, 1.0], [-2.0, -3.0]]))


def test_double_integrator():
    """The textbook case: position measured, observable; velocity measured, the position is not."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    r = rank_test(A, [[1.0, 0.0]], ("x", "v"))
    assert (r.rank, r.observable, r.unobservable_directions) == (2, True, ())
    r = rank_test(A, [[0.0, 1.0]], ("x", "v"))
    assert (r.rank, r.observable) == (1, False)
    assert r.unobservable_directions == ({"x": pytest.approx(1.0)},)
    assert r.singular_values[-1] < 1e-12


def test_two_identical_oscillators_measured_by_their_sum():
    """Two identical undamped oscillators seen through x1 + x2: only the sum is observable (rank 2
    of 4), the difference (x1 - x2, v1 - v2) is not; detuned, all four are."""
    def system(w2):
        A = np.zeros((4, 4))
        A[0, 2] = A[1, 3] = 1.0
        A[2, 0], A[3, 1] = -1.0, -w2
        return A, np.array([[1.0, 1.0, 0.0, 0.0]])

    r = rank_test(*system(1.0), ("x1", "x2", "v1", "v2"))
    assert r.rank == 2
    assert len(r.unobservable_directions) == 2
    assert r.unobservable_directions[0] == pytest.approx({"x1": 1.0, "x2": -1.0})
    assert r.unobservable_directions[1] == pytest.approx({"v1": 1.0, "v2": -1.0})
    assert rank_test(*system(1.5)).rank == 4


def test_near_unobservable_shows_as_a_small_singular_value():
    """Detuning eps: observable, but the smallest relative singular value shrinks with eps."""
    def smallest(eps):
        A = np.zeros((4, 4))
        A[0, 2] = A[1, 3] = 1.0
        A[2, 0], A[3, 1] = -1.0, -(1.0 + eps)
        return rank_test(A, [[1.0, 1.0, 0.0, 0.0]]).singular_values[-1]

    assert smallest(1e-2) < 0.02 * smallest(1.0)
    assert smallest(1e-4) / smallest(1e-2) == pytest.approx(1e-2, rel=0.05)  # in proportion to eps


# ----------------------------------------------------------------------------- the acrobot


@pytest.fixture(scope="module", params=["seed", "atlas-like", "atlas-urdf"])
def params(request):
    if request.param == "seed":
        return AcrobotParams.seed_example()
    if request.param == "atlas-like":
        return ATLAS_LIKE
    from atlas_balance.identification import identify

    return identify(request.getfixturevalue("atlas_robot"), "right", "zero").params


def test_the_base_system_is_the_package_linearisation(params):
    A, B, C, names = linearised_system(params, (), ("imu", "encoder"))
    A0, B0 = linearize_upright(params)
    assert names == ("q1", "q2", "q1_dot", "q2_dot")
    assert np.array_equal(A, A0) and np.array_equal(B, B0)
    assert np.array_equal(C, np.eye(4)[[0, 2, 1, 3]])


def test_model_error_columns_are_the_derived_forces(params):
    """com_offset: the upper-body COM offset's gravity torque m2 g delta on both joints (as a
    finite difference of the COM-shifted potential would give); ankle_force: the q1 row; the waist
    torque bias: tau2's own column."""
    A, B, C, names = linearised_system(params, MODEL_ERRORS, ("imu",))
    a, b, c, d, e = params.constants
    M0 = np.array([[a + b + 2 * c, b + c], [b + c, b]])
    col = dict(zip(names, A.T))
    # the potential of the COM-shifted link 2: V = -d cos q1 - e cos(q1+q2) - m2 g delta sin(q1+q2)
    delta, h = 1e-3, 1e-6
    V = lambda q1, q2: (-d * np.cos(q1) - e * np.cos(q1 + q2)  # noqa: E731
                        - params.m2 * params.g * delta * np.sin(q1 + q2))
    dG = np.array([(V(h, 0) - V(-h, 0)) / (2 * h), (V(0, h) - V(0, -h)) / (2 * h)])  # G at q = 0
    assert np.allclose(M0 @ col["com_offset"][2:4] * delta, -dG, rtol=1e-6)
    assert np.allclose(M0 @ col["ankle_force"][2:4], [1.0, 0.0])
    assert np.allclose(col["waist_torque_bias"], B[:, 0])
    assert C[0, names.index("lean_bias")] == 1.0 and C[0, 0] == 1.0 and C[1, 2] == 1.0


def test_the_table(params):
    """(a) lean bias alone, (b) with a COM offset, (c) with an ankle force: observable with the
    torque known; (d) all three and (e) = (b) with the torque unknown: one unobservable direction
    each, the closed form's."""
    table = {r.label: r for r in observability_table(params)}
    assert [(k, r.rank, r.n_states) for k, r in table.items()] == [
        ("a", 5, 5), ("b", 6, 6), ("c", 6, 6), ("d", 6, 7), ("e", 6, 7)]
    for k in "abc":
        assert table[k].observable and table[k].unobservable_directions == ()
        assert table[k].smallest_singular_value > 1e-2  # well observable, not just barely
    expected = closed_form_directions(params)
    for k in "de":
        (got,) = table[k].unobservable_directions
        assert set(got) == set(expected[k]), (k, got)
        for name, value in expected[k].items():
            assert got[name] == pytest.approx(value, rel=1e-7), (k, name, got)
        assert table[k].smallest_singular_value < 1e-12


def test_the_closed_form_by_hand():
    """The seed example (m = 1, L1 = 1, Lc = 0.5, g = 9.81): (e) lean bias beta trades for a COM
    offset of -(d + e)/(m2 g) = (m1 Lc1 + m2 L1 + m2 Lc2)/m2 = 2 beta and a waist torque bias
    d beta = -14.715 beta; (d) for an offset Lc2 beta = 0.5 beta and an ankle force -d beta."""
    table = {r.label: r for r in observability_table(AcrobotParams.seed_example())}
    (e,) = table["e"].unobservable_directions
    assert e == pytest.approx({"q1": -1.0, "lean_bias": 1.0, "com_offset": 2.0, "waist_torque_bias": -14.715})
    (d,) = table["d"].unobservable_directions
    assert d == pytest.approx({"q1": -1.0, "lean_bias": 1.0, "com_offset": 0.5, "ankle_force": 14.715})


def test_the_directions_are_equilibrium_shifts_the_sensors_do_not_see(params):
    """Each unobservable direction is in the kernel of A and of C: a shifted rest state with the
    same readings (q1 moves by -beta, the errors balance its gravity torque)."""
    for r in observability_table(params):
        A, _, C, _ = linearised_system(params, r.model_errors, r.measurements, r.torque_known)
        for direction in r.unobservable_directions:
            v = _vector(r, direction)
            assert np.allclose(C @ v, 0.0, atol=1e-12)
            assert np.max(np.abs(A @ v)) <= 1e-9 * np.max(np.abs(A) @ np.abs(v))


def test_torque_unknown_is_a_waist_torque_bias_state(params):
    unknown = observability(params, ("lean_bias", "com_offset"), torque_known=False)
    biased = observability(params, ("lean_bias", "com_offset", "waist_torque_bias"), torque_known=True)
    assert unknown.state_names == biased.state_names
    assert unknown.rank == biased.rank
    assert unknown.unobservable_directions[0] == pytest.approx(biased.unobservable_directions[0])
    assert linearised_system(params, (), torque_known=False)[1].shape == (5, 0)


def test_an_arbitrary_waist_torque_leaves_the_same_ambiguity(params):
    """With the waist driven by an unknown torque (q2 measured, so q2 and its acceleration taken as
    inputs), only the q1 row is left: M11 q1_dd = -(d + e) q1 + m2 g delta (+ inputs); the IMU sees
    q1 + beta, q1_dot. Its unobservable direction is case (e)'s, less the waist states."""
    a, b, c, d, e = params.constants
    m11 = a + b + 2 * c
    A = np.zeros((4, 4))  # q1, q1_dot, beta, delta
    A[0, 1] = 1.0
    A[1, 0], A[1, 3] = -(d + e) / m11, params.m2 * params.g / m11
    C = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    r = rank_test(A, C, ("q1", "q1_dot", "lean_bias", "com_offset"))
    (got,) = r.unobservable_directions
    want = closed_form_directions(params)["e"]
    assert got == pytest.approx({k: want[k] for k in ("q1", "lean_bias", "com_offset")})


def test_more_cases():
    """The IMU alone still finds the lean bias (the unstable lean's growth tells the true lean),
    but not a COM offset beside it: an unmeasured waist angle q2 = -delta/Lc2 puts the upper
    body's centre of mass where the offset would; the encoder alone cannot see the lean bias."""
    p = AcrobotParams.seed_example()
    assert observability(p, ("lean_bias",), ("imu",)).observable
    r = observability(p, ("lean_bias",), ("encoder",))
    assert r.unobservable_directions == ({"lean_bias": pytest.approx(1.0)},)
    assert observability(p, ("lean_bias",), ("imu", "encoder"), torque_known=False).observable
    assert not observability(p, ("lean_bias",), ("imu",), torque_known=False).observable
    r = observability(p, ("lean_bias", "com_offset"), ("imu",))
    (got,) = r.unobservable_directions
    assert got == pytest.approx({"q2": -1.0 / p.Lc2, "com_offset": 1.0})


@pytest.mark.parametrize("factors", [dict(m1=3.0, m2=3.0), dict(m2=0.2), dict(g=1.62),
                                     dict(L1=2.0, Lc1=2.0, Lc2=2.0, Ic1=4.0, Ic2=4.0)], ids=str)
def test_the_ranks_do_not_depend_on_the_scale(factors):
    base = [(r.rank, r.n_states) for r in observability_table(AcrobotParams.seed_example())]
    scaled = AcrobotParams.seed_example().scaled(**factors)
    assert [(r.rank, r.n_states) for r in observability_table(scaled)] == base
    for lab, want in closed_form_directions(scaled).items():
        (got,) = next(r for r in observability_table(scaled) if r.label == lab).unobservable_directions
        assert got == pytest.approx(want, rel=1e-7)


def test_the_singular_values_do_not_depend_on_the_states_units():
    """All masses and inertias x 10 rescale the force columns only (a change of the force
    states' unit): the balanced relative singular values stay the same; so does a state given in
    other units (lean bias in mrad: its column x 1e-3)."""
    p = AcrobotParams.seed_example()
    heavy = p.scaled(m1=10.0, m2=10.0, Ic1=10.0, Ic2=10.0)
    for r0, r1 in zip(observability_table(p), observability_table(heavy)):
        assert np.allclose(r0.singular_values, r1.singular_values, rtol=1e-9, atol=1e-14)
    A, _, C, names = linearised_system(p, ("lean_bias", "com_offset"))
    C = C.copy()
    C[:, 4] *= 1e-3
    assert np.allclose(rank_test(A, C, names).singular_values, observability_table(p)[1].singular_values,
                       rtol=1e-9)


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("call, words", [
    (lambda p: observability(p, ("lean_bias", "com_ofset")), "'com_ofset'"),
    (lambda p: observability(p, "gyro_bias"), "'gyro_bias'"),
    (lambda p: observability(p, ("lean_bias",), ("imu", "lidar")), "'lidar'"),
    (lambda p: observability(p, ("lean_bias", "lean_bias")), "'lean_bias' is listed twice"),
    (lambda p: observability(p, ("lean_bias",), ()), "measurements is empty"),
    (lambda p: observability({"m1": 1.0}, ("lean_bias",)), "AcrobotParams"),
    (lambda p: rank_test(np.eye(2), np.ones((1, 3))), "do not fit"),
    (lambda p: rank_test(np.eye(2), [[np.nan, 0.0]]), "finite"),
    (lambda p: rank_test(np.eye(2), [[1.0, 0.0]], ("x",)), "1 names for 2 states"),
])
def test_bad_input_is_named(call, words):
    with pytest.raises(ObservabilityError, match=words.replace("(", r"\(")) as info:
        call(AcrobotParams.seed_example())
    assert isinstance(info.value, InputError)


# ----------------------------------------------------------------------------- every input

PHYSICAL = st.builds(
    AcrobotParams,
    m1=st.floats(0.5, 200.0), m2=st.floats(0.5, 200.0), L1=st.floats(0.1, 2.0), Lc1=st.floats(0.05, 1.5),
    Lc2=st.floats(0.05, 1.5), Ic1=st.floats(0.01, 20.0), Ic2=st.floats(0.01, 20.0), g=st.floats(1.0, 25.0))
ERRORS = st.lists(st.sampled_from(MODEL_ERRORS), unique=True, max_size=4)
MEAS = st.sampled_from([("imu",), ("encoder",), ("imu", "encoder"), ("encoder", "imu")])


@given(PHYSICAL, ERRORS, MEAS, st.booleans())
@settings(max_examples=120, deadline=None)
def test_rank_and_null_space_for_any_physical_acrobot(p, errors, meas, known):
    """The rank never exceeds the states, rank + directions = states, every direction is in the
    kernel of the observability matrix, and the singular values are relative and descending."""
    r = observability(p, tuple(errors), meas, known)
    A, _, C, names = linearised_system(p, tuple(errors), meas, known)
    assert r.state_names == names and r.n_states == len(names)
    assert 0 < r.rank <= r.n_states
    assert r.rank + len(r.unobservable_directions) == r.n_states
    assert r.singular_values[0] == 1.0 and all(x >= y for x, y in zip(r.singular_values, r.singular_values[1:]))
    for direction in r.unobservable_directions:
        assert _kernel_residual(A, C, _vector(r, direction)) < 1e-8


@given(PHYSICAL)
@settings(max_examples=60, deadline=None)
def test_the_table_holds_for_any_physical_acrobot(p):
    """The findings are not the example's: for any acrobot with the mass above both joints
    (d, e < 0), (a)-(c) are observable and (d), (e) lose the closed form's one direction."""
    table = observability_table(p)
    assert [(r.rank, r.n_states) for r in table] == [(5, 5), (6, 6), (6, 6), (6, 7), (6, 7)]
    expected = closed_form_directions(p)
    for r in table[3:]:
        (got,) = r.unobservable_directions
        assert got == pytest.approx(expected[r.label], rel=1e-6)


def test_every_error_combination_is_accepted():
    p = AcrobotParams.seed_example()
    for k in range(len(MODEL_ERRORS) + 1):
        for errs in itertools.permutations(MODEL_ERRORS, k):
            r = observability(p, errs)
            assert set(r.state_names[4:]) == set(errs)
