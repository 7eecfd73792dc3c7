"""The command line's numbers: each flag's argparse type (cli.common) holds the value to the
library's own rule (atlas_balance.rules), so a value is refused in the same words on every
command and in the library; a refused value is one line naming the flag and its text, exit 2,
before any of the command runs; the flags keep their defaults."""

from __future__ import annotations

import argparse
import importlib
import math

import numpy as np
import pytest
from cli_helpers import error_line, run_main
from hypothesis import given, settings
from hypothesis import strategies as st

from atlas_balance import rules
from atlas_balance.cli import build_parser
from atlas_balance.cli import common as C

URDF = "no-such-robot.urdf"  # never read: every value below is refused as it is parsed

#: command module -> its function(s) that do the command's work
RUNS = {
    "simulate_cmd": ("run",), "roa_cmd": ("run",), "compare_cmd": ("run",), "limit_cmd": ("run",),
    "tune_cmd": ("run",), "robustness_cmd": ("run",), "identify_cmd": ("run",), "atlas_cmd": ("run",),
    "ros_cmd": ("run_controller_cmd", "run_sim_cmd", "run_demo_cmd"),
}


class CommandRan(AssertionError):
    pass


@pytest.fixture
def nothing_runs(monkeypatch):
    """Any command's own code running fails the test: the value was refused as it was parsed."""
    def ran(*a, **k):
        raise CommandRan("the command started before its bad number was refused")

    for mod, funcs in RUNS.items():
        m = importlib.import_module(f"atlas_balance.cli.{mod}")
        for f in funcs:
            monkeypatch.setattr(m, f, ran)


def refused(argv, *words) -> str:
    return error_line(run_main(*argv), *words)


# ----------------------------------------------------------------------------- one rule, two doors

REAL_TYPES = [
    (C.finite_float, rules.FINITE), (C.positive_float, rules.POSITIVE), (C.nonnegative_float, rules.NON_NEGATIVE),
    (C.fraction, rules.FRACTION), (C.duration_arg, rules.DURATION), (C.control_rate_arg, rules.CONTROL_RATE),
    (C.lean_arg, rules.LEAN), (C.lean_span_arg, rules.LEAN_SPAN), (C.fall_bound_arg, rules.FALL_BOUND),
]
WHOLE_TYPES = [(C.seed_arg, rules.SEED), (C.workers_arg, rules.WORKERS), (C.positive_int, rules.whole_in(1))]


def _outcome(call):
    try:
        return "ok", call()
    except (argparse.ArgumentTypeError, rules.RuleError) as exc:
        return "refused", getattr(exc, "why", str(exc))


@settings(max_examples=300, deadline=None)
@given(x=st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([0.0, -0.0, math.pi / 2, 1e-300]))
def test_a_number_flag_refuses_exactly_what_the_library_refuses(x):
    """For every float, the flag's type and the library's rule agree: both accept it (as the
    same number) or both refuse it, the flag's message being the text and the rule's words."""
    text = repr(x)
    for arg, rule in REAL_TYPES:
        lib, cli = _outcome(lambda: rule(x, "x")), _outcome(lambda: arg(text))
        assert lib[0] == cli[0], (arg.__name__, text, lib, cli)
        if lib[0] == "ok":
            assert cli[1] == lib[1] == x
        else:
            assert cli[1] == f"{text!r} {lib[1]}"


@settings(max_examples=300, deadline=None)
@given(n=st.integers(-2**70, 2**70) | st.sampled_from([0, 1, 8, 2**62, 2**62 + 1]))
def test_a_whole_number_flag_refuses_exactly_what_the_library_refuses(n):
    for arg, rule in WHOLE_TYPES:
        lib, cli = _outcome(lambda: rule(n, "n")), _outcome(lambda: arg(str(n)))
        assert lib[0] == cli[0], (str(n), lib, cli)
        if lib[0] == "refused":
            assert cli[1] == f"{str(n)!r} {lib[1]}"


@pytest.mark.parametrize("text", ["1.5", "1e3", "two", "", "nan"])
def test_a_whole_number_is_written_as_one(text):
    with pytest.raises(argparse.ArgumentTypeError, match="is not a whole number"):
        C.seed_arg(text)


