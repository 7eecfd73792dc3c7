"""The ROS nodes' pure logic, without rclpy: the joint/IMU mapping and its signs (mathematics
first: inverses, yaw invariance, the rate as the derivative of the angle, the servo identity
between back_bkx's command and the acrobot's), validation, holds, stamp pairing, watchdog, and
the command line's checks before any node starts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atlas_balance.identification import mapping as M
from atlas_balance.model.params import ParameterError, RobotTerms, load_robot_terms
from atlas_balance.ros import logic as L

from cli_helpers import run_main

angle = st.floats(-1.4, 1.4)
rate = st.floats(-5.0, 5.0)
TERMS = RobotTerms(stance="right", posture={"r_leg_akx": 0.03, "back_bkx": -0.02}, posture_offset=-0.0971,
                   waist_gravity_ff=34.3, waist_lower=-0.5236, waist_upper=0.5236, waist_effort=300.0,
                   waist_velocity=12.0)


def unit_quaternions():
    return st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda v: sum(x * x for x in v) > 0.1).map(
        lambda v: tuple(x / math.sqrt(sum(y * y for y in v)) for x in v))


def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


# ------------------------------------------------------------------ mapping: mathematics


@settings(max_examples=200, deadline=None)
@given(theta=angle, heading=st.floats(-3.1, 3.1), ref=unit_quaternions())
def test_imu_lean_inverts_the_lean_quaternion_for_any_heading_and_reference(theta, heading, ref):
    q = M.lean_quaternion(theta, ref, heading)
    got, _ = M.lean_from_imu(q, (0.0, 0.0, 0.0), ref)
    assert got == pytest.approx(theta, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(theta=angle, thd=rate, heading=st.floats(-3.1, 3.1), ref=unit_quaternions())
def test_imu_rate_is_the_derivative_of_the_imu_lean(theta, thd, heading, ref):
    """Body rate from two orientations a short time apart (omega_b = 2 vec(q^* q')/dt): the
    rate lean_from_imu reads from it is d theta/dt, the same sign as the angle."""
    dt = 1e-6
    q0 = M.lean_quaternion(theta, ref, heading)
    q1 = M.lean_quaternion(theta + thd * dt, ref, heading)
    conj = (q0[0], -q0[1], -q0[2], -q0[3])
    d = qmul(conj, q1)
    omega_b = tuple(2 * v / dt for v in d[1:])
    _, got = M.lean_from_imu(q0, omega_b, ref)
    assert got == pytest.approx(thd, abs=1e-4)


def test_a_left_lean_is_a_rotation_about_minus_x():
    """Leaning left (+theta) turns the pelvis's up axis toward +y (docs/conventions.md)."""
    R = M.quat_matrix(*M.lean_quaternion(0.1))
    up = (R[0][2], R[1][2], R[2][2])
    assert up[1] == pytest.approx(math.sin(0.1))


@settings(max_examples=200, deadline=None)
@given(q1=angle, q2=angle, q1d=rate, q2d=rate)
def test_joint_angles_and_acrobot_state_are_inverse(q1, q2, q1d, q2d):
    j = M.joint_angles(TERMS, q1, q2, q1d, q2d)
    akx, akxd = j["r_leg_akx"]
    bkx, bkxd = j["back_bkx"]
    theta, thd = M.lean_from_ankle(TERMS, akx, akxd)
    x = M.acrobot_state(TERMS, bkx, bkxd, theta, thd)
    assert x == pytest.approx((q1, q2, q1d, q2d), abs=1e-12)


def test_ros_mapping_is_the_identification_mapping():
    """The ROS side imports the one mapping (the names its users import from ros.mapping are the
    same objects), and the waist joint is the identification's."""
    from atlas_balance.identification.reduce import WAIST_JOINT
    from atlas_balance.ros import mapping as RM

    assert set(M.__all__) <= set(RM.__all__)
    for name in M.__all__:
        assert getattr(RM, name) is getattr(M, name), name
    assert M.WAIST_JOINT is WAIST_JOINT


def test_signs_of_the_joint_mapping():
    """docs/atlas.md: theta = akx - akx_posture, q1 = theta - theta0, q2 = -(bkx - bkx_posture):
    a positive ankle angle (foot flat) leans the robot left, a positive back_bkx bends it right."""
    t = RobotTerms()
    assert M.acrobot_state(t, 0.1, 0.2, *M.lean_from_ankle(t, 0.05, 0.3)) == (0.05, -0.1, 0.3, -0.2)
    x = M.acrobot_state(TERMS, TERMS.waist_posture, 0.0, TERMS.posture_offset, 0.0)
    assert x == (0.0, 0.0, 0.0, 0.0)  # the balanced pose is the acrobot's upright


@settings(max_examples=200, deadline=None)
@given(q2=st.floats(-0.4, 0.4), q2d=rate, tau_ff=st.floats(-200, 200), q2r=st.floats(-0.4, 0.4),
       q2dr=st.floats(-10, 10), kp=st.floats(0, 2e4), kv=st.floats(0, 1e3))
def test_back_bkx_servo_applies_the_acrobot_servo(q2, q2d, tau_ff, q2r, q2dr, kp, kv):
    """tau_bkx = effort + stiffness (position - bkx) + damping (velocity - bkx_dot) equals
    -(tau2 + feed-forward) with tau2 the acrobot servo's torque: the sign enters both sides."""
    terms = RobotTerms(posture={"back_bkx": -0.02}, waist_gravity_ff=34.3)  # no limits
    c = M.waist_command(terms, tau_ff, q2r, q2dr, kp, kv)
    bkx, bkxd = terms.waist_posture - q2, -q2d
    tau_bkx = c.effort + c.stiffness * (c.position - bkx) + c.damping * (c.velocity - bkxd)
    tau2 = tau_ff + kp * (q2r - q2) + kv * (q2dr - q2d)
    assert tau_bkx == pytest.approx(-(tau2 + 34.3), rel=1e-9, abs=1e-6)
    back = M.acrobot_command(terms, c)
    assert back == pytest.approx((tau_ff, q2r, q2dr, kp, kv), rel=1e-12, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(tau_ff=st.floats(-1e6, 1e6), q2r=st.floats(-10, 10), q2dr=st.floats(-1e3, 1e3),
       kp=st.floats(-1e5, 1e5), kv=st.floats(-1e4, 1e4))
def test_the_command_never_leaves_the_urdf_limits(tau_ff, q2r, q2dr, kp, kv):
    c = M.waist_command(TERMS, tau_ff, q2r, q2dr, kp, kv)
    assert TERMS.waist_lower <= c.position <= TERMS.waist_upper
    assert abs(c.effort) <= TERMS.waist_effort
    assert abs(c.velocity) <= TERMS.waist_velocity
    assert c.stiffness >= 0 and c.damping >= 0
    assert all(math.isfinite(v) for v in c.to_list())


def test_hold_is_measured_position_no_velocity_no_effort_damping_only():
    h = M.hold_command(0.2, 668.0, TERMS)
    assert h.to_list() == [0.2, 0.0, 0.0, 0.0, 668.0]
    assert M.hold_command(2.0, 1.0, TERMS).position == TERMS.waist_upper  # clipped to the range
    assert M.hold_command(math.nan, 1.0, TERMS).position == TERMS.waist_posture  # never NaN


# ------------------------------------------------------------------ validation


def test_joint_state_validation():
    names = ["l_leg_akx", "r_leg_akx", "back_bkx"]
    s = L.joint_sample(TERMS, 5, names, [0.0, 0.1, -0.2], [0.0, 0.3, 0.4])
    assert (s.akx, s.akx_dot, s.bkx, s.bkx_dot) == (0.1, 0.3, -0.2, 0.4)
    bad = [
        (["r_leg_akx"], [0.1], [0.0], "lacks back_bkx"),
        (names, [0.0, math.nan, 0.0], [0.0] * 3, "not finite"),
        (names, [0.0, 0.0, 3.2], [0.0] * 3, r"beyond \+-pi"),
        (names, [0.0, 0.0, 0.0], [0.0, math.inf, 0.0], "not finite"),
        (names, [0.0, 0.0, 0.0], [], "velocities"),
        (names, [0.0, 0.0], [0.0] * 3, "positions"),
    ]
    for n, p, v, why in bad:
        with pytest.raises(L.Rejected, match=why):
            L.joint_sample(TERMS, 5, n, p, v)


def test_imu_validation():
    assert L.imu_sample(1, (1.0, 0.0, 0.0, 0.0), (0.1, 0.0, 0.0)).quat == (1.0, 0.0, 0.0, 0.0)
    with pytest.raises(L.Rejected, match="not a unit quaternion"):
        L.imu_sample(1, (0.9, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(L.Rejected, match="not finite"):
        L.imu_sample(1, (math.nan, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
    with pytest.raises(L.Rejected, match="not finite"):
        L.imu_sample(1, (1.0, 0.0, 0.0, 0.0), (0.0, math.nan, 0.0))


def test_measured_state_from_either_source_agrees_on_a_flat_foot():
    t = TERMS
    j = M.joint_angles(t, 0.02, 0.1, 0.3, -0.2)
    names = list(j)
    js = L.joint_sample(t, 7, names, [j[n][0] for n in names], [j[n][1] for n in names])
    theta = 0.02 + t.posture_offset
    imu = L.imu_sample(7, M.lean_quaternion(theta, t.imu_reference), (-0.3, 0.0, 0.0))
    a = L.measured_state(t, js, imu, "imu")
    b = L.measured_state(t, js, None, "ankle")
    assert a == pytest.approx(b, abs=1e-12)
    assert b == pytest.approx((0.02, 0.1, 0.3, -0.2), abs=1e-12)
    with pytest.raises(L.Rejected, match="no /imu/data"):
        L.measured_state(t, js, None, "imu")


# ------------------------------------------------------------------ pairing, watchdog, staleness


def _j(stamp):
    return L.JointSample(stamp, 0.0, 0.0, 0.0, 0.0)


def _i(stamp):
    return L.ImuSample(stamp, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_pairing_by_stamp():
    p = L.StampPairer()
    assert p.add_joints(_j(10)) is None  # waits for its Imu
    pair = p.add_imu(_i(10))
    assert pair is not None and pair[0].stamp == pair[1].stamp == 10
    assert p.add_imu(_i(10)) is None  # the same pair is handed out once
    assert p.add_imu(_i(20)) is None and p.add_joints(_j(20)) is not None  # either order
    assert p.add_joints(_j(30)) is None and p.add_joints(_j(40)) is None and p.add_imu(_i(40)) is not None
    assert p.drifted == 1  # a JointState overtook its Imu
    q = L.StampPairer(tolerance_ns=5)
    q.add_joints(_j(100))
    assert q.add_imu(_i(103)) is not None
    ankle = L.StampPairer(need_imu=False)
    assert ankle.add_joints(_j(1)) is not None and ankle.add_joints(_j(1)) is None


def test_watchdog_and_staleness():
    w = L.Watchdog(timeout=0.02)
    assert w.check(0.0) == "no state received yet"
    w.fresh(1.0)
    assert w.check(1.019) is None
    assert "no fresh state for 21 ms" in w.check(1.021)
    w.rejected("back_bkx position nan is not finite")
    assert "not finite" in w.check(1.0)
    w.fresh(1.1)
    assert w.check(1.1) is None
    ns = L.NS
    assert L.stamp_check(2 * ns, 2 * ns + 10**6, 0.02, -1) is None
    assert "ms old" in L.stamp_check(2 * ns, 3 * ns, 0.02, -1)
    assert L.stamp_check(2 * ns, 2 * ns, 0.02, 2 * ns) == L.REPEAT  # answered again, not a second call
    assert "older than the last one" in L.stamp_check(ns, 2 * ns, 0.02, 2 * ns)
    assert L.stamp_check(3 * ns, 2 * ns, 0.02, 2 * ns) is None  # ahead of the node clock (sim time): fresh


def test_a_state_stamped_in_the_future_is_refused_on_the_wall_clock_and_locks_nothing_out():
    """A state 2 s ahead of the wall clock is refused (it would lock every valid state out as
    older than it); one within the tolerance is used; on sim time none is refused for it."""
    ns = L.NS
    now = 100 * ns
    why = L.stamp_check(now + 2 * ns, now, 0.02, -1, max_ahead=0.02)
    assert why is not None and "ahead of the node clock" in why and "2000.0 ms" in why
    assert L.stamp_check(now + 10**7, now, 0.02, -1, max_ahead=0.02) is None  # 10 ms ahead: clock jitter
    assert L.stamp_check(now + 2 * ns, now, 0.02, -1, max_ahead=None) is None
    # the refused future state was not used: the next valid state is fresh
    assert L.stamp_check(now + 10**6, now + 10**6, 0.02, -1, max_ahead=0.02) is None


@given(st.floats(1.0, 1e4), st.floats(1.0, 1e4), st.integers(0, 10**12))
def test_a_reasons_kind_does_not_depend_on_its_numbers(a, b, stamp):
    """The node warns once a second per kind: two refusals of one kind with other numbers
    (ages, stamps, timeouts) have one kind; refusals of other kinds do not."""
    ns = L.NS
    r1 = L.stamp_check(ns, ns + int(a * 1e6), 1e-4, -1)
    r2 = L.stamp_check(ns, ns + int(b * 1e6), 1e-4, -1)
    assert r1 is not None and r2 is not None and L.reason_kind(r1) == L.reason_kind(r2)
    o1 = L.stamp_check(stamp, stamp + 1, 1.0, stamp + 5)
    o2 = L.stamp_check(stamp + 7, stamp + 8, 1.0, stamp + 9)
    assert L.reason_kind(o1) == L.reason_kind(o2) != L.reason_kind(r1)
    f = L.stamp_check(ns + int(a * 1e9), ns, 1e-4, -1, max_ahead=1e-4)
    assert L.reason_kind(f) not in (L.reason_kind(r1), L.reason_kind(o1))


def test_percentiles_nearest_rank():
    p = L.percentiles(list(range(1, 101)))
    assert (p["p50"], p["p99"], p["max"]) == (50, 99, 100)
    assert math.isnan(L.percentiles([])["p50"])


# ------------------------------------------------------------------ params file terms


def test_robot_terms_neutral_without_identification(tmp_path):
    assert load_robot_terms("seed-example") == RobotTerms()
    f = tmp_path / "p.toml"
    f.write_text("[acrobot]\nm1 = 1\nm2 = 1\nL1 = 1\nLc1 = 0.5\nLc2 = 0.5\nIc1 = 0.1\nIc2 = 0.1\n")
    t = load_robot_terms(str(f))
    assert (t.posture_offset, t.waist_gravity_ff, t.waist_posture) == (0.0, 0.0, 0.0)
    f.write_text(f.read_text() + "[identification]\nposture_offset = 0.1\nimu_reference = [0.9, 0, 0, 0]\n")
    with pytest.raises(ParameterError, match="unit quaternion"):
        load_robot_terms(str(f))


def test_identify_writes_the_feed_forward_and_posture_the_node_reads(atlas_urdf, tmp_path):
    out = tmp_path / "v5.toml"
    r = run_main("identify", "--urdf", atlas_urdf, "--out", out)
    assert r.returncode == 0, r.stderr
    t = load_robot_terms(str(out))
    assert t.waist_gravity_ff == pytest.approx(34.3, abs=0.05)  # docs/atlas.md: 34.3 N m for v5
    assert t.posture_offset == pytest.approx(-0.0971, abs=1e-3)
    assert t.posture["l_leg_kny"] == pytest.approx(1.0)  # the swing-leg lift
    assert (t.waist_lower, t.waist_upper, t.waist_effort) == (-0.523599, 0.523599, 300.0)
    assert t.imu_link == "pelvis" and t.imu_reference == pytest.approx((1.0, 0.0, 0.0, 0.0))


# ------------------------------------------------------------------ the command line, before any node


@pytest.mark.parametrize("argv, word", [
    (["controller", "--params", "seed-example", "--rate", "-5"], "--rate"),
    (["controller", "--params", "seed-example", "--rate", "100", "--period", "0.01"], "--period"),
    (["controller", "--params", "seed-example", "--lean-source", "foot"], "--lean-source"),
    (["controller", "--params", "seed-example", "--timeout", "0"], "--timeout"),
    (["controller", "--params", "seed-example", "--timeout", "nan"], "--timeout"),
    (["controller", "--params", "seed-example", "--imu-topic", "imu data"], "--imu-topic"),
    (["controller", "--params", "nope.toml"], "nope.toml"),
    (["controller", "--params", "seed-example", "--controller", "nope"], "nope"),
    (["controller", "--params", "seed-example", "--stance", "middle"], "middle"),
    (["sim", "--params", "seed-example", "--push", "3"], "--push"),
    (["sim", "--params", "seed-example", "--lean", "0.5"], "--lean"),
    (["sim", "--params", "seed-example", "--duration", "-1"], "--duration"),
    (["sim", "--params", "seed-example", "--out", "x.csv"], "--out"),
    (["demo", "--lean-source", "x"], "--lean-source"),
    (["demo", "--domain-id", "999"], "--domain-id"),
])
def test_bad_parameters_exit_2_with_one_line(argv, word):
    r = run_main("ros", *argv)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in r.stderr


@pytest.mark.parametrize("node", [  # a process each (~3 s): the controller's in the fast suite
    "controller --params seed-example", pytest.param("sim --params seed-example", marks=pytest.mark.slow),
    pytest.param("demo", marks=pytest.mark.slow)])
def test_without_the_wheels_the_command_says_how_to_install(node):
    """A process in which rclpy cannot be imported (as without the wheels): exit 2, the install
    line, no traceback, for every node (each is checked up to its first rclpy import)."""
    import subprocess
    import sys

    import atlas_balance.ros as R

    code = ("import sys; sys.modules['rclpy'] = None; from atlas_balance.cli import main; "
            f"sys.exit(main({node.split()!r}))").replace("main([", "main(['ros', ")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == f"atlas-balance: error: this needs the ROS 2 Python wheels (rclpy): install them with {R.INSTALL_LINE}"


def test_library_path_of_the_wheels(tmp_path, monkeypatch):
    """The folders the bootstrapper would add; a process that lacks them is re-executed with
    them (here: a library caller gets the variable to set instead)."""
    import atlas_balance.ros as R

    site = tmp_path / "lib" / "python3.11" / "site-packages"
    (site / "ros_rcl.libs").mkdir(parents=True)
    (site / "numpy.libs").mkdir()
    dirs = R.library_dirs(site)
    assert str((site / "ros_rcl.libs").resolve()) in dirs and str((tmp_path / "lib").resolve()) in dirs
    assert not any("numpy.libs" in d for d in dirs)
    env = R.ros_environment(site, {"LD_LIBRARY_PATH": "/x"})
    assert env["LD_LIBRARY_PATH"].split(":")[-1] == "/x" and not R.missing_library_dirs(site, env)
    iso = R.isolated_environment(42, {"ROS_LOCALHOST_ONLY": "1"})
    assert iso["ROS_DOMAIN_ID"] == "42" and iso["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "ROS_LOCALHOST_ONLY" not in iso
    monkeypatch.setattr(R, "find_rclpy", lambda: site)
    monkeypatch.setenv("LD_LIBRARY_PATH", "")
    monkeypatch.setattr(R, "_is_our_process", lambda: False)
    with pytest.raises(R.RosMissingError, match="LD_LIBRARY_PATH="):
        R.ensure_ros_environment()


def test_rclpy_is_imported_only_by_the_node_modules():
    import subprocess
    import sys

    code = ("import sys, atlas_balance.ros, atlas_balance.ros.mapping, atlas_balance.ros.logic, "
            "atlas_balance.ros.plants, atlas_balance.cli.ros_cmd; print('rclpy' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.stdout.strip() == "False", r.stderr


def test_atlas_lean_source_is_checked_before_any_work(atlas_urdf):
    r = run_main("atlas", "--urdf", atlas_urdf, "--lean-source", "foot")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == ["atlas-balance: error: --lean-source 'foot' must be one of talus, imu, ankle"]


@pytest.fixture(scope="module")
def atlas_balance_v5(atlas_robot, mujoco):
    from atlas_balance.atlas.sim import AtlasBalance

    return AtlasBalance(robot=atlas_robot)


@pytest.mark.parametrize("lean", [-0.04, 0.0, 0.013, 0.05])
def test_the_three_lean_sources_agree_on_the_rigid_placed_robot(atlas_balance_v5, lean):
    """Placed (foot flat, every joint at its posture, before any contact force): the pelvis IMU
    with identify's reference orientation (URDF kinematics), the ankle angle and the talus roll
    (MuJoCo) give the same q1 = lean: the IMU mapping and its reference are right."""
    from atlas_balance.atlas.model import place
    from atlas_balance.atlas.sim import measured_lean

    ab = atlas_balance_v5
    d = ab.am.new_data()
    place(ab.am, d, ab.ankle_post + ab.theta0 + lean, ab.waist_post)
    talus = ab.measure(d)[0]
    assert talus == pytest.approx(lean, abs=1e-9)
    assert measured_lean(ab, d, "imu")[0] == pytest.approx(lean, abs=1e-9)
    assert measured_lean(ab, d, "ankle")[0] == pytest.approx(lean, abs=1e-12)


def test_the_3d_simulator_plant_with_the_node_mapping_is_the_in_process_loop(atlas_balance_v5):
    """The ROS simulator's plant (ros.plants.AtlasPlant: the same AtlasStepper) driven with what
    the controller node does with its messages (validation, the IMU lean, the guard,
    waist_command) follows AtlasBalance.run(lean_source="imu") to rounding: the same loop, the
    same mapping. The plant's record has the run's instants; its last has no torque."""
    from atlas_balance.model.kernels import N_CMD, guard_command, plant_vector
    from atlas_balance.ros.plants import AtlasPlant

    ab = atlas_balance_v5
    ctrl, _ = ab.controller("sliding-pd")
    plant = AtlasPlant(ab, lean=0.01)
    pv = plant_vector(ab.params, tau_max=ab.am.waist_effort)
    cmdv, last = np.zeros(N_CMD), np.zeros(N_CMD)
    n = 1000
    for k in range(n + 1):
        status = plant.observe()
        names, pos, vel, _, quat, omega = plant.messages()
        x = L.measured_state(ab.terms, L.joint_sample(ab.terms, k, names, pos, vel), L.imu_sample(k, quat, omega), "imu")
        if status >= 0 or k == n:
            break
        if k == 0:
            ctrl.reset(0.0, x[:2], x[2:], ab.control_dt)
        ctrl(plant.t, x[:2], x[2:]).to_vector(cmdv)
        guard_command(pv, cmdv, last)
        plant.step(M.waist_command(ab.terms, *cmdv[:5].tolist()))
    fin = plant.finish()
    traj = plant.trajectory()
    r = ab.run("sliding-pd", lean=0.01, duration=1.0, lean_source="imu")
    assert fin["status"] == r.status and traj.shape == (len(r.t), 5)
    assert np.array_equal(traj[:, 0], r.t)
    assert np.max(np.abs(traj[:, 1:3] - r.q)) < 1e-12 and np.max(np.abs(traj[:, 3:5] - r.qd)) < 1e-10
    assert fin["max_abs_back_torque"] == pytest.approx(np.max(np.abs(r.back_torque[:-1])), rel=1e-9)


@given(st.floats(1e-4, 0.1), st.integers(0, 10**15), st.lists(st.floats(-0.3, 0.3), min_size=21, max_size=41))
@settings(max_examples=60)
def test_the_control_period_is_robust_to_jitter_and_one_odd_stamp(period, t0, jitter):
    """Stamps k periods apart with up to 0.3 periods of jitter each, one of them a whole period
    late: the median interval stays inside the jitter's band, within 0.6 periods of the period,
    whatever the odd stamp does (one interval beside it is off by a whole period and more)."""
    ns = L.NS
    stamps = [t0 + int((k + j) * period * ns) for k, j in enumerate(jitter)]
    stamps[1] += int(period * ns)
    assert abs(L.control_period(stamps) - period) <= 0.6 * period + 2e-9


def test_the_control_period_needs_two_distinct_stamps():
    with pytest.raises(ValueError):
        L.control_period([5])
    with pytest.raises(ValueError):
        L.control_period([5, 5, 5])


def test_a_joint_state_without_the_controllers_joints_is_none_of_its_business():
    terms = RobotTerms()
    assert L.needs_joints(terms, ["l_arm_shz", "l_arm_shx"]) is False
    assert L.needs_joints(terms, [terms.ankle_joint, "back_bkx", "l_arm_shz"]) is True
    assert L.needs_joints(terms, ["back_bkx"]) is True  # one of them: a partial state, merged (JointMerger)
    with pytest.raises(L.Rejected, match="lacks"):
        L.joint_sample(terms, 0, ["back_bkx"], [0.0], [0.0])


def test_a_clock_mismatch_says_what_to_set():
    ns = L.NS
    assert "--use-sim-time" in L.clock_hint(12 * ns, use_sim_time=False)  # sim time, wall-clock node
    assert "without --use-sim-time" in L.clock_hint(1_798_000_000 * ns, use_sim_time=True)
    assert L.clock_hint(1_798_000_000 * ns, use_sim_time=False) is None
    assert L.clock_hint(12 * ns, use_sim_time=True) is None
    # a sim-time stamp is refused as stale by a wall-clock node: the hint is what makes it clear
    assert "ms old" in L.stamp_check(12 * ns, 1_798_000_000 * ns, 0.02, -1)


# ------------------------------------------------------------------ diagnostics


@pytest.mark.parametrize("phase, report, reason, level, message", [
    ("running", {"commands": 200, "holds": 0, "rejected": 0}, None, L.OK, "running: commanding every state"),
    ("inactive", {"commands": 0, "holds": 0, "rejected": 0}, None, L.OK, "inactive: commanding nothing"),
    ("running", {"commands": 190, "holds": 10, "rejected": 1}, "a NaN", L.WARN,
     "running: 10 holds, 1 states refused (last: a NaN)"),
    ("holding", {"commands": 0, "holds": 40, "rejected": 0}, "no fresh state for 21 ms (timeout 20 ms)", L.ERROR,
     "holding: no fresh state for 21 ms (timeout 20 ms)"),
    ("holding", {"commands": 0, "holds": 0, "rejected": 0}, None, L.ERROR, "holding: no state received yet"),
])
def test_the_diagnostic_level_says_whether_the_robot_is_commanded(phase, report, reason, level, message):
    d = L.diagnosis(phase, report, {"commands": 1}, reason, {"controller": "sliding-pd", "sigma": 0.5})
    assert (d.level, d.message) == (level, message)
    values = dict(d.values)
    assert values["phase"] == phase and values["controller"] == "sliding-pd" and values["sigma"] == "0.5"
    assert values["total commands"] == "1" and all(isinstance(v, str) for v in values.values())


def test_the_status_fields_name_every_value_once():
    assert len(set(L.STATUS_FIELDS)) == len(L.STATUS_FIELDS) == 21
    assert L.STATUS_FIELDS[-6:-1] == M.COMMAND_FIELDS and L.STATUS_FIELDS[-1] == "sent"  # WaistCommand's order


# ------------------------------------------------------------------ command interfaces

_finite = st.floats(-50.0, 50.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(pos=_finite, vel=_finite, eff=_finite, kp=st.floats(0.0, 1e5), kv=st.floats(0.0, 1e3), q=_finite, qd=_finite)
def test_the_effort_interface_sends_the_torque_the_pd_hardware_applies(pos, vel, eff, kp, kv, q, qd):
    """The servo computed in the node (effort) is the servo the five-interface hardware
    computes at the same joint state: tau = effort + stiffness (position - q) + damping
    (velocity - q_dot); the simulator applies it as the torque alone."""
    cmd = M.WaistCommand(pos, vel, eff, kp, kv)
    (tau,) = L.interface_data("effort", cmd, q, qd)
    pd = L.hardware_command("pd", cmd.to_list())
    assert tau == pytest.approx(pd.effort + pd.stiffness * (pd.position - q) + pd.damping * (pd.velocity - qd),
                                rel=1e-12, abs=1e-9)
    hw = L.hardware_command("effort", [tau])
    assert (hw.stiffness, hw.damping, hw.effort) == (0.0, 0.0, tau)


def test_the_effort_interface_is_clipped_and_never_sends_a_non_finite_value():
    cmd = M.WaistCommand(0.1, 0.0, 0.0, 1e5, 0.0)
    assert L.interface_data("effort", cmd, 0.0, 0.0, effort_limit=300.0) == [300.0]
    assert L.interface_data("effort", cmd, math.nan, 0.0) == [0.0]
    assert L.interface_data("effort", M.WaistCommand(0.0, 0.0, math.inf, 0.0, 0.0), 0.0, 0.0) == [0.0]


@settings(max_examples=300, deadline=None)
@given(pos=_finite, vel=_finite, eff=_finite, kp=st.floats(0.0, 1e5), kv=st.floats(0.0, 1e3), q=_finite, qd=_finite,
       kp_hw=st.floats(10.0, 1e5), kv_hw=st.floats(0.0, 1e3))
def test_the_position_set_point_makes_the_joints_servo_apply_the_commanded_torque(pos, vel, eff, kp, kv, q, qd,
                                                                                   kp_hw, kv_hw):
    """A JointGroupPositionController's hardware applies kp_hw (p - q) - kv_hw q_dot (velocity
    reference zero): the node's set-point p makes that the torque of the five-interface command."""
    cmd = M.WaistCommand(pos, vel, eff, kp, kv)
    (p,) = L.interface_data("position", cmd, q, qd, position_gains=(kp_hw, kv_hw))
    hw = L.hardware_command("position", [p], (kp_hw, kv_hw))
    assert (hw.position, hw.velocity, hw.effort, hw.stiffness, hw.damping) == (p, 0.0, 0.0, kp_hw, kv_hw)
    want = eff + kp * (pos - q) + kv * (vel - qd)
    got = hw.stiffness * (hw.position - q) + hw.damping * (hw.velocity - qd)
    assert got == pytest.approx(want, rel=1e-9, abs=1e-6 * (1 + abs(kp_hw * q)))


def test_the_position_set_point_is_bounded_and_never_non_finite():
    cmd = M.WaistCommand(0.12, -0.5, 3.0, 100.0, 5.0)
    assert L.interface_data("position", cmd) == [0.12]  # nothing measured: the command's position
    assert L.interface_data("position", M.WaistCommand(0.0, 0.0, 1e6, 0.0, 0.0), 0.0, 0.0, effort_limit=300.0,
                            position_gains=(1000.0, 0.0), position_range=(-0.5, 0.5)) == [0.3]
    assert L.interface_data("position", M.WaistCommand(0.0, 0.0, 1e6, 0.0, 0.0), 0.0, 0.0,
                            position_gains=(1000.0, 0.0), position_range=(-0.5, 0.5)) == [0.5]


def test_each_interface_has_its_hold():
    """pd: the hold itself (measured position, damping only); position: the measured position;
    effort: zero torque (docs/ros2.md: the robot side needs its own command timeout)."""
    hold = M.hold_command(0.05, 668.0)
    assert L.interface_hold("pd", hold) == [0.05, 0.0, 0.0, 0.0, 668.0]
    assert L.interface_hold("position", hold) == [0.05]
    assert L.interface_hold("effort", hold) == [0.0]


@pytest.mark.parametrize("interface, data, words", [
    ("effort", [1.0, 2.0], "an effort command has 1 entry, got 2"),
    ("pd", [1.0], "a pd command has 5 entries, got 1"),
    ("velocity", [1.0], "unknown command interface 'velocity'"),
])
def test_a_command_of_the_wrong_shape_is_refused_naming_it(interface, data, words):
    with pytest.raises(ValueError, match=words):
        L.hardware_command(interface, data)


# ------------------------------------------------------------------ joint states merged by name


def test_joint_states_split_across_messages_are_merged_by_name():
    """The ankle and back_bkx from separate publishers, stamped alike: one sample per pair of
    messages, the later stamp, each joint's own reading; a message with both is a sample at once."""
    m = L.JointMerger(TERMS, tolerance_ns=400_000)
    ank = TERMS.ankle_joint
    assert m.add(1_000_000, [ank, "l_arm_shz"], [0.01, 0.3], [0.1, 0.0]) is None  # back_bkx not yet
    s = m.add(1_000_100, ["back_bkx"], [-0.02], [0.2])
    assert s == L.JointSample(1_000_100, -0.02, 0.2, 0.01, 0.1) and m.merged == 1
    assert m.add(2_000_000, [ank], [0.011], [0.1]) is None  # 0.9 ms from the last back_bkx: no pair
    assert m.add(2_000_000, ["back_bkx"], [-0.021], [0.2]) == L.JointSample(2_000_000, -0.021, 0.2, 0.011, 0.1)
    both = m.add(3_000_000, ["back_bkx", ank], [-0.03, 0.02], [0.0, 0.0])
    assert both == L.JointSample(3_000_000, -0.03, 0.0, 0.02, 0.0) and m.merged == 2
    assert m.add(3_000_000, ["l_arm_shz"], [0.3], [0.0]) is None  # neither: nothing


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["ankle", "waist", "both"]), st.integers(0, 5_000_000),
                          st.floats(-3.0, 3.0), st.floats(-50.0, 50.0)), min_size=1, max_size=30),
       st.integers(0, 1_000_000))
def test_a_merged_sample_is_made_of_readings_within_the_tolerance(msgs, tol):
    """Whatever arrives in whatever order: every sample joins the latest reading of each joint,
    their stamps at most the tolerance apart, stamped with the later of the two."""
    m = L.JointMerger(TERMS, tol)
    latest = {}
    for kind, stamp, pos, vel in msgs:
        names = {"ankle": [TERMS.ankle_joint], "waist": ["back_bkx"], "both": [TERMS.ankle_joint, "back_bkx"]}[kind]
        s = m.add(stamp, names, [pos] * len(names), [vel] * len(names))
        for n in names:
            latest[n] = (stamp, pos, vel)
        if kind == "both":
            assert s == L.JointSample(stamp, pos, vel, pos, vel)
        elif s is not None:
            (sa, pa, va), (sb, pb, vb) = latest[TERMS.ankle_joint], latest["back_bkx"]
            assert abs(sa - sb) <= tol and s == L.JointSample(max(sa, sb), pb, vb, pa, va)
        else:
            other = "back_bkx" if kind == "ankle" else TERMS.ankle_joint
            assert other not in latest or abs(latest[other][0] - stamp) > tol


def test_a_bad_joint_in_a_split_message_is_refused():
    m = L.JointMerger(TERMS, 400_000)
    with pytest.raises(L.Rejected, match="back_bkx"):
        m.add(0, ["back_bkx"], [math.nan], [0.0])
    with pytest.raises(L.Rejected, match="velocities"):
        m.add(0, ["back_bkx"], [0.0], [])


def test_the_nodes_use_udp_unless_the_environment_names_its_transports():
    """DDS_TRANSPORTS: a killed subscriber's shared-memory port held Fast DDS's sender (commands
    to every other subscriber 1-2 s late); a user's own FASTDDS_BUILTIN_TRANSPORTS is kept."""
    from atlas_balance.ros import DDS_TRANSPORTS, dds_defaults

    assert dds_defaults({})[DDS_TRANSPORTS[0]] == "UDPv4"
    assert dds_defaults({DDS_TRANSPORTS[0]: "SHM"})[DDS_TRANSPORTS[0]] == "SHM"
