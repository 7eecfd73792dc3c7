"""Whole-robot balance in MuJoCo: zero control falls from a lean the controllers recover, the
stance ankle torque is exactly zero in every step, the waist stays within its limits."""

from __future__ import annotations

import numpy as np
import pytest

LEAN = 0.005  # rad from the balanced pose: recovered by the controllers (3D and acrobot)
LIMIT = 0.523599


@pytest.fixture(scope="module")
def ab(atlas_urdf, atlas_robot, mujoco):
    from atlas_balance.atlas import AtlasBalance

    return AtlasBalance(atlas_urdf, robot=atlas_robot)


@pytest.fixture(scope="module")
def runs(ab):
    return {c: ab.run(c, lean=LEAN, duration=6.0) for c in ("none", "lqr", "sliding-pd")}


def test_zero_control_falls_from_a_lean_the_controllers_recover(runs):
    assert runs["none"].status in ("fell", "joint_limit")
    assert abs(runs["none"].q[-1, 0]) > 0.05  # it went over, not just off the band
    for c in ("lqr", "sliding-pd"):
        r = runs[c]
        assert r.status == "balanced", (c, r.message)
        assert abs(r.q[-1, 0]) < 0.01 and abs(r.qd[-1, 0]) < 0.05


def test_stance_ankle_torque_is_zero_in_every_step(runs):
    for c, r in runs.items():
        assert np.all(r.ankle_torque == 0.0), c
        assert r.extra["ankle_torque_nonzero_substeps"] == 0


def test_waist_never_exceeds_its_limits(runs):
    for c, r in runs.items():
        # MuJoCo's joint limit is a soft constraint: allow 2 mrad of penetration
        assert np.max(np.abs(r.back_bkx)) <= LIMIT + 2e-3, c
        assert np.max(np.abs(r.back_torque)) <= 300.0 + 1e-9, c
    # the passive robot does reach it (so the check is not vacuous)
    assert np.max(np.abs(runs["none"].back_bkx)) > LIMIT - 2e-3


def test_measured_state_and_offset(ab, runs):
    # starts at the requested lean (the contact settles by < 2 mrad), balanced pose offset
    r = runs["lqr"]
    assert r.q[0, 0] == pytest.approx(LEAN, abs=2e-3)
    assert ab.theta0 == pytest.approx(-0.0971, abs=1e-3)
    # COM over the ankle at the end, inside the foot throughout
    assert abs(r.com_y[-1]) < 0.005
    assert np.all(r.com_y > r.foot_edges[0]) and np.all(r.com_y < r.foot_edges[1])


def test_acrobot_prediction_same_case(ab):
    from atlas_balance.atlas import acrobot_prediction, push_initial_velocity

    p = acrobot_prediction(ab, "lqr", lean=LEAN, duration=6.0)
    assert p["status"] == "balanced"
    qd1, qd2 = push_initial_velocity(ab, 10.0)
    # a push to the left sets the body leaning left and, by the inertial coupling, the waist right
    assert qd1 > 0 and qd2 < 0
    # impulse-momentum: total lateral momentum change equals the impulse (within the
    # acrobot's approximation of the torso COM height)
    assert qd1 == pytest.approx(0.056, abs=0.01)


def test_bad_options(ab):
    from atlas_balance.atlas import AtlasSimError
    from atlas_balance.controllers import UnknownControllerError

    with pytest.raises(AtlasSimError, match="lean"):
        ab.run("lqr", lean=0.5)
    with pytest.raises(AtlasSimError, match="duration"):
        ab.run("lqr", duration=-1.0)
    with pytest.raises(UnknownControllerError):
        ab.run("pid")


def test_the_planning_limits_are_the_urdf_terms_less_what_the_loop_and_the_status_take(ab):
    """AtlasBalance.limits is model.limits.planning_limits of the robot's URDF terms, and those
    terms are the compiled MuJoCo model's own: the effort less the feed-forward the loop adds,
    the range less the status rule's margin (the same rule AtlasBalance.options_vector states)."""
    from atlas_balance.atlas.sim import JOINT_MARGIN
    from atlas_balance.model.limits import WaistLimits, planning_limits

    lo, hi = ab.am.waist_range
    assert ab.limits == planning_limits(ab.terms) == WaistLimits(
        ab.am.waist_effort - abs(ab.waist_gravity), min(hi - ab.waist_post, ab.waist_post - lo) - JOINT_MARGIN, 12.0)
    assert ab.limits.tau_max == pytest.approx(300.0 - 34.3, abs=0.05) and ab.limits.q2_max == LIMIT - 1e-3
    so = ab.options_vector(0.01, 0.05, 0.05, 0.5)
    from atlas_balance.simulation import status as ST

    assert (so[ST.SO_Q2_LO], so[ST.SO_Q2_HI]) == (-ab.limits.q2_max, ab.limits.q2_max)
    with pytest.warns(DeprecationWarning, match=r"limits\.q2_max"):
        assert ab.limits["q2_max"] == ab.limits.q2_max  # dict-style reads work, with a warning
    ctrl, gains = ab.controller("limit-aware")
    assert (gains["q2_bound"], gains["tau_bound"], gains["q2d_bound"]) == (
        ab.limits.q2_max, ab.limits.tau_max, ab.limits.q2d_max) == (
        ctrl.gains.q2_bound, ctrl.gains.tau_bound, ctrl.gains.q2d_bound)
