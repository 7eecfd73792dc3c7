"""The controller node's parameters as plain code (atlas_balance.ros.parameters, no rclpy): every
setting is a parameter held to its flag's rule in the flag's words, a parameter round trip
gives back the settings, the gain parameters are the running controller's gains, and the ROS
arguments are split from the command's own as rclpy's syntax says."""

from __future__ import annotations

import array
import subprocess
import sys
from dataclasses import fields

import pytest
from hypothesis import given, settings, strategies as st

import atlas_balance as ab
from atlas_balance.cli.common import split_ros_args
from atlas_balance.controllers import get, names
from atlas_balance.ros import parameters as P
from atlas_balance.ros.logic import ControllerConfig


def test_every_setting_is_a_parameter_and_every_parameter_a_setting():
    assert {f.name for f in fields(ControllerConfig)} == set(P.BY_NAME) | {P.USE_SIM_TIME}
    assert P.LIVE == {"timeout", "max_age", "pair_tolerance", "hold_damping", "feed_forward"}
    for s in P.SETTINGS:  # a read-only one says how to change it
        assert ("restart the node with -p " + s.name) in P.description(s) or s.live


def test_the_default_topics_are_relative_so_a_namespace_applies():
    c = ControllerConfig()
    assert (c.joint_states_topic, c.imu_topic, c.command_topic) == (
        "joint_states", "imu/data", "back_bkx_controller/commands")


configs = st.builds(
    ControllerConfig,
    lean_source=st.sampled_from(["imu", "ankle"]),
    rate=st.one_of(st.none(), st.floats(1.0, 10000.0)),
    timeout=st.floats(1e-3, 10.0),
    max_age=st.one_of(st.none(), st.floats(1e-3, 5.0)),
    pair_tolerance=st.floats(0.0, 1.0),
    hold_damping=st.floats(0.0, 1e9),
    use_sim_time=st.booleans(), inactive=st.booleans(), feed_forward=st.booleans(),
    duration=st.one_of(st.none(), st.floats(0.1, 100.0)),
)


@settings(max_examples=200, deadline=None)
@given(configs)
def test_a_parameter_round_trip_gives_back_the_settings(cfg):
    values = {**P.initial_values(cfg), P.USE_SIM_TIME: cfg.use_sim_time}
    assert P.config_with(ControllerConfig(), values) == cfg
    for s in P.SETTINGS:  # the values have the ROS types rclpy declares them with
        assert type(values[s.name]) is (float if s.rule is not None else type(getattr(cfg, s.name)))


@pytest.mark.parametrize("name, value, words", [
    ("timeout", 0.0, "timeout=0.0 must be a finite number > 0"),
    ("timeout", 20.0, "timeout=20.0 must be"),
    ("timeout", float("nan"), "timeout=nan must be a finite number > 0"),
    ("rate", -5.0, "rate=-5.0 must be a finite number > 0 (0: not given)"),
    ("pair_tolerance", 2.0, "pair_tolerance=2.0"),
    ("hold_damping", -1.0, "hold_damping=-1.0"),
    ("lean_source", "foot", "lean_source='foot' must be one of imu, ankle"),
    ("imu_topic", "imu data", "imu_topic='imu data' is not a ROS topic name"),
    ("feed_forward", 1.0, "feed_forward=1.0 must be true or false"),
    ("use_sim_time", "yes", "use_sim_time='yes' must be true or false"),
    ("nope", 1.0, "'nope' is not a setting"),
])
def test_a_bad_value_is_refused_naming_it(name, value, words):
    with pytest.raises(P.ParameterRefused) as e:
        P.config_with(ControllerConfig(), {name: value})
    assert str(e.value).startswith(words)


def test_a_rule_in_the_words_of_its_flag():
    """The parameter's refusal and the flag's are one rule (the flag's words after its name)."""
    from atlas_balance.cli.common import positive_at_most
    import argparse

    with pytest.raises(argparse.ArgumentTypeError) as flag:
        positive_at_most(10, "s")("0")
    with pytest.raises(P.ParameterRefused) as param:
        P.config_with(ControllerConfig(), {"timeout": 0.0})
    assert str(flag.value).split(" ", 1)[1] == str(param.value).split(" ", 1)[1]


def test_an_optional_number_is_zero_for_not_given_and_rate_excludes_period():
    cfg = P.config_with(ControllerConfig(max_age=0.5, duration=3.0), {"max_age": 0.0, "duration": 0.0})
    assert cfg.max_age is None and cfg.duration is None
    assert P.initial_values(ControllerConfig())["period"] == 0.0
    with pytest.raises(P.ParameterRefused, match="give one of them"):
        P.config_with(ControllerConfig(), {"rate": 100.0, "period": 0.01})