def test_the_library_refuses_in_the_same_words(seed_params):
    """The rules the flags call are the ones the library functions start with."""
    import atlas_balance as ab
    from atlas_balance.analysis.compare import CompareError, compare_controllers
    from atlas_balance.analysis.tune import TuneError, tune
    from atlas_balance.simulation import SimulationError, SimulationOptions

    ctrl = ab.make_controller("none", seed_params)
    cases = [
        (lambda: ab.simulate(seed_params, ctrl, (0.01, 0, 0, 0), -1.0), SimulationError, rules.DURATION),
        (lambda: ab.simulate_batch(seed_params, ctrl, [(0.01, 0, 0, 0)], math.nan), SimulationError, rules.DURATION),
        (lambda: compare_controllers(seed_params, duration=0.0), CompareError, rules.DURATION),
        (lambda: ab.simulate(seed_params, ctrl, (1.6, 0, 0, 0), 1.0), SimulationError, rules.LEAN),
        (lambda: ab.simulate_batch(seed_params, ctrl, [(0.01, 0, 0, 0), (-1.6, 0, 0, 0)], 1.0), SimulationError,
         rules.LEAN),
        (lambda: compare_controllers(seed_params, reference_lean=2.0), CompareError, rules.LEAN),
        (lambda: SimulationOptions(control_rate=0.0), SimulationError, rules.CONTROL_RATE),
        (lambda: SimulationOptions(fall_bound=2.0), SimulationError, rules.FALL_BOUND),
        (lambda: SimulationOptions(seed=-1), SimulationError, rules.SEED),
        (lambda: tune(seed_params, "sliding-pd", seed=2**63), TuneError, rules.SEED),
        (lambda: ab.simulate_batch(seed_params, ctrl, [(0.01, 0, 0, 0)], 1.0, workers=0), SimulationError,
         rules.WORKERS),
        (lambda: compare_controllers(seed_params, workers=10**6), CompareError, rules.WORKERS),
    ]
    for call, error, rule in cases:
        with pytest.raises(error) as info:
            call()
        assert info.value.why in (rule.why, *(r.why for r in rule.also)), (rule, str(info.value))


def test_the_batch_names_the_lying_state(seed_params):
    import atlas_balance as ab
    from atlas_balance.simulation import SimulationError

    with pytest.raises(SimulationError, match=r"x0\[2\]=1\.6 must satisfy \|q1\| < pi/2"):
        ab.simulate_batch(seed_params, ab.make_controller("none", seed_params),
                          np.array([[0.01, 0, 0, 0], [0.02, 0, 0, 0], [1.6, 0, 0, 0]]), 1.0)


# ----------------------------------------------------------------------------- families of rules, every command

DURATION = [["simulate"], ["roa"], ["tune"], ["robustness"], ["compare"], ["atlas", "--urdf", URDF],
            ["ros", "sim", "--params", "seed-example"], ["ros", "controller", "--params", "seed-example"]]


@pytest.mark.parametrize("head", DURATION, ids=lambda h: " ".join(h[:2]))
@pytest.mark.parametrize("text,words", [("-1", rules.DURATION.why), ("0", rules.DURATION.why),
                                        ("nan", rules.DURATION.why), ("inf", rules.DURATION.why),
                                        ("3s", "is not a number")])
def test_duration(head, text, words, nothing_runs):
    refused([*head, "--duration", text], "--duration", repr(text), words)


@pytest.mark.parametrize("head", [["atlas", "--urdf", URDF], ["ros", "sim", "--params", "seed-example"]],
                         ids=lambda h: h[0])
def test_a_3d_run_is_at_most_ten_minutes(head, nothing_runs):
    refused([*head, "--duration", "601"], "--duration", "'601'", "at most 600 s")


@pytest.mark.parametrize("argv,flag", [
    (["simulate", "--q1", "1.6"], "--q1"), (["simulate", "--q1", "-1.5708"], "--q1"),
    (["compare", "--reference-lean", "-2"], "--reference-lean"),
])
def test_a_lean_stands(argv, flag, nothing_runs):
    refused(argv, flag, "|q1| < pi/2 (the robot would be lying down)")


def test_a_lean_is_finite_first(nothing_runs):
    refused(["simulate", "--q1", "nan"], "--q1", "'nan'", "not finite")


def test_the_reference_lean_is_not_upright(nothing_runs):
    refused(["compare", "--reference-lean", "0"], "--reference-lean", "'0'", "non-zero")


