"""Robustness study: zero perturbation reproduces plain simulate(), perturbations degrade,
seeded noise is reproducible, bad settings are reported, and the CLI (subprocess)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

from types import SimpleNamespace

import numpy as np
import pytest
from cli_helpers import run_main
from figcheck import assert_png_size, legend_texts

from atlas_balance import SimulationOptions, make_controller, simulate
from atlas_balance.analysis.robustness import (
    FAMILIES, PARAM_NAMES, RobustnessError, factor_names, first_below, make_test_states, robustness_study,
    run_states,
)
from atlas_balance.controllers import compiled_kernel
from atlas_balance.errors import InputError

ZERO_LEVELS = {"param": (1.0,), "angle_noise": (0.0,), "rate_noise": (0.0,), "delay": (0.0,),
               "coulomb": (0.0,), "viscous": (0.0,), "servo_bandwidth": (1.0,), "torque_limit": (1.0,)}


def _plain(params, name, states, duration, options=None):
    ctrl = make_controller(name, params)
    rs = [simulate(params, ctrl, x, duration, options or SimulationOptions()) for x in states]
    return [r.status for r in rs], [r.settle_time for r in rs]


def _js(obj):
    from atlas_balance.output import json_clean

    return json.dumps(json_clean(obj), sort_keys=True)


def _same(a, b):
    return all((math.isnan(x) and math.isnan(y)) or x == y for x, y in zip(a, b))


@pytest.mark.parametrize("name", ["sliding-pd", "sliding-torque"])
def test_zero_perturbation_reproduces_nominal(seed_params, name):
    states = make_test_states(0.03, 2, seed=1)
    duration = 4.0
    statuses, settle = _plain(seed_params, name, states, duration)
    assert "balanced" in statuses  # the nominal controller works here, so the check is not vacuous
    rep = robustness_study(seed_params, name, states=states, duration=duration, levels=ZERO_LEVELS,
                           mc_samples=2, mc_scale=0.0, seed=3)
    assert rep.nominal.statuses == statuses
    assert _same(rep.nominal.settle_times, settle)
    servo = name == "sliding-pd"  # the one that drives the PD servo
    assert list(rep.factors) == factor_names(name) == [f.name for f in FAMILIES if servo or f.name != "servo_bandwidth"]
    for fname, e in rep.factors.items():
        # every zero level (first entry; for torque_limit the base = no limit) is the nominal run
        run0 = e.runs[0]
        assert e.levels[0] == e.zero_level, fname
        assert run0.statuses == statuses, fname
        assert _same(run0.settle_times, settle), fname
    # Monte Carlo with zero range: every sample is the nominal result
    mc = rep.monte_carlo
    assert mc.success_rate == pytest.approx(np.mean([s == "balanced" for s in statuses]))
    assert mc.sample_success_rate == [rep.nominal.success_rate] * 2


def test_run_states_matches_simulate_with_noise(seed_params):
    ctrl = make_controller("sliding-pd", seed_params)
    states = make_test_states(0.03, 2, seed=0)
    opts = SimulationOptions(angle_noise=3e-4, rate_noise=1e-3, seed=11)
    got = run_states(seed_params, ctrl, states, 3.0, opts)
    for i, x in enumerate(states):
        r = simulate(seed_params, ctrl, x, 3.0, SimulationOptions(angle_noise=3e-4, rate_noise=1e-3, seed=11 + i))
        assert got.status[i] == r.status
        assert _same([got.settle_time[i]], [r.settle_time])
        assert got.max_abs_q2[i] == r.max_abs_q2


def test_perturbations_degrade(seed_params):
    states = make_test_states(0.03, 0)
    rep = robustness_study(
        seed_params, "sliding-pd", states=states, duration=5.0,
        factors=["param:L1", "torque_limit", "angle_noise"],
        levels={"param": (1.0, 1.1), "torque_limit": (0.1,), "angle_noise": (0.0, 0.01)}, mc_samples=0,
    )
    assert rep.nominal.success_rate == 1.0
    f = rep.factors
    # the controller's model is nominal, the plant's L1 is 10% longer: it falls / diverges
    assert f["param:L1"].success_rate == [1.0, 0.0]
    # a torque limit of 10% of the nominal peak torque is too weak at this lean
    assert f["torque_limit"].levels[1] == pytest.approx(0.1 * rep.nominal_peak_tau)
    assert f["torque_limit"].success_rate[1] < 1.0
    assert f["angle_noise"].success_rate[1] < 1.0
    assert rep.headline["most_sensitive_param"] == "L1"


def test_coulomb_friction_breaks_torque_control_not_the_pd_interface(seed_params):
    """The note's reason for the PD interface: waist Coulomb friction. 2 N m is harmless to the
    stiff servo of sliding-pd and fatal to computed-torque sliding-torque."""
    states = make_test_states(0.03, 0)
    kw = dict(states=states, duration=5.0, factors=["coulomb"], levels={"coulomb": (2.0,)}, mc_samples=0)
    pd = robustness_study(seed_params, "sliding-pd", **kw).factors["coulomb"]
    tq = robustness_study(seed_params, "sliding-torque", **kw).factors["coulomb"]
    assert pd.levels == [2.0]
    assert pd.success_rate == [1.0]
    assert tq.success_rate == [0.0]


def test_servo_bandwidth_scales_pd_gains(seed_params):
    states = make_test_states(0.03, 0)
    rep = robustness_study(seed_params, "sliding-pd", states=states, duration=3.0,
                           factors=["servo_bandwidth"], levels={"servo_bandwidth": (0.5, 1.0)}, mc_samples=0)
    e = rep.factors["servo_bandwidth"]
    assert e.extras["kp"] == [2000.0 * 0.25, 2000.0]
    assert e.extras["kv"] == [30.0, 60.0]
    b = seed_params.b
    assert e.extras["nominal_omega_bw"] == pytest.approx(math.sqrt(2000.0 / b))
    assert e.extras["nominal_zeta"] == pytest.approx(60.0 / (2 * b * math.sqrt(2000.0 / b)))
    assert "servo_bandwidth" not in factor_names("lqr")
    with pytest.raises(RobustnessError, match="'servo_bandwidth' is not available for 'lqr'.*PD servo"):
        robustness_study(seed_params, "lqr", states=states, factors=["servo_bandwidth"], mc_samples=0)


class ForwardingSlidingPD:
    """A user's controller: a plain class (no base, no registered class) that forwards to the
    built-in sliding-pd law through reset and __call__ only, so it runs in the Python loop."""

    name = "forwarding-sliding-pd"

    def __init__(self, params):
        self.inner = make_controller("sliding-pd", params)

    def reset(self, t0, q, qd, dt):
        self.inner.reset(t0, q, qd, dt)

    def __call__(self, t, q, qd):
        return self.inner(t, q, qd)


def _numbers(rep):
    """The report's numbers: everything but who was studied."""
    out = rep.to_json()
    del out["controller"], out["gains"]
    return _js(out)


