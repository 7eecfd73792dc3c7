"""The waist limits under one name (model.limits, docs/conventions.md "Waist limits"): the one
rule over all inputs, in every type that carries the limits (WaistLimits, SimulationOptions,
analysis.limit.Limits, limit-aware's planning gains) and on every command line that takes them;
the round trips between the spellings; the one derivation from a robot's URDF terms and its
three users; and the batch call taking the single call's option keywords."""

from __future__ import annotations

import json
import math
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atlas_balance import (
    AcrobotParams, SimulationOptions, WaistLimitError, WaistLimits, make_controller, simulate, simulate_batch,
)
from atlas_balance.analysis.limit import LimitError, Limits
from atlas_balance.controllers import ControllerSpec, GainError, LimitAware, LimitAwareGains, get, register
from atlas_balance.errors import InputError
from atlas_balance.model.limits import (
    JOINT_MARGIN, OPTION_NAMES, WAIST_FIELDS, joint_limits, planning_limits, waist_limit,
)
from atlas_balance.model.params import RobotTerms
from atlas_balance.simulation import SimulationError
from cli_helpers import run_main

SEED = AcrobotParams.seed_example()

#: every value the rule accepts: a number > 0, inf for no limit
GOOD = st.floats(min_value=0.0, exclude_min=True, allow_nan=False) | st.integers(1, 10**6) | st.just(math.inf)
#: every value it refuses: zero, negative, NaN, -inf, and what is not a number
BAD = (st.floats(max_value=0.0) | st.just(math.nan) | st.just(-math.inf) | st.integers(-10**6, 0)
       | st.booleans() | st.none() | st.text(max_size=5))
FIELD = st.sampled_from(WAIST_FIELDS)


# ------------------------------------------------------------------ the one rule


@given(FIELD, GOOD)
@settings(max_examples=150, deadline=None)
def test_every_positive_number_or_inf_is_a_waist_limit_in_every_type(name, value):
    assert waist_limit(name, value) == float(value)
    w = WaistLimits(**{name: value})
    assert getattr(w, name) == float(value) and isinstance(getattr(w, name), float)
    assert getattr(Limits(**{name: value}), name) == float(value)
    opts = SimulationOptions(**{OPTION_NAMES[name]: value})
    assert getattr(opts.limits, name) == float(value)


@given(FIELD, BAD)
@settings(max_examples=200, deadline=None)
def test_everything_else_is_refused_naming_the_field_and_the_value(name, value):
    """Zero too: a waist without torque (or without range) is the controller ``none``."""
    text = f"{name}={value!r}"
    for make, error in ((lambda: WaistLimits(**{name: value}), WaistLimitError),
                        (lambda: Limits(**{name: value}), LimitError)):
        with pytest.raises(error) as e:
            make()
        assert text in str(e.value) and isinstance(e.value, WaistLimitError)
    option = OPTION_NAMES[name]
    with pytest.raises(SimulationError) as e:
        SimulationOptions(**{option: value})
    assert f"{option}={value!r}" in str(e.value) and isinstance(e.value, WaistLimitError)
    gain = get("limit-aware").limit_gains[name]
    with pytest.raises(GainError, match=gain):
        LimitAwareGains(**{gain: value})


def test_zero_is_refused_in_each_family_with_an_input_error():
    for make in (lambda: WaistLimits(tau_max=0), lambda: Limits(q2_max=0.0), lambda: SimulationOptions(q2d_limit=0),
                 lambda: simulate(SEED, make_controller("none", SEED), (0.01, 0, 0, 0), 0.1, tau_max=0.0),
                 lambda: make_controller("limit-aware", SEED, limits={"q2_max": 0.0})):
        with pytest.raises(InputError, match="must be a number > 0"):
            make()


def test_the_ankle_limit_is_not_a_waist_limit():
    """ankle_tau_max = 0 is the note's passive ankle, its default."""
    assert SimulationOptions(ankle_tau_max=0.0).ankle_tau_max == 0.0


# ------------------------------------------------------------------ round trips


LIMITS = st.builds(WaistLimits, GOOD, GOOD, GOOD)


