"""simulate_batch equals looping simulate() (every controller, statuses identical, states to
tight tolerance), whichever way it runs: chunks, local processes, a Dask cluster."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest

from atlas_balance import SimulationOptions, make_controller, simulate, simulate_batch
from atlas_balance.controllers import names
from atlas_balance.errors import InputError
from atlas_balance.progress import ProgressBar
from atlas_balance.simulation import BatchResult, STATUS_NAMES
from atlas_balance.simulation.executors import DaskUnavailable, connect_dask


def _states(n=10, seed=3, scale=0.3):
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 4))
    x[:, 0] = rng.uniform(-0.12, 0.12, n) * scale
    x[:, 1] = rng.uniform(-0.1, 0.1, n) * scale
    x[:, 2] = rng.uniform(-0.4, 0.4, n) * scale
    x[:, 3] = rng.uniform(-0.5, 0.5, n) * scale
    x[0] = (0.05, 0.0, 0.0, 0.0)  # the note's case
    x[1] = (0.1, 0.0, 0.3, 0.0)  # beyond recovery
    x[2] = (0.01, 0.0, 0.0, 0.0)
    return x


def _same(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


def _assert_batches_equal(r1, r2):
    assert list(r1.status) == list(r2.status)
    for name in ("final_state", "settle_time", "reach_time", "max_abs_q2", "max_abs_tau2"):
        assert _same(getattr(r1, name), getattr(r2, name)), name
    assert r1.state_steps == r2.state_steps


OPTIONS = SimulationOptions(control_rate=500.0, tau_max=60.0, q2_limit=1.0, q2d_limit=15.0, settle_hold=0.2)
FREE = SimulationOptions(control_rate=500.0, settle_hold=0.2)  # no limits: falls and divergence


@pytest.mark.parametrize("opts", [OPTIONS, FREE], ids=["limits", "no-limits"])
@pytest.mark.parametrize("name", names(balance=None))
def test_batch_equals_loop_of_simulate(seed_params, name, opts):
    ctrl = make_controller(name, seed_params)
    x0 = _states(7)
    r = simulate_batch(seed_params, ctrl, x0, 2.5, opts)
    assert isinstance(r, BatchResult) and r.n_runs == 7
    for i in range(len(x0)):
        s = simulate(seed_params, ctrl, x0[i], 2.5, opts)
        assert r.status[i] == s.status, (name, i)
        assert STATUS_NAMES[r.status_code[i]] == s.status
        np.testing.assert_allclose(r.final_state[i], s.final_state, rtol=1e-12, atol=1e-12, equal_nan=True)
        for key in ("settle_time", "reach_time", "max_abs_q2", "max_abs_tau2"):
            a, b = getattr(r, key)[i], getattr(s, key)
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-12, abs=1e-12), (name, i, key)
    assert np.array_equal(r.success, r.status == "balanced")


def test_statuses_cover_several_outcomes(seed_params):
    """The comparison above must not be vacuous: the states give several statuses."""
    seen = set()
    for opts in (OPTIONS, FREE):
        for name in ("sliding-pd", "none"):
            r = simulate_batch(seed_params, make_controller(name, seed_params), _states(7), 2.5, opts)
            seen |= set(r.status.tolist())
    assert {"balanced", "joint_limit", "fell"} <= seen


def test_plant_params_and_noise_seeds(seed_params):
    """A plant that differs from the model, and sensor noise: run i uses seed + i."""
    plant = type(seed_params)(**{**seed_params.to_dict(), "m2": 1.1})
    ctrl = make_controller("sliding-pd", seed_params)
    opts = SimulationOptions(angle_noise=1e-4, rate_noise=1e-3, delay=0.002, seed=5)
    x0 = _states(4)
    r = simulate_batch(seed_params, ctrl, x0, 1.0, opts, plant_params=plant, seed=11)
    for i in range(4):
        s = simulate(seed_params, ctrl, x0[i], 1.0, SimulationOptions(**{**opts.__dict__, "seed": 11 + i}),
                     plant_params=plant)
        assert r.status[i] == s.status
        np.testing.assert_allclose(r.final_state[i], s.final_state, rtol=1e-12, atol=1e-12, equal_nan=True)
    # another seed gives another answer (the noise is really used)
    r2 = simulate_batch(seed_params, ctrl, x0, 1.0, opts, plant_params=plant, seed=12)
    assert not _same(r.final_state, r2.final_state)


def test_chunking_is_invisible_and_counts_steps(seed_params):
    ctrl = make_controller("sliding-pd", seed_params)
    x0 = _states(10)
    a = simulate_batch(seed_params, ctrl, x0, 1.0)
    b = simulate_batch(seed_params, ctrl, x0, 1.0, chunk_size=3)
    _assert_batches_equal(a, b)
    # state-steps: one physics step of one state; 4 physics steps per control period by default
    assert a.state_steps == 4 * a.control_steps
    assert a.control_steps <= 10 * 1000
    ends = a.status_code != 1  # runs that ended early integrate fewer steps
    full = (~ends).sum() * 1000
    assert a.control_steps >= full
    s = a.summary()
    assert s["n_runs"] == 10 and sum(s["counts"].values()) == 10
    assert s["success_fraction"] == pytest.approx(a.success.mean())
    assert s["state_steps_per_second"] > 0


def test_progress_callback(seed_params):
    seen = []
    ctrl = make_controller("lqr", seed_params)
    simulate_batch(seed_params, ctrl, _states(7), 0.2, chunk_size=2, progress=lambda d, t: seen.append((d, t)))
    assert seen[-1] == (7, 7)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen) and len(seen) == 4


def test_progress_bar_hidden_unless_terminal():
    quiet = io.StringIO()
    bar = ProgressBar(10, stream=quiet)  # StringIO is not a terminal
    bar.update(5)
    bar.close()
    assert quiet.getvalue() == ""
    loud = io.StringIO()
    bar = ProgressBar(10, stream=loud, enabled=True, min_interval=0.0)
    bar.update(10)
    bar.close()
    assert "10/10" in loud.getvalue() and "100.0%" in loud.getvalue()


@pytest.mark.slow  # starts worker processes
def test_local_processes_bit_identical(seed_params):
    ctrl = make_controller("sliding-pd", seed_params)
    x0 = _states(12)
    a = simulate_batch(seed_params, ctrl, x0, 0.8, OPTIONS)
    b = simulate_batch(seed_params, ctrl, x0, 0.8, OPTIONS, workers=2, chunk_size=5)
    assert b.backend == "processes"
    _assert_batches_equal(a, b)


@pytest.mark.slow  # a Dask cluster
def test_dask_local_cluster_bit_identical(seed_params):
    distributed = pytest.importorskip("distributed", reason="Dask extra not installed")
    ctrl = make_controller("switching", seed_params)
    x0 = _states(9)
    a = simulate_batch(seed_params, ctrl, x0, 0.8, OPTIONS)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        b = simulate_batch(seed_params, ctrl, x0, 0.8, OPTIONS, dask_scheduler=cluster.scheduler_address,
                           chunk_size=2)
    assert b.backend == "dask"
    _assert_batches_equal(a, b)


def test_unreachable_dask_scheduler_is_an_input_error():
    pytest.importorskip("distributed")
    with pytest.raises(DaskUnavailable, match="cannot reach"):
        connect_dask("tcp://127.0.0.1:9", timeout=1.0)


@pytest.mark.parametrize(
    "x0, kw, match",
    [
        (np.zeros((3, 3)), {}, "shape"),
        ([[0.0, 0.0, math.nan, 0.0]], {}, "not finite"),
        ([[1.6, 0.0, 0.0, 0.0]], {}, "pi/2"),
        (np.zeros((2, 4)), {"workers": 0}, "workers"),
        (np.zeros((2, 4)), {"chunk_size": 0}, "chunk_size"),
        (np.zeros((2, 4)), {"options": SimulationOptions(integrator="scipy")}, "rk4"),
        (np.zeros((2, 4)), {"duration": -1.0}, "duration"),
    ],
)
def test_bad_input(seed_params, x0, kw, match):
    kw = dict(kw)
    duration = kw.pop("duration", 0.1)
    with pytest.raises(InputError, match=match):
        simulate_batch(seed_params, make_controller("none", seed_params), x0, duration, **kw)


def test_keep_records_chosen_runs(seed_params):
    ctrl = make_controller("sliding-pd", seed_params)
    x0 = _states(5)
    r = simulate_batch(seed_params, ctrl, x0, 1.0, keep=[0, 3])
    assert sorted(r.trajectories) == [0, 3]
    for i, tr in r.trajectories.items():
        assert tr.status == r.status[i]
        np.testing.assert_array_equal(tr.final_state, r.final_state[i])
    assert simulate_batch(seed_params, ctrl, x0, 1.0).trajectories == {}
    with pytest.raises(InputError, match="keep index 9"):
        simulate_batch(seed_params, ctrl, x0, 0.1, keep=[9])
