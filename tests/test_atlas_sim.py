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


# ------------------------------------------------------------------ one 3D loop: run is the stepper


def _by_hand(ab, controller, lean=0.0, push=0.0, duration=1.0, capacity=1):
    """The stepper driven by hand with a registered controller: observe, the controller on the
    talus lean, the command guard, the acrobot servo in back_bkx's sign with the feed-forward."""
    from atlas_balance.atlas.sim import AtlasStepper
    from atlas_balance.controllers import drives_waist
    from atlas_balance.model.kernels import N_CMD, guard_command, plant_vector

    ctrl, _ = ab.controller(controller)
    ff = ab.waist_gravity if drives_waist(controller) else 0.0
    st = AtlasStepper(ab, lean=lean, push=push, capacity=capacity)
    plant = plant_vector(ab.params, tau_max=ab.am.waist_effort)
    cmd, last = np.zeros(N_CMD), np.zeros(N_CMD)
    n = int(round(duration / ab.control_dt))
    for k in range(n + 1):
        status, q1, q2, q1d, q2d = st.observe()
        if k == 0:
            ctrl.reset(0.0, (q1, q2), (q1d, q2d), ab.control_dt)
        ctrl(st.t, (q1, q2), (q1d, q2d)).to_vector(cmd)
        guard_command(plant, cmd, last)
        tau_ff, q2r, q2dr, kp, kv = cmd[:5].tolist()
        end = status >= 0 or k == n
        st.step(ab.waist_post - q2r, -q2dr, -(tau_ff + ff), kp, kv, last=end)
        if end:
            break
    return st, st.finish()


@pytest.mark.parametrize("controller, lean, push", [("sliding-pd", 0.01, 0.0), ("limit-aware", -0.003, 15.0),
                                                     ("none", 0.02, 0.0)])
def test_run_is_the_stepper_driven_by_hand(ab, controller, lean, push):
    """AtlasBalance.run adds nothing to the stepper but the controller, the guard and the
    feed-forward: every recorded signal, the status, message and settle time are exactly those of
    the stepper driven by hand (the record growing from one row on the way)."""
    from atlas_balance.atlas.sim import RECORD_INDEX as C

    st, fin = _by_hand(ab, controller, lean, push)
    rec = st.record()
    r = ab.run(controller, lean=lean, push=push, duration=1.0)
    assert len(r.t) == len(rec) > 1
    for field, col in (("t", "t"), ("back_bkx", "back_bkx"), ("ankle", "ankle"), ("back_torque", "back_torque"),
                       ("ankle_torque", "ankle_torque"), ("com_y", "com_y"), ("foot_roll", "foot_roll")):
        assert np.array_equal(getattr(r, field), rec[:, C[col]]), field
    assert np.array_equal(r.q, rec[:, [C["q1"], C["q2"]]]) and np.array_equal(r.qd, rec[:, [C["q1_dot"], C["q2_dot"]]])
    assert (r.status, r.message) == (fin["status"], fin["message"])
    assert np.array_equal(r.settle_time, fin["settle_time"], equal_nan=True)
    assert fin["max_abs_back_torque"] == np.max(np.abs(r.back_torque))
    assert fin["refused_commands"] == 0


def test_the_record_holds_what_observe_returned(ab):
    """Row k of the record is the state observe() returned at instant k; the instant the run
    ends at without a command (the simulator node's last) has no torques."""
    from atlas_balance.atlas.sim import RECORD_INDEX as C
    from atlas_balance.atlas.sim import AtlasStepper

    st = AtlasStepper(ab, lean=0.004, capacity=2)
    seen = []
    for _ in range(5):
        seen.append(st.observe()[1:])
        st.step(ab.waist_post, 0.0, -ab.waist_gravity, 5000.0, 200.0)
    seen.append(st.observe()[1:])
    fin = st.finish()
    rec = st.record()
    assert rec.shape == (6, 12)
    assert np.array_equal(rec[:, [C["q1"], C["q2"], C["q1_dot"], C["q2_dot"]]], np.array(seen))
    assert np.array_equal(rec[:, C["t"]], np.arange(6) * ab.control_dt)
    assert np.isnan(rec[-1, C["back_torque"]]) and np.isnan(rec[-1, C["ankle_torque"]])
    assert np.all(np.isfinite(rec[:-1]))
    assert fin["duration"] == 5 * ab.control_dt and fin["status"] == "unsettled"


@pytest.mark.parametrize("command", [(np.nan, 0.0, 0.0, 100.0, 1.0), (0.0, 0.0, np.inf, 0.0, 0.0),
                                     (0.1, 0.0, 0.0, -np.inf, 0.0), (1e300, 0.0, 0.0, 1e300, 0.0)])
def test_a_non_finite_joint_command_never_reaches_the_actuator(ab, command):
    """A command with a non-finite entry, or one whose torque overflows, is applied as the
    passive command (zero gains and torque) and counted."""
    from atlas_balance.atlas.sim import RECORD_INDEX as C
    from atlas_balance.atlas.sim import AtlasStepper

    st = AtlasStepper(ab, lean=0.004)
    st.observe()
    st.step(*command)
    wa = ab.am.ids["waist_act"]
    assert st.refused == 1
    assert np.all(np.isfinite(ab.am.model.actuator_biasprm[wa])) and np.isfinite(st.data.ctrl[wa])
    assert st.record()[0, C["back_torque"]] == 0.0
    st.observe()
    st.step(ab.waist_post, 0.0, 0.0, 100.0, 1.0)
    assert st.refused == 1
    st.finish()


def test_zero_control_gets_no_feed_forward_by_its_spec_not_its_name(ab, monkeypatch):
    """The feed-forward follows ControllerSpec.drives_waist: "none" and any registered spec that
    does not drive the waist get none (zero waist torque throughout), a controller object of an
    unregistered class gets it, whatever it calls itself."""
    from atlas_balance.controllers import ControllerSpec, Passive, drives_waist, get, register, registry

    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))  # leave no entry behind
    register(ControllerSpec("idle", type("Idle", (Passive,), {"name": "idle"}), None, "zero control", drives_waist=False))

    class NamedNone(Passive):
        name = "none"  # not the registered class: a user's object

    assert not get("none").drives_waist and not drives_waist("none") and not drives_waist(Passive(ab.params))
    assert drives_waist(NamedNone(ab.params))
    for c in ("none", "idle", Passive(ab.params)):
        r = ab.run(c, lean=0.004, duration=0.3)
        assert r.extra["waist_gravity_ff"] == 0.0 and np.all(r.back_torque == 0.0), c
    r = ab.run(NamedNone(ab.params), lean=0.004, duration=0.3)
    assert r.extra["waist_gravity_ff"] == ab.waist_gravity != 0.0
    assert r.back_torque[0] == pytest.approx(-ab.waist_gravity)
