"""compare under the optimiser's rules (issue 10): the same bounds for the controllers as for
the physical limit (the caps where a limit is free), and leans bisected to a stated resolution."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from atlas_balance import AcrobotParams, make_controller
from atlas_balance.analysis.compare import (
    LEAN_RESOLUTION, compare_controllers, format_table, max_recoverable_lean, same_rules_options,
)
from atlas_balance.analysis.limit import Limits, LimitSettings, command_torque_bound, effective_bounds
from atlas_balance.controllers.base import Command
from atlas_balance.simulation import SimulationOptions, simulate

SEED = AcrobotParams.seed_example()
FREE = Limits()
FREE_BOUNDS = effective_bounds(FREE, LimitSettings(), SEED)
CAP = command_torque_bound(SEED)  # 1962 N m: the command guard's bound, below the 2000 N m setting
FAKE_FREE = SimpleNamespace(max_lean_positive=0.308, max_lean_negative=-0.308, limits=FREE, bounds=FREE_BOUNDS,
                            horizon=3.0)


class Shove:
    """A stiff servo step toward q2 = -1 rad for 20 ms (up to 10^4 N m asked), then nothing:
    more than the optimiser's cap."""

    name = "shove"

    def __init__(self, params=None):
        pass

    def reset(self, t0, q, qd, dt):
        self.t0 = t0

    def __call__(self, t, q, qd):
        return Command(0.0, -1.0, 0.0, 1e4 if t - self.t0 < 0.02 else 0.0, 0.0)


def test_free_limits_get_the_optimisers_caps():
    assert CAP == pytest.approx(100 * 9.81 * 2, rel=1e-12)  # 100 (|d| + |e|) for 1 kg links of 1 m
    assert effective_bounds(FREE, LimitSettings())["tau_max"] == 2000.0  # without a model: the setting alone
    assert FREE_BOUNDS["tau_max"] == CAP and FREE_BOUNDS["q2d_max"] == 100.0 and FREE_BOUNDS["q2_max"] == 3.0
    o = same_rules_options(FREE, FREE_BOUNDS)
    assert (o.tau_max, o.q2_limit, o.q2d_limit, o.fall_bound) == (CAP, 3.0, 100.0, math.pi / 2)
    # a given limit stays itself; the others are capped
    b = effective_bounds(Limits(q2_max=0.6, tau_max=300.0), LimitSettings(), SEED)
    o = same_rules_options(Limits(q2_max=0.6, tau_max=300.0), b, SimulationOptions(control_rate=500.0))
    assert (o.tau_max, o.q2_limit, o.q2d_limit, o.control_rate) == (300.0, 0.6, 100.0, 500.0)


def test_the_cap_binds_in_the_simulation(seed_params):
    """Behaviour, not bookkeeping: a controller asking for more than the cap gets the cap, and a
    waist driven past the rate cap ends the run as joint_limit, as the NLP forbids it."""
    o = same_rules_options(FREE, FREE_BOUNDS)
    r = simulate(seed_params, Shove(), [0.0, 0.0, 0.0, 0.0], 0.05, o)
    assert r.max_abs_tau2 == pytest.approx(CAP, rel=1e-12)
    assert r.status == "joint_limit"  # the capped torque for 20 ms spins the waist past 100 rad/s
    uncapped = simulate(seed_params, Shove(), [0.0, 0.0, 0.0, 0.0], 0.05, SimulationOptions())
    assert uncapped.max_abs_tau2 > 2 * CAP


def test_compare_rows_use_the_caps(seed_params):
    spec = {"axes": ("q1", "q1d"), "q1": (-0.1, 0.1), "q1d": (-0.5, 0.5), "n": 5}
    res = compare_controllers(seed_params, FREE, ["sliding-torque", Shove()], slice_spec=spec, duration=3.0,
                              physical_area="capture", physical=FAKE_FREE)
    assert res.simulation_bounds == {"tau_max": CAP, "q2_limit": 3.0, "q2d_limit": 100.0,
                                     "fall_bound": math.pi / 2}
    rows = {r.controller: r for r in res.rows}
    assert rows["shove"].reference_max_abs_tau2 == pytest.approx(CAP, rel=1e-12)
    assert rows["sliding-torque"].reference_max_abs_tau2 <= CAP
    out = res.to_json()
    assert out["simulation_bounds"]["tau_max"] == CAP and out["lean_resolution"] == LEAN_RESOLUTION
    table = format_table(res)
    assert "bisection to 0.1 mrad" in table and "|tau2| <= 1962 N m" in table and "|q2_dot| <= 100 rad/s" in table


@pytest.mark.parametrize("resolution", [2e-4, 5e-5])
def test_bisection_meets_its_resolution(seed_params, resolution):
    """The reported lean balances, the lean one bracket above it does not, and the bracket is
    at most the resolution asked for (issue 10: 0.2 mrad or finer)."""
    ctrl = make_controller("sliding-torque", seed_params)
    opts = same_rules_options(Limits(q2_max=0.6), effective_bounds(Limits(q2_max=0.6), LimitSettings(), SEED))
    lean, gaps, bracket = max_recoverable_lean(seed_params, ctrl, 1.0, opts, duration=8.0, resolution=resolution,
                                               details=True)
    assert 0 < bracket <= resolution and not gaps
    assert simulate(seed_params, ctrl, [lean, 0, 0, 0], 8.0, opts).status == "balanced"
    assert simulate(seed_params, ctrl, [lean + bracket, 0, 0, 0], 8.0, opts).status != "balanced"