def test_a_user_controller_object_gives_the_builtin_numbers(seed_params):
    mine = ForwardingSlidingPD(seed_params)
    assert compiled_kernel(mine) is None  # the Python loop, not the compiled one
    kw = dict(states=make_test_states(0.03, 1, seed=2), duration=4.0,
              factors=["param:L1", "angle_noise", "coulomb", "torque_limit"],
              levels={"param": (1.0, 1.1), "angle_noise": (3e-3,), "coulomb": (2.0,), "torque_limit": (0.1,)},
              mc_samples=2, mc_scale=0.3, seed=4)
    ref = robustness_study(seed_params, "sliding-pd", **kw)
    got = robustness_study(seed_params, mine, **kw)
    assert ref.factors["param:L1"].success_rate == [1.0, 0.0]  # the perturbations bite: not vacuous
    assert ref.factors["torque_limit"].success_rate[1] < 1.0
    assert _numbers(got) == _numbers(ref)
    assert got.controller == "forwarding-sliding-pd" and got.gains is None
    assert ref.controller == "sliding-pd" and ref.gains["kp"] == 2000.0


def test_servo_bandwidth_needs_a_registered_servo_controller(seed_params):
    mine = ForwardingSlidingPD(seed_params)
    states = make_test_states(0.03, 0)
    # left out of the default factors of an object without a spec, kept for the built-in object
    assert factor_names(mine) == [n for n in factor_names("sliding-pd") if n != "servo_bandwidth"]
    assert "servo_bandwidth" in factor_names(make_controller("sliding-pd", seed_params))
    rep = robustness_study(seed_params, mine, states=states, duration=1.0, levels={"param": (1.0,)},
                           factors=["param:m1"], mc_samples=0)
    assert list(rep.factors) == ["param:m1"]
    with pytest.raises(RobustnessError, match=r"'servo_bandwidth' is not available for 'forwarding-sliding-pd' "
                                              r"\(ForwardingSlidingPD\): .*not registered"):
        robustness_study(seed_params, mine, states=states, factors=["servo_bandwidth"], mc_samples=0)
    # a built-in object is rebuilt from its spec: the same sweep as the name
    kw = dict(states=states, duration=3.0, factors=["servo_bandwidth"], levels={"servo_bandwidth": (0.3, 1.0)},
              mc_samples=2, mc_scale=1.0)
    by_name = robustness_study(seed_params, "sliding-pd", {"lam": 5.0}, **kw)
    by_object = robustness_study(seed_params, make_controller("sliding-pd", seed_params, lam=5.0), **kw)
    assert by_object.factors["servo_bandwidth"].extras["kp"] == [2000.0 * 0.09, 2000.0]
    slow, nominal = by_name.factors["servo_bandwidth"].runs
    assert slow.settle_times != nominal.settle_times  # the rebuilt servo really ran
    assert _js(by_object.to_json()) == _js(by_name.to_json())
    assert by_name.monte_carlo.draws[0]["servo_bandwidth"] != 1.0  # the Monte Carlo rebuilt it too
    with pytest.raises(InputError, match="registered name"):
        robustness_study(seed_params, mine, {"lam": 5.0}, states=states, mc_samples=0)


