"""Identification: exact recovery on a synthetic two-link MuJoCo robot; the Atlas URDF's
reduction (mass, sign mapping, posture offset, foot exit lean); computed vs measured on the
3D simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from atlas_balance import AcrobotParams, gravity_vector, mass_matrix
from atlas_balance.identification import (
    IdentificationError, PlanarRobot, UrdfError, identify, load_urdf, parse_urdf,
    posture_angles, reduce_planar,
)
from atlas_balance.identification.reduce import bodies_from_mujoco

# chosen parameters of the synthetic robot; link 2 is made of two bodies so the composite
# (parallel-axis) step is exercised
M1, LC1, I1 = 7.0, 0.45, 0.31
L1 = 0.9
MA, ZA, IA = 3.0, 0.2, 0.05
MB, ZB, IB = 2.0, 0.6, 0.02
X_OFF = 0.07  # off-plane (x) offset of the COMs: must not matter for roll


def _expected():
    m2 = MA + MB
    c = (MA * ZA + MB * ZB) / m2
    Ic2 = IA + IB + MA * (ZA - c) ** 2 + MB * (ZB - c) ** 2
    return AcrobotParams(m1=M1, m2=m2, L1=L1, Lc1=LC1, Lc2=c, Ic1=I1, Ic2=Ic2)


SYNTH = f"""
<mujoco>
  <option gravity="0 0 -9.81"/>
  <worldbody>
    <body name="link1">
      <joint name="ankle" type="hinge" axis="-1 0 0" pos="0 0 0"/>
      <inertial pos="{X_OFF} 0 {LC1}" mass="{M1}" diaginertia="{I1} 0.7 0.4"/>
      <body name="link2" pos="0 0 {L1}">
        <joint name="waist" type="hinge" axis="-1 0 0" pos="0 0 0"/>
        <inertial pos="{-X_OFF} 0 {ZA}" mass="{MA}" diaginertia="{IA} 0.2 0.2"/>
        <body name="head" pos="0 0 0">
          <inertial pos="0.03 0 {ZB}" mass="{MB}" diaginertia="{IB} 0.1 0.1"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _synthetic(mujoco):
    model = mujoco.MjModel.from_xml_string(SYNTH)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    bodies, ids = bodies_from_mujoco(model, data)
    is2 = np.array([n in ("link2", "head") for n in bodies.names])
    pr = PlanarRobot(bodies.subset(~is2), bodies.subset(is2), np.zeros(2), np.array([0.0, L1]),
                     0.0, (-0.1, 0.1), 0.0)
    return model, data, pr


def test_synthetic_two_link_recovered_exactly(mujoco):
    _, _, pr = _synthetic(mujoco)
    got, neglected = reduce_planar(pr)
    want = _expected()
    for k in ("m1", "m2", "L1", "Lc1", "Lc2", "Ic1", "Ic2"):
        assert getattr(got, k) == pytest.approx(getattr(want, k), rel=1e-12, abs=1e-13), k
    assert pr.balanced_lean() == pytest.approx(0.0, abs=1e-15)
    assert all(abs(v) < 1e-12 for v in neglected.values())


def test_synthetic_matches_mujoco_dynamics(mujoco):
    """The recovered acrobot's M(q) and G(q) equal MuJoCo's own for the two-link robot."""
    model, data, pr = _synthetic(mujoco)
    p, _ = reduce_planar(pr)
    for q in ([0.0, 0.0], [0.2, -0.4], [-0.3, 0.7]):
        data.qpos[:] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        M = np.zeros((2, 2))
        try:
            mujoco.mj_fullM(model, data, M)  # MuJoCo >= 3.3 signature
        except TypeError:
            mujoco.mj_fullM(model, M, data.qM)
        np.testing.assert_allclose(M, mass_matrix(p, q), rtol=1e-10, atol=1e-12)
        # qfrc_bias at rest is the gravity vector G(q) of M qdd + C qd + G = tau
        np.testing.assert_allclose(data.qfrc_bias, gravity_vector(p, q), rtol=1e-10, atol=1e-10)
        # the exact planar model of the reduction agrees too
        np.testing.assert_allclose(pr.mass_matrix(q[0], q[1]), M, rtol=1e-10)


def test_total_mass_matches_file(atlas_robot, atlas_urdf):
    import xml.etree.ElementTree as ET

    masses = [float(m.get("value")) for m in ET.parse(atlas_urdf).getroot().iter("mass")]
    ident = identify(atlas_robot, "right", "zero")
    assert ident.total_mass == pytest.approx(sum(masses), abs=1e-9)
    assert ident.total_mass == pytest.approx(174.31, abs=0.01)
    foot = atlas_robot.links["r_foot"].mass
    assert ident.params.m1 + ident.params.m2 + foot == pytest.approx(ident.total_mass, rel=1e-12)