def test_the_lean_of_a_state_given_whole(monkeypatch):
    import atlas_balance.analysis.limit as L

    monkeypatch.setattr(L, "recoverable", lambda *a, **k: pytest.fail("the NLP started"))
    refused(["limit", "--x0", "1.6,0,0,0"], "--x0 q1=1.6", "|q1| < pi/2")
    refused(["limit", "--x0", "0.1,0,nan,0"], "--x0", "'0.1,0,nan,0'", "nan is not finite")


@pytest.mark.parametrize("head", [["atlas", "--urdf", URDF], ["ros", "sim", "--params", "seed-example"]],
                         ids=lambda h: h[0])
@pytest.mark.parametrize("text", ["0.3", "-0.31", "inf"])
def test_a_3d_lean_is_the_3d_robots_rule(head, text, nothing_runs):
    from atlas_balance.atlas.sim import FALL_BOUND, LEAN_RULE

    refused([*head, "--lean", text], "--lean", repr(text), LEAN_RULE.also[-1].why if text != "inf" else "not finite")
    assert LEAN_RULE.also[-1].why == f"must satisfy |lean| < {FALL_BOUND:g} rad"


@pytest.mark.parametrize("head", [["simulate"], ["roa"]], ids=lambda h: h[0])
@pytest.mark.parametrize("text", ["0", "-1000", "nan"])
def test_control_rate(head, text, nothing_runs):
    refused([*head, "--control-rate", text], "--control-rate", repr(text), rules.CONTROL_RATE.why)


@pytest.mark.parametrize("head", [["simulate"], ["roa"]], ids=lambda h: h[0])
def test_fall_bound(head, nothing_runs):
    refused([*head, "--fall-bound", "1.6"], "--fall-bound", "'1.6'", "(0, pi/2]")


@pytest.mark.parametrize("head", [["roa"], ["tune"], ["robustness"]], ids=lambda h: h[0])
@pytest.mark.parametrize("text,words", [("-1", rules.SEED.why), (str(2**62 + 1), rules.SEED.why),
                                        ("1.5", "is not a whole number")])
def test_seed(head, text, words, nothing_runs):
    refused([*head, "--seed", text], "--seed", repr(text), words)


@pytest.mark.parametrize("head", [["roa"], ["tune"], ["robustness"], ["limit"], ["compare"]], ids=lambda h: h[0])
@pytest.mark.parametrize("text,words", [("0", rules.WORKERS.why), ("1000000", "GB"), ("two", "is not a whole number")])
def test_workers(head, text, words, nothing_runs):
    refused([*head, "--workers", text], "--workers", repr(text), words)


@pytest.mark.parametrize("argv,words", [
    (["compare", "--grid", "2"], "[3, 401]"), (["compare", "--grid", "402"], "[3, 401]"),
    (["compare", "--rays", "361"], "[3, 360]"), (["compare", "--refine-rays", "-1"], "[0, 360]"),
    (["roa", "--limit-rays", "2"], "[3, 360]"), (["roa", "--samples", "0"], ">= 1"),
    (["tune", "--budget", "0"], ">= 1"), (["tune", "--grid", "3x0"], ">= 1"),
    (["robustness", "--samples", "-1"], ">= 0"), (["robustness", "--mc-samples", "-1"], ">= 0"),
    (["simulate", "--record-every", "0"], ">= 1"), (["limit", "--intervals", "1"], ">= 2"),
    (["ros", "demo", "--domain-id", "201"], "[0, 200]"),
])
def test_whole_numbers_in_their_range(argv, words, nothing_runs):
    refused(argv, argv[-2], repr(argv[-1]), words)


@pytest.mark.parametrize("argv,words", [
    (["robustness", "--mc-scale", "1.5"], "[0, 1]"), (["robustness", "--lean", "0"], "(0, pi/2)"),
    (["robustness", "--settle-rate-tol", "0"], "> 0"), (["tune", "--q1-span", "1.6"], "(0, pi/2)"),
    (["tune", "--q1d-span", "-0.1"], ">= 0"), (["limit", "--horizon", "0"], "> 0"),
    (["limit", "--fine-time", "-1"], ">= 0"), (["roa", "--dask-timeout", "1e6"], "at most 86400 s"),
    (["simulate", "--physics-dt", "-1e-3"], "> 0"), (["simulate", "--tau-max", "0"], "inf: no limit"),
    (["identify", "--urdf", URDF, "--lift", "1.5"], "[-1, 1] rad"),
    (["atlas", "--urdf", URDF, "--push", "-2e4"], "|push| <= 10000 N s"),
    (["ros", "controller", "--params", "seed-example", "--rate", "20000"], "at most 10000 Hz"),
    (["ros", "controller", "--params", "seed-example", "--period", "0"], "> 0"),
    (["ros", "controller", "--params", "seed-example", "--timeout", "11"], "at most 10 s"),
    (["ros", "controller", "--params", "seed-example", "--pair-tolerance", "2"], "[0, 1] s"),
    (["ros", "demo", "--timeout", "-1"], "> 0"),
])
def test_numbers_in_their_range(argv, words, nothing_runs):
    refused(argv, argv[-2], repr(argv[-1]), words)