def test_noise_sweep_is_seeded(seed_params):
    states = make_test_states(0.03, 1)
    kw = dict(states=states, duration=3.0, factors=["rate_noise"], levels={"rate_noise": (3e-3,)},
              mc_samples=1, mc_scale=0.3)
    a = robustness_study(seed_params, "sliding-pd", seed=5, **kw)
    b = robustness_study(seed_params, "sliding-pd", seed=5, **kw)
    assert _js(a.to_json()["factors"]) == _js(b.to_json()["factors"])  # (NaN settle times compare as null)
    assert a.monte_carlo.draws == b.monte_carlo.draws
    c = robustness_study(seed_params, "sliding-pd", seed=6, **kw)
    assert c.monte_carlo.draws != a.monte_carlo.draws


def test_bad_settings(seed_params):
    states = make_test_states(0.03, 0)
    with pytest.raises(InputError, match="foo"):
        robustness_study(seed_params, "sliding-pd", states=states, factors=["foo"])
    with pytest.raises(InputError, match="-0.01"):
        robustness_study(seed_params, "sliding-pd", states=states, factors=["delay"],
                         levels={"delay": (-0.01,)}, mc_samples=0)
    with pytest.raises(InputError, match="scale"):
        robustness_study(seed_params, "sliding-pd", states=states, factors=["delay"], mc_scale=2.0)
    with pytest.raises(InputError, match="lean"):
        make_test_states(2.0)
    assert first_below([0, 1, 2], [1.0, 0.4, 0.0]) == 1
    assert first_below([0, 1], [1.0, 0.9]) is None
    assert len(PARAM_NAMES) == 7


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "atlas_balance", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