@given(LIMITS)
@settings(max_examples=60, deadline=None)
def test_every_spelling_gives_back_the_same_limits(w):
    assert SimulationOptions().with_limits(w).limits == w
    assert SimulationOptions(**w.options()).limits == w
    assert WaistLimits.from_options(SimulationOptions(**w.options()).to_dict()) == w
    assert WaistLimits.of(w) is w
    assert WaistLimits.of(w.to_dict()) == w
    assert WaistLimits.of(SimpleNamespace(**w.to_dict())) == w
    assert WaistLimits.of(SimulationOptions(**w.options())) == w
    lim = Limits(**w.to_dict(), q1_max=0.3)
    assert isinstance(lim, WaistLimits) and WaistLimits.of(lim) == w and type(WaistLimits.of(lim)) is WaistLimits
    assert Limits(*(getattr(w, k) for k in WAIST_FIELDS), 0.3) == lim  # the positional order is kept
    gains = make_controller("limit-aware", SEED, limits=w).gains
    assert {k: getattr(gains, g) for k, g in get("limit-aware").limit_gains.items()} == w.to_dict()
    with warnings.catch_warnings(record=True) as caught:  # SimulationOptions' keywords in a mapping
        warnings.simplefilter("always")
        assert WaistLimits.of(w.options()) == w
    assert sorted(str(c.message).split("spelt ")[1].split()[0] for c in caught) == ["q2_max", "q2d_max"]


def test_absent_or_null_limits_are_none():
    assert WaistLimits.of({}) == WaistLimits() == WaistLimits.of({"tau_max": None})
    assert WaistLimits.of(SimpleNamespace(q2_max=0.6)) == WaistLimits(q2_max=0.6)
    assert WaistLimits.from_options({"tau_max": None, "q2_limit": 0.6}) == WaistLimits(q2_max=0.6)


def test_what_is_not_limits_is_refused_naming_it():
    with pytest.raises(WaistLimitError, match="'q2max'"):
        WaistLimits.of({"q2max": 0.6})  # a misspelt key is not silently no limit
    with pytest.raises(WaistLimitError, match="0.6"):
        make_controller("limit-aware", SEED, limits=0.6)


def test_dict_style_reads_still_work_with_a_warning_naming_the_attribute():
    w = WaistLimits(q2_max=0.5)
    with pytest.warns(DeprecationWarning, match=r"limits\.q2_max"):
        assert w["q2_max"] == 0.5
    with pytest.warns(DeprecationWarning, match=r"limits\.tau_max"):
        assert w.get("tau_max") == math.inf
    with pytest.warns(DeprecationWarning), pytest.raises(KeyError):
        w["q2_limit"]