def test_sign_mapping_pinned_against_forward_kinematics(atlas_robot):
    """q1 = akx (foot flat), q2 = -back_bkx: checked against an independent FK of the URDF (at
    the zero posture exactly: no swing-leg lift)."""
    ident = identify(atlas_robot, "right", "zero", lift=0.0)
    pr = ident.planar
    akx, bkx = 0.05, 0.1
    poses = atlas_robot.forward_kinematics({"r_leg_akx": akx, "back_bkx": bkx})
    Rf, pf = poses["r_foot"]
    num, M = np.zeros(3), 0.0
    for name, link in atlas_robot.links.items():
        if name == "r_foot" or link.mass == 0:
            continue
        R, p = poses[name]
        num += link.mass * (Rf.T @ (p + R @ link.com - pf))
        M += link.mass
    y_fk = num[1] / M
    assert pr.com_y(akx, -bkx) == pytest.approx(y_fk, abs=1e-12)
    # positive q1 leans left (COM toward +y); positive q2 bends the upper body left
    assert pr.com_y(0.05, 0.0) > pr.com_y(0.0, 0.0)
    assert pr.com_y(0.0, 0.1) > pr.com_y(0.0, 0.0)


def test_atlas_reduction_numbers(atlas_robot):
    r = identify(atlas_robot, "right", "zero")
    p = r.params
    # errata 11: the COM sits ~0.11 m beside the stance ankle at the zero pose; right stance
    # -> it is to the left, so the balanced lean is to the right (negative)
    assert 0.10 < r.com_offset_at_posture < 0.125
    assert r.posture_offset == pytest.approx(-math.atan2(r.com_offset_at_posture,
                                                         math.sqrt(r.com_height**2 - r.com_offset_at_posture**2)), abs=1e-9)
    assert -0.105 < r.posture_offset < -0.09
    # errata 12: foot half-width 0.067 m, COM 1.17 m up -> ~0.057 rad
    assert r.foot_y[1] == pytest.approx(0.0669435, abs=1e-6)
    assert r.com_exit_lean[1] == pytest.approx(0.057, abs=0.002)
    assert r.waist_limits == {"lower": -0.523599, "upper": 0.523599, "effort": 300.0, "velocity": 12.0}
    # acrobot vs multibody (what the planar reduction neglects costs < 1 %)
    assert r.M12_M11 == pytest.approx(r.M12_M11_exact, rel=0.01)
    assert r.Kg1 == pytest.approx(r.Kg1_exact, rel=0.01)
    assert r.Kg2 == pytest.approx(r.Kg2_exact, rel=0.01)
    assert 1.0 < p.L1 < 1.2 and 0.25 < p.Lc2 < 0.35
    left = identify(atlas_robot, "left", "zero")
    assert left.posture_offset == pytest.approx(-r.posture_offset, abs=0.005)
    assert left.params.m2 == pytest.approx(p.m2)
    down = identify(atlas_robot, "right", "arms-down")
    assert down.params.Ic2 < 0.85 * p.Ic2  # the straight-out arms dominate the roll inertia (errata 13)


def test_posture_errors(atlas_robot, tmp_path):
    with pytest.raises(IdentificationError, match="no movable joint 'nope'"):
        posture_angles(atlas_robot, {"nope": 0.1})
    with pytest.raises(IdentificationError, match="outside its limits"):
        posture_angles(atlas_robot, {"back_bkx": 1.0})
    f = tmp_path / "p.toml"
    f.write_text("[posture]\nback_bkx = 0.1\n")
    assert posture_angles(atlas_robot, str(f)) == {"back_bkx": 0.1}
    with pytest.raises(IdentificationError, match="unknown stance"):
        identify(atlas_robot, "middle")


def test_urdf_errors():
    with pytest.raises(UrdfError, match="not well-formed"):
        parse_urdf("<robot><link")
    with pytest.raises(UrdfError, match="no joint 'r_leg_akx'"):
        identify(parse_urdf("<robot name='x'><link name='a'/></robot>"))
    with pytest.raises(UrdfError, match="does not exist"):
        load_urdf("/nonexistent/robot.urdf")


def test_computed_matches_measured_on_3d_simulation(atlas_urdf, atlas_robot, mujoco):
    """Static gravity grid and fast waist moves on the MuJoCo robot vs the reduction.

    Tolerances: Kg1, Kg2 and the equilibrium slope within 8 % (the poses lie along the g = 0
    band, so Kg1 and Kg2 are fitted from nearly collinear points; servo and contact compliance
    add a few N m); the fast-move slope within 8 % of -M12/M11 (the fit absorbs gravity drift
    with a quadratic in t, Coriolis terms remain)."""
    from atlas_balance.atlas import AtlasBalance
    from atlas_balance.atlas.experiments import compare, fast_moves, static_gravity_grid

    ab = AtlasBalance(atlas_urdf, robot=atlas_robot)  # its own model: static_gravity_grid re-tunes servos
    assert float(np.sum(ab.am.model.body_mass)) == pytest.approx(174.308, abs=1e-3)
    static = static_gravity_grid(ab)
    moves = fast_moves(ab, reversals=8)
    c = compare(ab.ident, static, moves)
    assert static["n_poses"] >= 12
    # pose by pose the measured gravity load matches the multibody computation within 20 N m
    # (the loads span about +-60 N m in the band)
    assert static["max_abs_diff_g"] < 20.0
    assert np.ptp(static["g_measured"]) > 60.0
    assert abs(c["Kg1_multibody"]["rel_diff"]) < 0.08
    assert abs(c["Kg2_multibody"]["rel_diff"]) < 0.08
    assert abs(c["equilibrium_slope"]["rel_diff"]) < 0.08
    assert abs(c["fast_move_slope"]["rel_diff"]) < 0.08
    assert moves["slope"] < 0
    # the computed equilibrium line differs from the note's older drcsim line q2 = 4(-q1+0.125)
    assert static["equilibrium_line"]["slope"] == pytest.approx(5.4, abs=0.5)