@pytest.mark.parametrize("name", names())
def test_the_gain_parameters_are_the_running_controllers_gains(name):
    """What gain_values reports, given back to spec.make in full, builds the same gains as the
    node's controller was built with (defaults, planning limits, the flags)."""
    p = ab.AcrobotParams.seed_example()
    spec = get(name)
    limits = ab.WaistLimits(tau_max=200.0, q2_max=0.4, q2d_max=8.0)
    flags = {"kp": 1500.0} if any(f.name == "kp" for f in spec.gain_fields()) else {}
    values = P.gain_values(spec, p, limits, flags)
    built = spec.make(p, limits=limits, **flags)
    assert set(values) == {f.name for f in spec.gain_fields()}
    again = spec.make(p, limits=limits, **{k: P.as_gain(v) for k, v in values.items()})
    if spec.gains is not None:
        assert again.gains == built.gains
    for v in values.values():  # ROS parameter types: double, bool, double array
        assert type(v) in (float, bool, list) and (type(v) is not list or all(type(x) is float for x in v))
    if flags:
        assert values["kp"] == 1500.0


def test_a_double_array_parameter_is_a_tuple_gain():
    assert P.as_gain(array.array("d", [1.0, 2.0])) == (1.0, 2.0)
    assert P.as_gain([1.0, 2.0]) == (1.0, 2.0)
    assert P.as_gain(2.5) == 2.5 and P.as_gain(True) is True


@pytest.mark.parametrize("argv, own, ros", [
    (["ros", "controller", "--params", "x"], ["ros", "controller", "--params", "x"], None),
    (["ros", "controller", "--ros-args", "-p", "a:=1.0"], ["ros", "controller"], ["-p", "a:=1.0"]),
    (["ros", "controller", "--ros-args", "-r", "__ns:=/r1", "--", "--params", "x"],
     ["ros", "controller", "--params", "x"], ["-r", "__ns:=/r1"]),
    (["a", "--ros-args", "-p", "x:=1", "--", "b", "--ros-args", "-p", "y:=2"], ["a", "b"],
     ["-p", "x:=1", "-p", "y:=2"]),
    (["a", "--ros-args"], ["a"], []),
])
def test_ros_arguments_are_split_from_the_commands_own(argv, own, ros):
    assert split_ros_args(argv) == (own, ros)


def test_ros_arguments_to_a_command_that_is_no_node_exit_2():
    r = subprocess.run([sys.executable, "-m", "atlas_balance", "simulate", "--ros-args", "-p", "x:=1.0"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "atlas-balance: error: --ros-args are a ROS node's: `atlas-balance ros controller` and "
        "`atlas-balance ros sim` take them"]


@pytest.mark.parametrize("ros, words", [
    (["-p"], "--ros-args -p needs a value NAME:=VALUE"),
    (["-p", "timeout"], "--ros-args -p 'timeout' must be NAME:=VALUE"),
    (["-r", ":=/x"], "--ros-args -r ':=/x' must be NAME:=VALUE"),
    (["--params-file", "nope.yaml"], "--ros-args --params-file 'nope.yaml': no such file"),
    (["--params-file", "--log-level"], "--ros-args --params-file needs a value"),
])
def test_malformed_ros_arguments_are_named_before_rclpy(ros, words):
    from atlas_balance.cli.common import UsageError

    with pytest.raises(UsageError) as e:
        split_ros_args(["ros", "controller", "--ros-args", *ros])
    assert str(e.value) == words


def test_well_formed_ros_arguments_pass(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("atlas_balance_controller:\n  ros__parameters:\n    timeout: 0.05\n")
    ros = ["-p", "timeout:=0.05", "-r", "__ns:=/robot1", "--params-file", str(f), "--log-level", "warn", "--x"]
    assert split_ros_args(["--ros-args", *ros]) == ([], ros)


def _yaml_blocks(path):
    import re

    return re.findall(r"```yaml\n(.*?)```", path.read_text(), flags=re.S)


def test_the_docs_yaml_are_ros_parameter_files_of_real_parameters():
    """Each YAML of docs/ros2.md is a ROS parameter file (node -> ros__parameters -> values); the
    controller's names only parameters the node declares (a setting, a gain of its controller,
    or use_sim_time)."""
    yaml = pytest.importorskip("yaml")
    from pathlib import Path

    blocks = _yaml_blocks(Path(__file__).resolve().parent.parent / "docs" / "ros2.md")
    assert len(blocks) >= 4
    gains = {f.name for n in names() for f in get(n).gain_fields()}
    for text in blocks:
        doc = yaml.safe_load(text)
        assert doc and all(isinstance(v, dict) and set(v) == {"ros__parameters"} for v in doc.values()), text
        if "atlas_balance_controller" in doc:
            declared = set(P.BY_NAME) | gains | {P.USE_SIM_TIME}
            assert set(doc["atlas_balance_controller"]["ros__parameters"]) <= declared
