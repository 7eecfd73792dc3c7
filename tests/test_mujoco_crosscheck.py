"""The hand-written dynamics (eqs. 1-7, errata 1) against an independent engine: the same
two-link acrobot built as a MuJoCo model, on random states and torques (test-only dependency)."""

from __future__ import annotations

import numpy as np
import pytest

from atlas_balance import AcrobotParams, coriolis_vector, forward_dynamics, gravity_vector, mass_matrix
from atlas_balance.model.dynamics import link_points


def acrobot_mjcf(p: AcrobotParams) -> str:
    """Planar acrobot in the lateral (y, z) plane. Hinge axes are -x so that a positive angle
    tilts +z toward +y: the robot leans to its left (docs/conventions.md). Joint 2 sits L1 up
    link 1; its angle is relative to link 1. The roll-axis (x) inertia is Ic."""

    def inertia(I):
        I = max(I, 1e-9)
        return f"{I!r} {I!r} {I!r}"

    return f"""
<mujoco model="acrobot">
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0 0 {-p.g!r}" timestep="0.001" integrator="RK4">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="q1" type="hinge" axis="-1 0 0" pos="0 0 0"/>
      <inertial pos="0 0 {p.Lc1!r}" mass="{p.m1!r}" diaginertia="{inertia(p.Ic1)}"/>
      <site name="waist1" pos="0 0 {p.L1!r}"/>
      <body name="link2" pos="0 0 {p.L1!r}">
        <joint name="q2" type="hinge" axis="-1 0 0" pos="0 0 0"/>
        <inertial pos="0 0 {p.Lc2!r}" mass="{p.m2!r}" diaginertia="{inertia(p.Ic2)}"/>
        <site name="com2" pos="0 0 {p.Lc2!r}"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _full_mass_matrix(mujoco, m, d, dst):
    """mj_fullM across MuJoCo versions: (m, dst, d.qM) before 3.3.x, (m, d, dst) after."""
    if hasattr(d, "qM"):
        mujoco.mj_fullM(m, dst, d.qM)
    else:
        mujoco.mj_fullM(m, d, dst)


PARAMS = [
    AcrobotParams.seed_example(),
    AcrobotParams(m1=60.0, m2=45.0, L1=0.9, Lc1=0.55, Lc2=0.35, Ic1=4.0, Ic2=2.5),
    AcrobotParams(m1=0.3, m2=2.0, L1=0.4, Lc1=0.1, Lc2=0.8, Ic1=0.01, Ic2=0.3, g=3.7),
]


def _model(mujoco, p):
    m = mujoco.MjModel.from_xml_string(acrobot_mjcf(p))
    return m, mujoco.MjData(m)


def _random(n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (n, 2)), rng.uniform(-5, 5, (n, 2)), rng.uniform(-50, 50, n)


@pytest.mark.parametrize("params", PARAMS)
def test_accelerations_match_mujoco(mujoco, params):
    m, d = _model(mujoco, params)
    q, qd, tau = _random(100, seed=1)
    ours = forward_dynamics(params, q, qd, tau)
    for i in range(100):
        d.qpos[:] = q[i]
        d.qvel[:] = qd[i]
        d.qfrc_applied[:] = [0.0, tau[i]]
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(ours[i], d.qacc, rtol=1e-9, atol=1e-9 * (1 + np.abs(d.qacc).max()))


@pytest.mark.parametrize("params", PARAMS)
def test_mass_matrix_and_bias_match_mujoco(mujoco, params):
    m, d = _model(mujoco, params)
    q, qd, _ = _random(100, seed=2)
    M = mass_matrix(params, q)
    bias = coriolis_vector(params, q, qd) + gravity_vector(params, q)
    full = np.zeros((2, 2))
    for i in range(100):
        d.qpos[:] = q[i]
        d.qvel[:] = qd[i]
        mujoco.mj_forward(m, d)
        _full_mass_matrix(mujoco, m, d, full)
        np.testing.assert_allclose(M[i], full, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(bias[i], d.qfrc_bias, rtol=1e-9, atol=1e-9 * (1 + np.abs(d.qfrc_bias).max()))


def test_gravity_alone_matches_mujoco_at_rest(mujoco, seed_params):
    """At rest the bias is the gravity vector alone: pins the sign of errata 1 independently."""
    m, d = _model(mujoco, seed_params)
    for q in ([0.1, 0.0], [0.0, 0.3], [-0.2, 0.5]):
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(gravity_vector(seed_params, q), d.qfrc_bias, rtol=1e-10, atol=1e-12)


def test_positive_angles_lean_toward_positive_y(mujoco, seed_params):
    """The MuJoCo model's geometry agrees with link_points: positive q leans the robot left (+y)."""
    m, d = _model(mujoco, seed_params)
    q = np.array([0.3, -0.5])
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    pts = link_points(seed_params, q)
    np.testing.assert_allclose(d.site("waist1").xpos[1:], pts["waist"], atol=1e-12)
    np.testing.assert_allclose(d.site("com2").xpos[1:], pts["com2"], atol=1e-12)
    assert d.site("waist1").xpos[1] > 0


def test_trajectory_matches_mujoco_rollout(mujoco, seed_params):
    """A passive 0.5 s swing integrated by MuJoCo's RK4 and by ours stays together."""
    from atlas_balance.model.kernels import command_vector, plant_vector, rk4_step

    m, d = _model(mujoco, seed_params)
    x0 = np.array([0.3, -0.4, 0.5, 1.0])
    d.qpos[:] = x0[:2]
    d.qvel[:] = x0[2:]
    s = x0.copy()
    plant = plant_vector(seed_params)
    cmd = command_vector()
    for _ in range(500):
        mujoco.mj_step(m, d)
        rk4_step(plant, cmd, s, m.opt.timestep)
    np.testing.assert_allclose(s, np.concatenate([d.qpos, d.qvel]), atol=1e-8)
