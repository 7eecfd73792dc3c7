"""Calibration on the robot (atlas_balance.atlas.calibration, ``calibrate``, ``atlas --params``,
``--upper-mass-scale``, ``--upper-com-scale``).

The ground truth of a perturbed robot is the identification reduction applied to the mass
properties MuJoCo has inside ``perturb_upper_body`` (``simulated_identification``): it reads
masses, centres of mass and inertias only, never a simulated motion or torque, so it is
independent of the calibration's experiments. The noise-free static grid of atlas/experiments.py
is not: it is the same measurement (held poses, servo torques) with the same settling and
compliance errors, and its two Kg's are ill-conditioned along the g = 0 band.

The calibrations here use a reduced grid and shorter moves than the command's defaults
(REDUCED: ~2 s of CPU each); their measured errors (docs) are what the tolerances allow, with a
margin: the compliant 3D robot's link 1 makes the measured coupling M12/M11 ~0.7 % stronger
than the rigid reduction's, hence b4 (a small difference of large terms) ~2.5 % larger.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from cli_helpers import run_main
from hypothesis import given, settings
from hypothesis import strategies as st

from atlas_balance.model.params import AcrobotParams

REDUCED = {"grid": (7, 7), "hold": 0.25, "move_reversals": 4}
#: the perturbed robot of the recovery test: upper-body mass x1.1 and its COM height x0.9 at once
PERTURBATION = (1.1, 0.9)
TOL = {"Kg1": 0.01, "Kg2": 0.01, "M12_M11": 0.02, "b4": 0.06}  # relative
TOL_OFFSET = 5e-4  # rad
TOL_FF = 0.5  # N m


@pytest.fixture(scope="module")
def ab(atlas_urdf, atlas_robot, mujoco):
    from atlas_balance.atlas import AtlasBalance

    return AtlasBalance(atlas_urdf, robot=atlas_robot)


@pytest.fixture(scope="module")
def perturbed(ab):
    """(calibration, true identification) of the perturbed robot."""
    from atlas_balance.atlas.calibration import calibrate, simulated_identification
    from atlas_balance.atlas.robustness import perturb_upper_body

    with perturb_upper_body(ab, *PERTURBATION):
        return calibrate(ab, **REDUCED), simulated_identification(ab)


@pytest.fixture(scope="module")
def nominal(ab):
    from atlas_balance.atlas.calibration import calibrate

    return calibrate(ab, **REDUCED, seed=3)


def _truth(ident) -> dict:
    return {"Kg1": ident.Kg1, "Kg2": ident.Kg2, "M12_M11": ident.M12_M11, "b4": ident.Kg2 - ident.Kg1 * ident.M12_M11,
            "posture_offset": ident.posture_offset, "waist_gravity_ff": ident.waist_gravity_ff}


def _assert_recovers(cal, truth: dict):
    for k, tol in TOL.items():
        assert cal.value(k) == pytest.approx(truth[k], rel=tol), k
    assert cal.value("posture_offset") == pytest.approx(truth["posture_offset"], abs=TOL_OFFSET)
    assert cal.value("waist_gravity_ff") == pytest.approx(truth["waist_gravity_ff"], abs=TOL_FF)


# ----------------------------------------------------------------------------- the ground truth


def test_the_truth_of_the_nominal_robot_is_its_urdf_identification(ab):
    from atlas_balance.atlas.calibration import simulated_identification

    tr = simulated_identification(ab)
    for k in ("m1", "m2", "L1", "Lc1", "Lc2", "Ic1", "Ic2"):
        assert getattr(tr.params, k) == pytest.approx(getattr(ab.ident.params, k), rel=1e-9), k
    assert tr.posture_offset == pytest.approx(ab.ident.posture_offset, abs=1e-12)
    assert tr.waist_gravity_ff == pytest.approx(ab.ident.waist_gravity_ff, rel=1e-9)


def test_the_truth_follows_the_perturbation(ab):
    """Mass x s scales m2 and Ic2 and nothing of link 1; a COM moved vertically at the balanced
    pose keeps that pose balanced and its waist torque (both are lateral moments), and keeps m2."""
    from atlas_balance.atlas.calibration import simulated_identification
    from atlas_balance.atlas.robustness import perturb_upper_body

    p0 = ab.ident.params
    with perturb_upper_body(ab, mass_scale=1.1):
        heavy = simulated_identification(ab)
    assert heavy.params.m2 == pytest.approx(1.1 * p0.m2, rel=1e-12)
    assert heavy.params.Ic2 == pytest.approx(1.1 * p0.Ic2, rel=1e-9)
    assert heavy.params.Lc2 == pytest.approx(p0.Lc2, rel=1e-9)
    assert heavy.params.m1 == pytest.approx(p0.m1, rel=1e-12)
    with perturb_upper_body(ab, com_height_scale=0.9):
        low = simulated_identification(ab)
    assert low.params.m2 == pytest.approx(p0.m2, rel=1e-12)
    assert low.params.Lc2 < 0.93 * p0.Lc2
    assert low.posture_offset == pytest.approx(ab.ident.posture_offset, abs=1e-12)
    assert low.waist_gravity_ff == pytest.approx(ab.ident.waist_gravity_ff, rel=1e-9)


# ----------------------------------------------------------------------------- what it recovers


def test_calibration_recovers_the_perturbed_robot(perturbed, ab):
    cal, truth = perturbed
    t = _truth(truth)
    _assert_recovers(cal, t)
    # and the perturbation is visible: the URDF's values are outside these tolerances (Kg2 is not:
    # more mass lower down keeps m2 Lc2 within 1 %)
    u = _truth(ab.ident)
    for k in ("Kg1", "M12_M11"):
        assert abs(t[k] / u[k] - 1) > 2 * TOL[k], k
    assert abs(t["posture_offset"] - u["posture_offset"]) > 2 * TOL_OFFSET
    assert abs(t["waist_gravity_ff"] - u["waist_gravity_ff"]) > 4 * TOL_FF
    # the inertia constants the dynamics fix (a..e: b4 and M12/M11 come from them)
    for k in ("a", "b", "d", "e"):
        assert cal.value(k) == pytest.approx(getattr(truth.params, k), rel=0.02), k


def test_calibration_of_the_nominal_robot_agrees_with_the_urdf(nominal, ab):
    _assert_recovers(nominal, _truth(ab.ident))
    for k, est in nominal.estimates.items():
        assert math.isfinite(est.value) and est.std >= 0.0, k


def test_the_notes_fast_moves_read_a_stronger_coupling(perturbed):
    """The note's 0.1 s square wave excites the compliance of link 1: its M12/M11 is larger
    than the slow moves' (which the fit keeps), and both above the rigid robot's."""
    cal, truth = perturbed
    assert cal.value("M12_M11_fast") > cal.value("M12_M11") > truth.M12_M11


def test_the_written_parameters_reproduce_the_fitted_constants(perturbed, ab):
    """The gauge: L1 and m2 of the URDF, c = -e L1 / g, and a, b, d, e as fitted; the Kg's are
    identify's fit of the written parameters (model.gravity over the FIT box)."""
    from atlas_balance.identification.reduce import FIT_Q1, FIT_Q2
    from atlas_balance.model.gravity import fit_gravity_model

    cal, _ = perturbed
    p, urdf = cal.params, ab.ident.params
    assert p.robot == "atlas"
    assert (p.L1, p.m2, p.g) == (urdf.L1, urdf.m2, urdf.g)
    for k in ("a", "b", "d", "e"):
        assert getattr(p, k) == pytest.approx(cal.value(k), rel=1e-12), k
    assert p.c == pytest.approx(-p.e * p.L1 / p.g, rel=1e-12)
    assert cal.value("c") == pytest.approx(p.c, rel=1e-12)
    fit = fit_gravity_model(p, FIT_Q1, FIT_Q2).model
    assert cal.value("Kg1") == pytest.approx(fit.Kg1, rel=1e-9)
    assert cal.value("Kg2") == pytest.approx(fit.Kg2, rel=1e-9)
    assert cal.value("M12_M11") == pytest.approx((p.b + p.c) / (p.a + p.b + 2 * p.c), rel=1e-12)
    assert cal.value("b4") == pytest.approx(fit.Kg2 - fit.Kg1 * cal.value("M12_M11"), rel=1e-9)
    assert cal.terms.posture_offset == cal.value("posture_offset")
    assert cal.terms.waist_gravity_ff == cal.value("waist_gravity_ff")


