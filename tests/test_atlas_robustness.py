"""The 3D robustness study (atlas_balance.atlas.robustness): the perturbations are what they say
(checked against the identification and against MuJoCo's own centre of mass), the nominal model
comes back, and the lean sensor's errors enter the controller's measurement only."""

from __future__ import annotations

import numpy as np
import pytest
from recorder import Recorder

from atlas_balance.errors import InputError


@pytest.fixture(scope="module")
def ab(atlas_urdf, atlas_robot, mujoco):
    from atlas_balance.atlas import AtlasBalance

    return AtlasBalance(atlas_urdf, robot=atlas_robot)


def _upper_com(ab, bodies):
    from atlas_balance.atlas.robustness import _balanced_data

    d = _balanced_data(ab)
    m = ab.am.model
    w = m.body_mass[bodies]
    com = (d.xipos[bodies] * w[:, None]).sum(0) / w.sum()
    return com, float(d.xanchor[ab.am.ids["waist_jnt"], 2])


def test_the_upper_body_is_the_identifications_link_2(ab):
    from atlas_balance.atlas.robustness import upper_body

    m = ab.am.model
    bodies = upper_body(ab)
    names = {m.body(b).name for b in bodies}
    assert "utorso" in names and m.body(ab.am.ids["root"]).name not in names
    # two independent routes to the same mass: MuJoCo's body tree and the URDF reduction
    assert m.body_mass[bodies].sum() == pytest.approx(float(np.sum(ab.ident.planar.link2.mass)), rel=1e-9)


@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_mass_scale_scales_the_upper_body_only_and_is_undone(ab, scale):
    from atlas_balance.atlas.robustness import perturb_upper_body, upper_body

    m = ab.am.model
    bodies = upper_body(ab)
    mass0, inertia0 = m.body_mass.copy(), m.body_inertia.copy()
    others = np.setdiff1d(np.arange(m.nbody), bodies)
    with perturb_upper_body(ab, mass_scale=scale):
        assert m.body_mass[bodies].sum() == pytest.approx(scale * mass0[bodies].sum(), rel=1e-12)
        np.testing.assert_allclose(m.body_inertia[bodies], scale * inertia0[bodies], rtol=1e-12)
        np.testing.assert_array_equal(m.body_mass[others], mass0[others])
    np.testing.assert_array_equal(m.body_mass, mass0)
    np.testing.assert_array_equal(m.body_inertia, inertia0)


@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_com_height_scale_scales_the_height_above_the_waist_axis(ab, scale):
    from atlas_balance.atlas.robustness import perturb_upper_body, upper_body

    bodies = upper_body(ab)
    com0, z_axis = _upper_com(ab, bodies)
    with perturb_upper_body(ab, com_height_scale=scale):
        com1, z_axis1 = _upper_com(ab, bodies)
    assert z_axis1 == pytest.approx(z_axis, abs=1e-12)
    assert (com1[2] - z_axis) == pytest.approx(scale * (com0[2] - z_axis), rel=1e-9)
    np.testing.assert_allclose(com1[:2], com0[:2], atol=1e-12)  # a vertical move only
    np.testing.assert_allclose(_upper_com(ab, bodies)[0], com0, atol=1e-15)  # undone


def test_the_nominal_model_comes_back_after_an_error(ab):
    from atlas_balance.atlas.robustness import perturb_upper_body

    m = ab.am.model
    ipos0 = m.body_ipos.copy()
    with pytest.raises(RuntimeError):
        with perturb_upper_body(ab, 1.1, 1.1):
            raise RuntimeError("boom")
    np.testing.assert_array_equal(m.body_ipos, ipos0)


def test_sensor_errors_enter_the_measurement_only(ab):
    plain = ab.run("limit-aware", lean=0.005, duration=0.4, lean_source="imu")
    zero = ab.run("limit-aware", lean=0.005, duration=0.4, lean_source="imu", lean_bias=0.0, lean_noise=0.0)
    np.testing.assert_array_equal(plain.q, zero.q)
    a = ab.run("limit-aware", lean=0.005, duration=0.4, lean_source="imu", lean_noise=1e-3, seed=3)
    b = ab.run("limit-aware", lean=0.005, duration=0.4, lean_source="imu", lean_noise=1e-3, seed=3)
    c = ab.run("limit-aware", lean=0.005, duration=0.4, lean_source="imu", lean_noise=1e-3, seed=4)
    np.testing.assert_array_equal(a.q, b.q)  # one seeded stream
    assert not np.array_equal(a.q, c.q) and not np.array_equal(a.q, plain.q)
    # the initial state is the plant's, whatever the sensor says
    assert a.q[0, 0] == plain.q[0, 0]


