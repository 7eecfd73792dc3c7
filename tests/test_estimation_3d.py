"""The estimator on the whole Atlas in MuJoCo (slow: 6 s runs): a lean bias that loses the robot
read raw comes to rest near the balanced pose behind the filter, which learned it; the estimate
is recorded; a controller object behind the filter gets the estimate."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def atlas(atlas_urdf, mujoco):
    from atlas_balance.atlas.sim import AtlasBalance

    return AtlasBalance(atlas_urdf)


def test_a_lean_bias_is_learned_and_the_robot_rests_near_its_pose(atlas):
    raw = atlas.run("limit-aware", lean=0.005, lean_bias=0.002, duration=6.0, lean_source="imu")
    est = atlas.run("limit-aware", lean=0.005, lean_bias=0.002, duration=6.0, lean_source="imu", estimator="kf")
    assert not raw.upright  # today: the waist's stop
    assert est.status == "balanced"
    assert abs(est.final_q1) <= 2e-3 and abs(est.final_q2) <= 0.02
    assert est.estimate["offset_hat"][-1] == pytest.approx(2e-3, abs=1e-3)
    assert len(est.estimate["q1_hat"]) == len(est.t)
    s = est.summary()
    assert s["estimator"] == "kf" and s["final_estimate"]["offset_hat"] > 0


def test_the_controller_model_is_left_as_it_was(atlas):
    from atlas_balance.controllers import make_controller

    c = make_controller("limit-aware", atlas.params, limits=atlas.limits)
    before = c.model_vector.copy()
    atlas.run(c, lean=0.004, duration=0.5, lean_source="imu", estimator="kf", lean_noise=1e-3, seed=1)
    np.testing.assert_array_equal(c.model_vector, before)