def test_c_is_not_identifiable_from_the_moves(perturbed):
    """Why c comes from e and L1: in the moves its regressor is nearly a combination of a's and
    b's (the lean follows the waist), so a free fit of it would be ill-conditioned."""
    from atlas_balance.atlas import calibration as C

    cal, _ = perturbed
    for mv in cal.moves:
        rec = np.stack([mv[k] for k in ("t", "q1", "q2", "q1_dot", "q2_dot", "tau2")], 1)
        A, _, _ = C._momentum_rows(rec, np.array(cal.gravity), cal.value("c"), 50, free_c=True)
        coef, *_ = np.linalg.lstsq(A[:, :2], A[:, 2], rcond=None)
        unexplained = np.sum((A[:, 2] - A[:, :2] @ coef) ** 2) / np.sum((A[:, 2] - A[:, 2].mean()) ** 2)
        assert unexplained < 0.02
        scaled = A / np.linalg.norm(A, axis=0)
        assert np.linalg.cond(scaled) > 5 * np.linalg.cond(scaled[:, :2])


_pos = st.floats(0.05, 200.0)


@settings(max_examples=60, deadline=None)
@given(m1=_pos, m2=_pos, L1=st.floats(0.1, 2.0), Lc1=st.floats(0.01, 1.5), Lc2=st.floats(0.01, 1.0),
       Ic1=st.floats(0.0, 20.0), Ic2=st.floats(0.0, 20.0), m1_ref=_pos, Lc1_ref=st.floats(0.01, 1.5),
       Ic1_ref=st.floats(0.0, 20.0))