@pytest.mark.slow
def test_a_positive_lean_bias_is_held_at_a_positive_lean(ab):
    """Sign of the bias (docs/conventions.md: + lean to the robot's left): the controller drives
    the *measured* lean (true + bias) toward its rest, so it rests with the true lean and the
    waist on the side that holds it, not upright; the faster the robot's waist-per-lean ratio,
    the larger that lean (docs/limit-aware.md)."""
    r = ab.run("sliding-pd", lean=0.0, duration=6.0, lean_source="imu", lean_bias=2e-3,
               angle_tol=0.05, waist_tol=0.4)
    nominal = ab.run("sliding-pd", lean=0.0, duration=6.0, lean_source="imu", angle_tol=0.05, waist_tol=0.4)
    assert r.status == nominal.status == "balanced"
    # at rest: the bias moves the lean by many times itself, and the waist the other way
    assert r.q[-1, 0] - nominal.q[-1, 0] > 5 * 2e-3
    assert r.q[-1, 1] - nominal.q[-1, 1] < -0.05


@pytest.mark.parametrize("kw, word", [
    ({"lean_noise": -1e-3}, "lean_noise"),
    ({"lean_rate_noise": float("nan")}, "lean_rate_noise"),
    ({"lean_bias": float("inf")}, "lean_bias"),
    ({"lean_bias": 0.3}, "lean_bias"),  # the 3D robot's fall bound
    ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"),
    ({"delay": -1e-3}, "delay"),
    ({"delay": float("nan")}, "delay"),
    ({"delay": 0.064}, "delay=0.064 exceeds 63 control periods"),  # 64 ticks at 1 kHz
    ({"delay": "0.005"}, "delay"),
])
def test_bad_sensor_errors_are_refused_before_any_work(ab, kw, word, monkeypatch):
    import atlas_balance.atlas.sim as sim

    def no_work(*a, **k):
        raise AssertionError("the run started before its options were checked")

    monkeypatch.setattr(sim, "AtlasStepper", no_work)
    with pytest.raises(InputError, match=word):
        ab.run("limit-aware", lean=0.005, duration=0.1, **kw)




def test_a_delay_hands_the_controller_the_measurement_of_that_many_ticks_earlier(ab):
    """delay = 3 ms at 1 kHz: the controller's call k gets the state observed at tick k - 3 (the
    first one before that), q2 and the rates too; a bias is then added to the delayed lean."""
    plain, late, biased = Recorder(), Recorder(), Recorder()
    r0 = ab.run(plain, lean=0.005, duration=0.05)
    r = ab.run(late, lean=0.005, duration=0.05, delay=0.003)
    rb = ab.run(biased, lean=0.005, duration=0.05, delay=0.003, lean_bias=0.0025)
    x0, x = np.column_stack([r0.q, r0.qd]), np.column_stack([r.q, r.qd])
    np.testing.assert_array_equal(np.array(plain.seen), x0)  # no delay: what the talus says now
    seen = np.array(late.seen)
    assert len(seen) == len(r.t) > 40
    np.testing.assert_array_equal(seen[3:], x[:-3])
    np.testing.assert_array_equal(seen[:4], np.repeat(x[:1], 4, axis=0))
    np.testing.assert_array_equal(r.q, r0.q)  # a controller that commands nothing: the same motion
    sb = np.array(biased.seen)
    np.testing.assert_array_equal(sb[:, 0], seen[:, 0] + 0.0025)
    np.testing.assert_array_equal(sb[:, 1:], seen[:, 1:])
    assert r.extra["measurement"] == {"lean_source": "talus", "lean_noise": 0.0, "lean_rate_noise": 0.0,
                                      "lean_bias": 0.0, "delay": 0.003, "delay_ticks": 3, "seed": 0}
    s = r.summary()
    assert (s["final_q1"], s["final_q2"]) == (r.final_q1, r.final_q2) == (float(r.q[-1, 0]), float(r.q[-1, 1]))


def test_bad_cases_are_refused_before_any_run(ab):
    from atlas_balance.atlas.robustness import RobustnessCase, atlas_robustness

    with pytest.raises(InputError, match="mass_scale"):
        atlas_robustness(ab, "limit-aware", cases=[RobustnessCase("x", mass_scale=3.0)])
    with pytest.raises(InputError, match="no robustness case"):
        atlas_robustness(ab, "limit-aware", cases=[])
    with pytest.raises(InputError, match="iterations"):
        atlas_robustness(ab, "limit-aware", iterations=0)


@pytest.mark.slow
def test_robustness_bisects_each_side(ab):
    from atlas_balance.atlas.robustness import RobustnessCase, atlas_robustness

    said = []
    r = atlas_robustness(ab, "limit-aware", cases=[RobustnessCase("nominal")], hi=0.012, iterations=2,
                         duration=4.0, progress=said.append)
    row = r.row("nominal")
    # 6 and 9 mrad are both inside limit-aware's 3D range (about 13 mrad): the bisection keeps 9 mrad
    assert row["left"] == pytest.approx(0.009) and row["right"] == pytest.approx(0.009)
    assert r.resolution == pytest.approx(0.003)
    assert len(said) == 4 and "toward the right" in said[-1]
    assert r.to_json()["cases"][0]["name"] == "nominal"