def test_the_old_spelling_warns_at_the_users_line():
    """The warning is attributed to the caller outside the package, so Python shows it there."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        make_controller("limit-aware", SEED, limits={"q2_limit": 0.6})
    assert [w.filename for w in caught if w.category is DeprecationWarning] == [__file__]


def test_limit_gains_must_map_waist_limits_to_gains():
    for bad in ({"q2_limit": "q2_bound"}, {"q2_max": "no_such_gain"}):
        with pytest.raises(ValueError, match="limit_gains"):
            register(ControllerSpec("bad-limits", LimitAware, LimitAwareGains, "", limit_gains=bad))


# ------------------------------------------------------------------ from the URDF terms

#: Atlas v5's back_bkx (docs/atlas.md): range +-0.5236 rad, effort 300 N m, velocity 12 rad/s,
#: and the static waist gravity feed-forward 34.3 N m
V5 = RobotTerms(posture={"back_bkx": 0.0}, waist_gravity_ff=34.3, waist_lower=-0.5236, waist_upper=0.5236,
                waist_effort=300.0, waist_velocity=12.0)


def test_the_derivation_from_atlas_v5_terms_by_hand():
    assert joint_limits(V5) == WaistLimits(300.0, 0.5236, 12.0)
    assert JOINT_MARGIN == 1e-3
    p = planning_limits(V5)
    assert p.tau_max == pytest.approx(300.0 - 34.3, abs=1e-12)  # the loop adds the 34.3 N m before the clip
    assert p.q2_max == pytest.approx(0.5236 - 0.001, abs=1e-15)  # the status rule's joint_limit 1 mrad early
    assert p.q2d_max == 12.0


def test_the_derivation_reads_the_posture_and_either_sign_of_the_load():
    bent = RobotTerms(posture={"back_bkx": 0.1}, waist_gravity_ff=-37.4, waist_lower=-0.5236, waist_upper=0.5236,
                      waist_effort=300.0, waist_velocity=12.0)
    assert joint_limits(bent).q2_max == pytest.approx(0.4236, abs=1e-15)  # the nearer stop
    assert planning_limits(bent).tau_max == pytest.approx(262.6, abs=1e-12)  # |-37.4|
    assert planning_limits(RobotTerms()) == joint_limits(RobotTerms()) == WaistLimits()  # no URDF: no limits


def test_terms_that_leave_no_limit_are_refused_saying_why():
    from dataclasses import replace

    with pytest.raises(WaistLimitError, match="feed-forward"):
        planning_limits(replace(V5, waist_effort=30.0))
    with pytest.raises(WaistLimitError, match="not inside its range"):
        joint_limits(replace(V5, posture={"back_bkx": 0.6}))


def _params_file(tmp_path, terms: RobotTerms):
    ident = {"stance": terms.stance, "posture": terms.posture, "waist_gravity_ff": terms.waist_gravity_ff,
             "waist_limits": {"lower": terms.waist_lower, "upper": terms.waist_upper,
                              "effort": terms.waist_effort, "velocity": terms.waist_velocity}}
    path = tmp_path / "v5.json"
    path.write_text(json.dumps({"acrobot": SEED.to_dict(), "identification": ident}))
    return path


def test_the_ros_controller_plans_with_the_planning_limits(tmp_path):
    """The ROS controller, like the 3D loop (AtlasBalance.limits, tests/test_atlas_sim.py), plans
    with what it can count on, the status margin included: the same gains in-process and over ROS."""
    from atlas_balance.cli import build_parser, ros_cmd

    args = build_parser().parse_args(["ros", "controller", "--params", str(_params_file(tmp_path, V5)),
                                      "--controller", "limit-aware"])
    ctrl = ros_cmd.controller_setup(args)[0]
    assert make_controller("limit-aware", SEED, limits=planning_limits(V5)).gains == ctrl.gains
    assert ctrl.gains.q2_bound == pytest.approx(0.5226, abs=1e-15)


def test_the_ros_acrobot_plant_has_the_actuators_own_torque_and_range():
    """A plant's actuator limit is the actuator's (no feed-forward, no margin); like the 3D joint,
    it has no rate stop (the URDF velocity limits the command)."""
    from atlas_balance.ros.plants import acrobot_options

    lim = acrobot_options(SEED, V5).limits
    assert lim == WaistLimits(tau_max=300.0, q2_max=0.5236)
    assert acrobot_options(SEED, RobotTerms()).limits == WaistLimits()


# ------------------------------------------------------------------ command lines

#: every command taking the waist limit flags (args that make the rest of its line valid)
COMMANDS = {
    "simulate": [], "tune": ["--budget", "1"], "roa": [], "robustness": ["--samples", "0"], "limit": [], "compare": [],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("flag", ["--tau-max", "--q2-limit", "--q2d-limit"])
@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_every_limit_flag_refuses_what_the_rule_refuses(command, flag, value):
    r = run_main(command, *COMMANDS[command], flag, value)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{flag}: '{value}' must be a number > 0" in lines[0], r.stderr


def test_the_flags_read_into_the_limits():
    from atlas_balance.cli import build_parser
    from atlas_balance.cli.common import waist_limits_from_args

    args = build_parser().parse_args(["simulate", "--tau-max", "80", "--q2-limit", "inf", "--q2d-limit", "12"])
    assert waist_limits_from_args(args) == WaistLimits(80.0, math.inf, 12.0)


def test_simulate_runs_under_the_flags_limits():
    r = run_main("simulate", "--tau-max", "3", "--q2-limit", "0.6", "--duration", "0.5", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert (s["options"]["tau_max"], s["options"]["q2_limit"], s["options"]["q2d_limit"]) == (3.0, 0.6, None)
    assert s["max_abs_tau2"] <= 3.0


# ------------------------------------------------------------------ same call, same options


def test_simulate_batch_takes_simulates_option_keywords():
    ctrl = make_controller("sliding-pd", SEED)
    kw = dict(tau_max=80.0, q2_limit=0.3, angle_noise=1e-4, seed=5)
    x0 = [0.08, 0.0, 0.0, 0.0]
    one = simulate(SEED, ctrl, x0, 2.0, **kw)
    batch = simulate_batch(SEED, ctrl, [x0], 2.0, **kw)
    assert batch.status[0] == one.status
    assert np.array_equal(batch.final_state[0], one.final_state)
    assert batch.max_abs_tau2[0] == one.max_abs_tau2 and batch.max_abs_q2[0] == one.max_abs_q2
    assert batch.options == one.options
    # overrides on top of given options, as simulate takes them
    base = SimulationOptions(tau_max=10.0, seed=5)
    again = simulate_batch(SEED, ctrl, [x0], 2.0, base, tau_max=80.0, q2_limit=0.3, angle_noise=1e-4)
    assert np.array_equal(again.final_state, batch.final_state)
    with pytest.raises(SimulationError, match="tau_max"):
        simulate_batch(SEED, ctrl, [x0], 2.0, tau_max=0.0)