def test_plot_identification_figure(tmp_path):
    """Made-up measurements (no MuJoCo): the static poses coloured by the measured load with
    both equilibrium lines, measured against computed loads, and the fast moves' q1 vs q2."""
    import matplotlib.pyplot as plt
    from figcheck import assert_png_size, legend_texts

    from atlas_balance.plotting import close_figure
    from atlas_balance.plotting.atlas_plots import plot_identification

    rng = np.random.default_rng(0)
    q1, q2 = rng.uniform(-0.1, 0.1, 12), rng.uniform(-0.3, 0.3, 12)
    static = {"q1": q1.tolist(), "q2": q2.tolist(), "g_measured": (900 * q1 + 200 * q2).tolist(),
              "g_computed": (880 * q1 + 210 * q2).tolist(), "Kg1": 900.0, "Kg2": 200.0,
              "computed_multibody": {"Kg1": 880.0, "Kg2": 210.0}}
    t = np.linspace(0, 1, 50)
    moves = {"q2": np.sin(t).tolist(), "q1": (-0.3 * np.sin(t)).tolist(), "slope": -0.3, "expected": -0.31}
    fig = plot_identification(static, moves, tmp_path / "i.png")
    poses, loads, fast, colorbar = fig.axes
    assert colorbar.get_ylabel() == "measured g = -g(1) [N m]"
    assert poses.get_title() == "static poses (Fig 4)"
    np.testing.assert_array_equal(poses.collections[0].get_offsets(), np.stack([q2, q1], 1))
    measured, computed = poses.get_lines()
    np.testing.assert_allclose(measured.get_ydata(), -200 / 900 * measured.get_xdata())
    np.testing.assert_allclose(computed.get_ydata(), -210 / 880 * computed.get_xdata())
    assert legend_texts(poses) == ["equilibrium, measured fit", "equilibrium, computed"]
    assert loads.get_title() == "Kg1 900 vs 880, Kg2 200 vs 210"
    np.testing.assert_array_equal(loads.get_lines()[0].get_xdata(), static["g_computed"])
    assert fast.get_title() == "fast moves: slope -0.300 (-M12/M11 -0.310)"
    np.testing.assert_array_equal(fast.get_lines()[0].get_ydata(), moves["q1"])
    assert_png_size(tmp_path / "i.png", 14, 4.2, plt.rcParams["figure.dpi"])
    close_figure(fig)
    given = plt.figure()
    assert plot_identification(static, moves, fig=given) is given and len(given.axes) == 4
    plt.close(given)


def test_a_urdf_that_is_not_one_tree_names_the_loose_links():
    inertial = "<inertial><mass value='1'/><inertia ixx='1' iyy='1' izz='1'/></inertial>"
    text = f"<robot name='r'><link name='pelvis'>{inertial}</link><link name='arm'>{inertial}</link></robot>"
    with pytest.raises(UrdfError, match=r"is not one tree: 2 links have no parent joint \('pelvis', 'arm'\)"):
        parse_urdf(text, "r.urdf")


@pytest.mark.parametrize("joint, stance", [("back_bkx", "right"), ("r_leg_akx", "right"), ("l_leg_akx", "left")])
def test_the_atlas_urdf_without_a_needed_joint_names_it(atlas_urdf, tmp_path, joint, stance):
    """The Atlas URDF with the waist or a stance ankle cut out: the loader names the joint, not
    the two roots the cut leaves; another foot's ankle is not needed."""
    import re

    from atlas_balance.identification import load_robot

    text = atlas_urdf.read_text()
    cut = re.sub(rf'<joint name="{joint}".*?</joint>', "", text, count=1, flags=re.S)
    assert cut != text
    path = tmp_path / "cut.urdf"
    path.write_text(cut)
    with pytest.raises(UrdfError, match=rf"has no joint '{joint}' \(the {'waist' if joint == 'back_bkx' else stance}"):
        load_robot(path, stance)
    if joint != "back_bkx":  # standing on the other foot, the tree is what is wrong
        other = "left" if stance == "right" else "right"
        with pytest.raises(UrdfError, match="is not one tree"):
            load_robot(path, other)


def test_a_folder_given_as_posture_is_called_a_folder(atlas_robot, tmp_path):
    with pytest.raises(IdentificationError, match="is a folder"):
        posture_angles(atlas_robot, str(tmp_path))