def test_the_gauge_reproduces_any_physical_constants(m1, m2, L1, Lc1, Lc2, Ic1, Ic2, m1_ref, Lc1_ref, Ic1_ref):
    """For every acrobot and a reference of the same L1 and m2 (any link 1), the gauge writes
    parameters with exactly its a..e: c = -e L1/g always holds for a physical acrobot."""
    from atlas_balance.atlas.calibration import params_in_gauge

    p = AcrobotParams(m1=m1, m2=m2, L1=L1, Lc1=Lc1, Lc2=Lc2, Ic1=Ic1, Ic2=Ic2 + 1e-3)
    ref = AcrobotParams(m1=m1_ref, m2=m2, L1=L1, Lc1=Lc1_ref, Lc2=0.3, Ic1=Ic1_ref, Ic2=1.0, robot="atlas")
    q = params_in_gauge(p.a, p.b, p.d, p.e, ref)
    np.testing.assert_allclose(q.constants, p.constants, rtol=1e-9)
    assert (q.L1, q.m2) == (L1, m2)
    ratio = ref.Ic1 / (ref.m1 * ref.Lc1**2)
    assert q.Ic1 / (q.m1 * q.Lc1**2) == pytest.approx(ratio, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("change, word", [
    ({"b": 1.0}, "waist inertia b"),
    ({"a": 100.0}, "m2 L1^2"),
    ({"d": -1000.0}, "at or below the ankle"),
    ({"e": 10.0}, "upright"),
    ({"a": math.nan}, "non-finite a"),
])
def test_the_gauge_refuses_constants_no_robot_has(change, word, ab):
    from atlas_balance.atlas.calibration import CalibrationError, params_in_gauge

    p = ab.ident.params
    vals = {"a": p.a, "b": p.b, "d": p.d, "e": p.e, **change}
    with pytest.raises(CalibrationError, match=word.replace("^", r"\^")):
        params_in_gauge(vals["a"], vals["b"], vals["d"], vals["e"], p)


def test_the_torque_noise_is_averaged_per_sample(ab):
    """Held poses: the same seed gives the same averages; noise of std s per sample moves each
    pose's average by about s / sqrt(samples), not by s."""
    from atlas_balance.atlas import calibration as C

    args = (ab, (3, 3), 0.5, 0.25, 6.0)
    quiet, *_ = C._hold_poses(*args, 0.0, np.random.default_rng(1), None)
    again, *_ = C._hold_poses(*args, 0.0, np.random.default_rng(2), None)
    loud, *_ = C._hold_poses(*args, 20.0, np.random.default_rng(1), None)
    np.testing.assert_array_equal(quiet, again)  # no noise: the seed does not matter
    assert len(quiet) == len(loud) >= 2
    diff = np.abs(loud[:, 2:] - quiet[:, 2:])
    n = round(0.25 / ab.am.model.opt.timestep)
    assert diff.max() < 6 * 20.0 / math.sqrt(n)
    assert diff.max() > 0.0
    np.testing.assert_array_equal(loud[:, :2], quiet[:, :2])  # the angles are not noisy


@pytest.mark.parametrize("kw, word", [
    ({"torque_noise": -1.0}, "torque_noise"), ({"torque_noise": math.nan}, "torque_noise"),
    ({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"), ({"grid": (1, 7)}, "grid"), ({"grid": 7}, "grid"),
    ({"hold": 0.0}, "hold"), ({"move_amplitude": 1000.0}, "move_amplitude"), ({"move_reversals": 1}, "move_reversals"),
])
def test_bad_settings_are_refused_before_any_work(ab, kw, word):
    from atlas_balance.atlas.calibration import CalibrationError, calibrate

    with pytest.raises(CalibrationError, match=word):
        calibrate(ab, **kw)


# ----------------------------------------------------------------------------- the params file


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_the_params_file_round_trips(perturbed, tmp_path, suffix):
    from atlas_balance.model.params import load_params, load_robot_terms

    cal, _ = perturbed
    path = tmp_path / f"robot{suffix}"
    cal.write(path)
    assert load_params(str(path)) == cal.params
    terms = load_robot_terms(str(path))
    assert terms == cal.terms
    assert terms.posture_offset == cal.value("posture_offset")
    text = path.read_text()
    data = json.loads(text) if suffix == ".json" else __import__("tomllib").loads(text)
    info = data["identification"]
    assert info["M12_M11"] == pytest.approx(cal.value("M12_M11"), rel=1e-12)
    assert info["calibration"]["b4"] == pytest.approx(cal.value("b4"), rel=1e-12)
    assert info["calibration"]["b4_urdf"] == pytest.approx(cal.estimates["b4"].urdf, rel=1e-12)


def test_use_params_changes_the_controllers_model_only(perturbed, ab, atlas_urdf, atlas_robot):
    from atlas_balance.atlas import AtlasBalance

    cal, _ = perturbed
    other = AtlasBalance(atlas_urdf, robot=atlas_robot, params=cal)
    assert other.params == cal.params and other.terms == cal.terms
    assert other.theta0 == cal.value("posture_offset") and other.waist_gravity == cal.value("waist_gravity_ff")
    assert other.ident.params == ab.ident.params  # the simulated robot's identification stays the URDF's
    np.testing.assert_array_equal(other.am.model.body_mass, ab.am.model.body_mass)
    ctrl, _ = other.controller("limit-aware")
    assert ctrl.params == cal.params


def test_perturbation_is_of_the_robot_whatever_the_controllers_model(perturbed, ab, atlas_urdf, atlas_robot):
    from atlas_balance.atlas import AtlasBalance
    from atlas_balance.atlas.robustness import perturb_upper_body

    cal, _ = perturbed
    other = AtlasBalance(atlas_urdf, robot=atlas_robot, params=cal)
    assert other.theta0 != ab.theta0
    with perturb_upper_body(ab, 1.0, 0.9), perturb_upper_body(other, 1.0, 0.9):
        np.testing.assert_array_equal(other.am.model.body_ipos, ab.am.model.body_ipos)


@pytest.mark.parametrize("change, word", [({"stance": "left"}, "left foot"), ("posture", "another posture")])
def test_use_params_refuses_another_stance_or_posture(perturbed, ab, atlas_urdf, atlas_robot, change, word):
    from atlas_balance.atlas import AtlasBalance
    from atlas_balance.atlas.sim import AtlasSimError

    cal, _ = perturbed
    if change == "posture":
        terms = dataclasses.replace(cal.terms, posture={**cal.terms.posture, "l_arm_shx": -1.3})
    else:
        terms = dataclasses.replace(cal.terms, **change)
    other = AtlasBalance(atlas_urdf, robot=atlas_robot)
    with pytest.raises(AtlasSimError, match=word):
        other.use_params(cal.params, terms)


def test_atlas_params_uses_the_file(perturbed, tmp_path, atlas_urdf):
    cal, _ = perturbed
    path = tmp_path / "robot.toml"
    cal.write(path)
    r = run_main("atlas", "--urdf", atlas_urdf, "--params", path, "--controller", "limit-aware", "--lean", "0.002",
                 "--duration", "0.3", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert AcrobotParams(**s["controller_model"]["params"]) == cal.params
    assert AcrobotParams(**s["identified_params"]) == cal.params
    assert s["controller_model"]["posture_offset"] == cal.value("posture_offset")
    assert s["posture_offset"] == cal.value("posture_offset")  # the run's lean reference
    assert s["waist_gravity_ff"] == cal.value("waist_gravity_ff")  # fed forward by the loop


def test_the_ros_controller_reads_the_calibrated_file(perturbed, tmp_path):
    """``ros controller --params robot.toml``: the node's controller is built from the file's
    parameters and its terms (checked before rclpy starts)."""
    from atlas_balance.cli import build_parser, ros_cmd

    cal, _ = perturbed
    path = tmp_path / "robot.toml"
    cal.write(path)
    args = build_parser().parse_args(["ros", "controller", "--params", str(path), "--controller", "limit-aware"])
    ctrl, params, terms, *_ = ros_cmd.controller_setup(args)
    assert params == cal.params and terms == cal.terms
    assert ctrl.params == cal.params


def test_atlas_upper_body_flags_change_the_robot_not_the_model(atlas_urdf, ab):
    base = ("atlas", "--urdf", atlas_urdf, "--controller", "none", "--lean", "0.005", "--duration", "0.3", "--json")
    runs = {}
    for scales in (("1", "1"), ("1", "0.9"), ("1.1", "1")):
        r = run_main(*base, "--upper-mass-scale", scales[0], "--upper-com-scale", scales[1])
        assert r.returncode == 0, r.stderr
        runs[scales] = json.loads(r.stdout)
    nominal = runs[("1", "1")]
    for scales, s in runs.items():
        assert AcrobotParams(**s["controller_model"]["params"]) == ab.ident.params
        assert s["upper_body"] == {"mass_scale": float(scales[0]), "com_height_scale": float(scales[1])}
        if scales != ("1", "1"):
            assert s["final_state"] != nominal["final_state"]  # the robot falls differently


# ----------------------------------------------------------------------------- bad input


def _one_line(r):
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    return lines[0]


@pytest.mark.parametrize("argv, word", [
    (["--upper-mass-scale", "2"], "--upper-mass-scale"), (["--upper-mass-scale", "abc"], "--upper-mass-scale"),
    (["--upper-com-scale", "0.4"], "--upper-com-scale"), (["--upper-com-scale", "nan"], "--upper-com-scale"),
    (["--torque-noise", "-1"], "--torque-noise"), (["--torque-noise", "inf"], "--torque-noise"),
    (["--seed", "-1"], "--seed"), (["--seed", "1.5"], "--seed"),
    (["--out", "robot.txt"], "--out"), (["--out", "no/such/folder/robot.toml"], "--out"),
    (["--plot", "cal.jpg"], "--plot"), (["--stance", "middle"], "middle"), (["--lift", "3"], "--lift"),
])
def test_calibrate_bad_input_exits_2_before_any_work(argv, word, tmp_path):
    """A missing URDF beside the bad flag: the flag is reported, so it was checked first."""
    r = run_main("calibrate", "--urdf", tmp_path / "missing.urdf", *argv, cwd=tmp_path)
    assert word in _one_line(r)


@pytest.mark.parametrize("argv, word", [
    (["--upper-mass-scale", "1.6"], "--upper-mass-scale"), (["--upper-com-scale", "x"], "--upper-com-scale"),
    (["--params", "missing.toml"], "missing.toml"), (["--params", "robot.txt"], "robot.txt"),
    (["--params", ""], "--params"),
])
def test_atlas_bad_new_flags_exit_2_before_any_work(argv, word, tmp_path, mujoco):
    r = run_main("atlas", "--urdf", tmp_path / "missing.urdf", *argv, cwd=tmp_path)
    assert word in _one_line(r)


def test_atlas_params_of_another_stance_exits_2(perturbed, tmp_path, atlas_urdf):
    cal, _ = perturbed
    path = tmp_path / "left.toml"
    path.write_text(cal.params_file_text(".toml").replace('stance = "right"', 'stance = "left"'))
    r = run_main("atlas", "--urdf", atlas_urdf, "--params", path, "--duration", "0.1")
    line = _one_line(r)
    assert "left.toml" in line and "left foot" in line


def test_plot_calibration(perturbed, tmp_path):
    from figcheck import png_shape

    from atlas_balance.plotting import close_figure
    from atlas_balance.plotting.calibration_plots import plot_calibration

    cal, _ = perturbed
    fig = plot_calibration(cal, tmp_path / "cal.png")
    titles = " ".join(ax.get_title() for ax in fig.axes)
    close_figure(fig)
    h, w = png_shape(tmp_path / "cal.png")
    assert w > 2 * h
    assert f"{cal.value('M12_M11'):.4f}" in titles and f"{cal.value('Kg1'):.0f}" in titles


@pytest.mark.slow
def test_calibrate_then_balance_the_robot_the_urdf_gets_wrong(tmp_path, atlas_urdf, mujoco):
    """The two commands: the upper body's COM 10 % lower than the URDF says; limit-aware on the
    URDF's model falls from 10 mrad, on the calibrated params it balances."""
    out = tmp_path / "robot.toml"
    r = run_main("calibrate", "--urdf", atlas_urdf, "--upper-com-scale", "0.9", "--out", out, "--quiet",
                 "--plot", tmp_path / "cal.png")
    assert r.returncode == 0, r.stderr
    assert out.is_file() and (tmp_path / "cal.png").is_file()
    run = ("atlas", "--urdf", atlas_urdf, "--upper-com-scale", "0.9", "--lean", "0.01", "--controller", "limit-aware",
           "--json")
    urdf = json.loads(run_main(*run).stdout)
    calibrated = json.loads(run_main(*run, "--params", out).stdout)
    assert urdf["status"] == "fell"
    assert calibrated["status"] == "balanced"