def test_cli_writes_json_and_png(tmp_path):
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    p = run_main("robustness", "--params", "seed-example", "--controller", "sliding-pd", "--samples", "0",
             "--factors", "delay,param:m2", "--levels", "delay=0,0.02", "--levels", "param=0.9,1.0",
             "--mc-samples", "2", "--duration", "3", "--out", str(out), "--plot", str(png), "--quiet",
             cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    rep = json.loads(out.read_text())
    assert rep["factors"]["delay"]["levels"] == [0.0, 0.02]
    assert rep["factors"]["delay"]["delay_periods"] == [0, 20]
    assert len(rep["factors"]["delay"]["success_rate"]) == 2
    assert rep["nominal"]["statuses"] == ["balanced", "balanced"]
    # decoded: two factors and the Monte Carlo panel, 3 columns of 3.6 x 2.8 in at 110 dpi
    assert_png_size(png, 3 * 3.6, 2.8, 110)
    # --quiet and not a terminal: no progress (the one-line compile notice of a cold numba cache
    # is not progress: it says why the first run waits)
    assert [ln for ln in p.stderr.splitlines() if not ln.startswith("atlas-balance: compiling")] == []


MY_CONTROLLER = """
from atlas_balance import make_controller


class Forwarding:
    name = "forwarding"

    def __init__(self, params):
        self.inner = make_controller("sliding-pd", params)

    def reset(self, t0, q, qd, dt):
        self.inner.reset(t0, q, qd, dt)

    def __call__(self, t, q, qd):
        return self.inner(t, q, qd)
"""


@pytest.mark.slow  # over 10 s warm: the README's test command stays under 4 min
def test_cli_takes_a_controller_by_import_path(tmp_path):
    (tmp_path / "my_ctrl.py").write_text(MY_CONTROLLER)
    args = ["robustness", "--samples", "0", "--factors", "param:L1,delay,coulomb,torque_limit", "--levels",
            "delay=0,0.045", "--levels", "param=1.1", "--mc-samples", "1", "--duration", "3", "--quiet"]
    mine = _cli(*args, "--controller", "my_ctrl:Forwarding", "--out", "mine.json", cwd=tmp_path)
    assert mine.returncode == 0, mine.stderr
    ref = _cli(*args, "--controller", "sliding-pd", "--out", "ref.json", cwd=tmp_path)
    assert ref.returncode == 0, ref.stderr
    got, want = (json.loads((tmp_path / n).read_text()) for n in ("mine.json", "ref.json"))
    assert got["controller"] == "forwarding" and want["controller"] == "sliding-pd"
    for k in ("nominal", "factors", "monte_carlo", "headline"):
        assert got[k] == want[k], k
    assert min(want["factors"]["param:L1"]["success_rate"]) < 1.0  # not vacuous
    bad = _cli("robustness", "--samples", "0", "--mc-samples", "0", "--controller", "my_ctrl:Forwarding",
               "--factors", "servo_bandwidth", cwd=tmp_path)
    assert bad.returncode == 2
    lines = bad.stderr.strip().splitlines()
    assert len(lines) == 1 and "servo_bandwidth" in lines[0] and "not registered" in lines[0], bad.stderr


@pytest.mark.parametrize("args, needle", [
    (["--tau-max", "-5"], "-5"),
    (["--q2-limit", "0"], "--q2-limit: '0'"),
    (["--q2d-limit", "abc"], "abc"),
    (["--levels", "delay=-0.01"], "-0.01"),
    (["--factors", "nosuch"], "nosuch"),
    (["--mc-scale", "3"], "--mc-scale: '3'"),
])
def test_cli_bad_input_exits_2(tmp_path, args, needle):
    p = run_main("robustness", "--samples", "0", "--mc-samples", "0", "--duration", "1", *args, cwd=tmp_path)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr


def _sweep(levels, unit, success, upright, settle, **extras):
    return SimpleNamespace(levels=levels, unit=unit, success_rate=success, upright_rate=upright,
                           median_settle_time=settle, extras=extras)


def _report():
    """What plot_robustness reads of a RobustnessReport (inf: no torque limit; NaN: no settle time)."""
    nan, inf = math.nan, math.inf
    return SimpleNamespace(
        controller="sliding-pd",
        nominal=SimpleNamespace(success_rate=1.0, n=4),
        factors={
            "delay": _sweep([0.0, 0.01, 0.02], "s", [1.0, 0.75, 0.25], [1.0, 1.0, 0.5], [2.0, 2.5, nan]),
            "param:m2": _sweep([1.1, 0.9, 1.0], "x nominal", [0.5, 0.75, 1.0], [0.75, 1.0, 1.0], [3.0, 2.5, 2.0]),
            "torque_limit": _sweep([inf, 5.0], "N m", [1.0, 0.5], [1.0, 1.0], [2.0, 3.0], peak_fraction=[inf, 0.5]),
        },
        monte_carlo=SimpleNamespace(samples=3, scale=1.0, success_rate=0.75, sample_success_rate=[0.5, 0.75, 1.0]),
    )


def test_plot_robustness_figure():
    """One panel per factor with its success rate against the level (sorted; delay in ms;
    torque limit as a fraction, the base at the right), the Monte Carlo histogram, the rest hidden."""
    import matplotlib.pyplot as plt

    from atlas_balance.plotting import close_figure
    from atlas_balance.plotting.robustness_plots import plot_robustness

    fig = plot_robustness(_report())
    assert fig.get_suptitle() == "robustness of sliding-pd: nominal success 1.00 on 4 test states"
    panels = [ax for ax in fig.axes if ax.get_visible() and ax.get_ylabel() != "median settle [s]"]
    assert [ax.get_title() for ax in panels] == [
        "delay", "param:m2", "torque_limit", "Monte Carlo (3 samples, scale 1): success 0.75"]
    delay, m2, torque, mc = panels
    ok = delay.get_lines()[0]
    assert list(ok.get_xdata()) == [0.0, 10.0, 20.0] and list(ok.get_ydata()) == [1.0, 0.75, 0.25]
    assert delay.get_xlabel() == "delay [ms]"
    assert list(m2.get_lines()[0].get_xdata()) == [0.9, 1.0, 1.1]  # sorted by level
    assert list(m2.get_lines()[0].get_ydata()) == [0.75, 1.0, 0.5]
    assert list(m2.get_lines()[1].get_ydata()) == [1.0, 1.0, 0.75]  # upright rate
    assert list(torque.get_lines()[0].get_xdata()) == [0.5, 0.5 * 1.25]  # the base (no limit) at the right
    assert list(torque.get_lines()[0].get_ydata()) == [0.5, 1.0]
    assert legend_texts(delay) == ["success", "upright"]
    assert sum(p.get_height() for p in mc.patches) == 3  # one count per sample
    assert len([ax for ax in fig.axes if not ax.get_visible()]) == 2  # 4 panels on a 2 x 3 grid
    assert tuple(fig.get_size_inches()) == pytest.approx((3 * 3.6, 2 * 2.8))
    close_figure(fig)
    given = plt.figure()
    assert plot_robustness(_report(), fig=given) is given
    assert len([ax for ax in given.axes if ax.get_title() == "delay"]) == 1
    plt.close(given)


def test_the_servo_bandwidth_sweeps_own_gains_do_not_warn(seed_params):
    """The sweep rebuilds sliding-pd with kp scaled by r^2 (0.01 at r = 0.1, far from the
    default on purpose): no GainScaleWarning; a user's kp as far off still warns."""
    import warnings

    from atlas_balance import make_controller
    from atlas_balance.analysis.robustness import robustness_study
    from atlas_balance.controllers.sliding_mode import GainScaleWarning

    ctrl = make_controller("sliding-pd", seed_params)
    with warnings.catch_warnings():
        warnings.simplefilter("error", GainScaleWarning)
        rep = robustness_study(seed_params, ctrl, states=[(0.01, 0, 0, 0)], factors=["servo_bandwidth"],
                               levels={"servo_bandwidth": [0.1]}, duration=0.3, mc_samples=0)
    assert rep.factors["servo_bandwidth"].levels == [0.1]  # the far-off level was run
    with pytest.warns(GainScaleWarning, match="kp"):
        make_controller("sliding-pd", seed_params, kp=ctrl.gains.kp * 0.01)