class _Result:
    """What caught_range reads of an AtlasResult."""

    def __init__(self, lean, status):
        self.lean, self.status = lean, status
        self.t = np.linspace(0.0, 6.0, 61)
        self.q = np.full((61, 2), [0.001, -0.01])
        self.qd = np.zeros((61, 2))
        self.settle_time = 2.0 if status == "balanced" else float("nan")
        self.final_q1, self.final_q2 = 0.001, -0.01

    @property
    def upright(self):
        return self.status in ("balanced", "unsettled")

    @property
    def settled(self):
        return self.status == "balanced"


class _FakeAtlas:
    """Catches |lean| <= 0.013 (at rest below 0.008), falls beyond; records each run's options."""

    def __init__(self):
        self.calls = []

    def run(self, controller, lean, **kw):
        self.calls.append({"lean": lean, **kw})
        status = "fell" if abs(lean) > 0.013 else ("balanced" if abs(lean) < 0.008 else "unsettled")
        return _Result(lean, status)


def test_caught_range_bisects_then_asks_whether_the_caught_runs_rest():
    from atlas_balance.atlas.robustness import RobustnessCase, caught_range

    fake = _FakeAtlas()
    case = RobustnessCase("noisy", lean_noise=1e-3, lean_bias=1e-3, delay=0.003)
    r = caught_range(fake, "limit-aware", case, "right", hi=0.024, iterations=3, seeds=2, estimator="kf",
                     probe=0.005)
    # 12 caught, 18 and 15 not: each caught lean with both seeds, a fall stops at its first seed
    assert [s["lean"] for s in r["bisection"]] == pytest.approx([-0.012, -0.018, -0.015])
    assert [len(s["statuses"]) for s in r["bisection"]] == [2, 1, 1]
    assert r["caught"] == pytest.approx(0.012) and r["resolution"] == pytest.approx(0.003)
    # the caught lean's runs are the bisection's; then 0.9 and 0.5 x, each seed; 0.5 x rests
    assert [(x["fraction"], x["seed"]) for x in r["runs"]] == [(1.0, 0), (1.0, 1), (0.9, 0), (0.9, 1), (0.5, 0),
                                                               (0.5, 1)]
    assert r["caught_runs"] == 6 and r["resting_runs"] == 2 and r["rests"] == pytest.approx(1 / 3)
    assert [p["lean"] for p in r["probe"]] == [-0.005, -0.005] and r["probe"][0]["fraction"] is None
    assert r["runs"][0]["tail_max"] == {"q1": 0.001, "q2": 0.01, "q1_dot": 0.0, "q2_dot": 0.0}
    assert len(fake.calls) == 4 + 4 + 2
    for c in fake.calls:  # the case's sensor errors, its delay and the estimator reach every run
        assert (c["lean_source"], c["lean_noise"], c["lean_bias"], c["delay"], c["estimator"]) == \
            ("imu", 1e-3, 1e-3, 0.003, "kf")
    assert {c["seed"] for c in fake.calls} == {0, 1}


def test_caught_range_of_a_noise_free_case_runs_one_seed_and_reports_nothing_caught():
    from atlas_balance.atlas.robustness import RobustnessCase, caught_range

    fake = _FakeAtlas()
    r = caught_range(fake, "limit-aware", RobustnessCase("far"), "left", hi=0.12, iterations=2, seeds=5)
    assert r["caught"] == 0.0 and r["runs"] == [] and r["rests"] is None and "probe" not in r
    assert [c["seed"] for c in fake.calls] == [0, 0]
    with pytest.raises(InputError, match="side"):
        caught_range(fake, "limit-aware", RobustnessCase("x"), "up")
    with pytest.raises(InputError, match="estimator"):
        caught_range(fake, "limit-aware", RobustnessCase("x"), "left", estimator="ekf")
    assert len(fake.calls) == 2


def test_atlas_robustness_passes_the_estimator_and_the_delay(ab, monkeypatch):
    from atlas_balance.atlas.robustness import RobustnessCase, atlas_robustness

    fake = _FakeAtlas()
    monkeypatch.setattr(ab, "run", fake.run)
    r = atlas_robustness(ab, "limit-aware", cases=[RobustnessCase("late", "late", delay=0.005)], hi=0.024,
                         iterations=2, estimator="kf")
    assert r.row("late")["left"] == pytest.approx(0.012) and r.row("late")["delay"] == 0.005
    assert r.settings["estimator"] == "kf"
    assert {(c["delay"], c["estimator"]) for c in fake.calls} == {(0.005, "kf")}
    default = atlas_robustness(ab, "limit-aware", cases=[RobustnessCase("n")], iterations=1)
    assert default.settings["estimator"] == "none" and fake.calls[-1]["delay"] == 0.0
    with pytest.raises(InputError, match="estimator"):
        atlas_robustness(ab, "limit-aware", estimator="ekf")