@pytest.mark.parametrize("argv,words", [
    (["limit", "--x0", "0.1,0,0"], "must be 4 comma-separated numbers, got 3"),
    (["limit", "--x0", "0.1,a,0,0"], "must be 4 comma-separated numbers"),
    (["simulate", "--controller", "lqr", "--Q", "1,1"], "must be 4 comma-separated numbers, got 2"),
    (["robustness", "--levels", "delay"], "FACTOR=V1,V2"),
    (["robustness", "--levels", "delay="], "has no values"),
    (["robustness", "--levels", "delay=0,fast"], "comma-separated numbers"),
])
def test_comma_lists(argv, words, nothing_runs):
    refused(argv, argv[-2], repr(argv[-1]), words)


# ----------------------------------------------------------------------------- what stays


def _defaults(*argv):
    return build_parser().parse_args(list(argv))


def test_the_defaults_stay():
    import os

    from atlas_balance.analysis.limit import LimitSettings
    from atlas_balance.cli.limit_cmd import limit_settings

    c = _defaults("compare")
    assert (c.reference_lean, c.duration, c.grid, c.rays, c.refine_rays) == (0.02, 8.0, 41, 16, 8)
    assert c.workers == min(2, os.cpu_count() or 1)
    assert limit_settings(_defaults("limit")) == LimitSettings() == limit_settings(c)
    assert _defaults("limit").workers == 1
    r = _defaults("roa")
    assert (r.duration, r.seed, r.workers, r.fall_bound, r.dask_timeout, r.limit_rays) == (3.0, 0, 1, math.pi / 2,
                                                                                           5.0, 8)
    s = _defaults("simulate")
    assert (s.q1, s.duration, s.control_rate, s.physics_dt, s.record_every) == (0.05, 5.0, 1000.0, None, 1)
    t = _defaults("tune")
    assert (t.budget, t.seed, t.grid, t.q1_span, t.duration, t.workers) == (40, 0, (21, 7), None, 5.0, 1)
    b = _defaults("robustness")
    assert (b.lean, b.samples, b.duration, b.mc_samples, b.mc_scale, b.levels) == (0.03, 8, 5.0, 100, 0.2, [])
    a = _defaults("atlas", "--urdf", URDF)
    assert (a.lean, a.push, a.duration) == (None, None, 6.0)
    rc = _defaults("ros", "controller", "--params", "seed-example")
    assert (rc.rate, rc.period, rc.timeout, rc.max_age, rc.pair_tolerance, rc.duration) == (None, None, 0.02, None,
                                                                                            4e-4, None)
    rs = _defaults("ros", "sim", "--params", "seed-example")
    assert (rs.lean, rs.push, rs.duration, rs.resend) == (None, None, 4.0, 0.1)


def test_values_are_read_as_the_library_takes_them():
    assert _defaults("robustness", "--levels", "delay=0,0.01", "--levels", "param=0.1,,0.2").levels == [
        ("delay", (0.0, 0.01)), ("param", (0.1, 0.2))]
    assert _defaults("limit", "--x0", "0.1,0,-0.5,0").x0 == (0.1, 0.0, -0.5, 0.0)
    assert _defaults("simulate", "--q1", "-0.05").q1 == -0.05
    assert _defaults("roa", "--seed", str(2**62)).seed == 2**62


def test_commands_share_the_types_not_each_others_helpers():
    """No command module imports a private helper of another (robustness read tune's)."""
    import ast
    from pathlib import Path

    cli = Path(C.__file__).parent
    for path in cli.glob("*_cmd.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1 and (node.module or "").endswith("_cmd"):
                private = [a.name for a in node.names if a.name.startswith("_")]
                assert not private, f"{path.name} imports {private} from {node.module}"
