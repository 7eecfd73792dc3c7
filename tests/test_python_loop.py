"""Controllers as plug-ins: any object with reset(t0, q, qd, dt) and __call__(t, q, qd) -> Command
runs in every simulator through the one Python loop (simulation.loop), with the tick and the
status rule of the compiled loops; a compiled controller run there equals run_one."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from atlas_balance import SimulationOptions, make_controller, simulate, simulate_batch
from atlas_balance.controllers import Command, ControllerInterfaceError, JointCommand, names
from atlas_balance.simulation.batch import ChunkTask, run_chunk
from atlas_balance.simulation.simulate import SimulationError


class Delegating:
    """A user's controller written without the package's base class: it forwards to a built-in
    one through the public interface only, so it must behave exactly like it."""

    def __init__(self, inner):
        self.inner = inner
        self.calls = 0
        self.resets = 0

    def reset(self, t0, q, qd, dt):
        self.resets += 1
        self.inner.reset(t0, q, qd, dt)

    def __call__(self, t, q, qd):
        self.calls += 1
        return self.inner(t, q, qd)

    @property
    def internals(self):
        return self.inner.internals


class UprightLQR:
    """A user's own law, from scratch: state feedback u = -K x with a gain the user computed
    (here from the package's LQR design, to compare with the built-in controller)."""

    name = "my-lqr"

    def __init__(self, K):
        self.K = np.asarray(K, dtype=float)

    def reset(self, t0, q, qd, dt):
        pass

    def __call__(self, t, q, qd):
        x = np.array([q[0], q[1], qd[0], qd[1]])
        return Command(float(-self.K @ x), 0.0, 0.0, 0.0, 0.0)


OPTION_SETS = {
    "plain": SimulationOptions(tau_max=80.0),
    "limits": SimulationOptions(tau_max=50.0, q2_limit=0.6, q2d_limit=20.0),
    "delay+noise": SimulationOptions(delay=0.003, angle_noise=1e-4, rate_noise=1e-3, seed=7),
    "friction": SimulationOptions(coulomb=0.3, viscous=0.2, control_rate=500.0),
}


@pytest.mark.parametrize("opts", list(OPTION_SETS), ids=list(OPTION_SETS))
@pytest.mark.parametrize("name", names(balance=None, compiled=True))
def test_python_loop_equals_run_one_for_every_compiled_controller(seed_params, name, opts):
    """The same controller through the compiled loop and, wrapped so that it is just an object,
    through the Python loop: same status, same metrics, states within 1e-12 — with limits,
    delay, the same noise stream and friction."""
    o = OPTION_SETS[opts]
    for x0 in ((0.05, 0.0, 0.0, 0.0), (-0.02, 0.1, 0.3, -0.5)):
        ref = simulate(seed_params, make_controller(name, seed_params), x0, 2.0, o)
        user = Delegating(make_controller(name, seed_params))
        got = simulate(seed_params, user, x0, 2.0, o)
        assert user.resets == 1 and user.calls == len(got.t)
        assert got.status == ref.status
        assert got.t.shape == ref.t.shape
        np.testing.assert_allclose(got.q, ref.q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.qd, ref.qd, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.tau2, ref.tau2, rtol=1e-12, atol=1e-9)
        for key in ("settle_time", "reach_time", "max_abs_q2", "max_abs_tau2"):
            a, b = getattr(got, key), getattr(ref, key)
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-12, abs=1e-12), key


@pytest.mark.parametrize("name", names(balance=None, compiled=True))
def test_python_loop_equals_run_one_bit_for_bit_with_a_lean_bias(seed_params, name):
    """The Python loop calls run_one's measure(): with a lean bias (and with delay and noise on
    top) the two loops' runs are the same numbers, not just close."""
    for o in (SimulationOptions(lean_bias=0.004, tau_max=80.0),
              SimulationOptions(lean_bias=-0.003, delay=0.002, angle_noise=1e-4, rate_noise=1e-3, seed=2)):
        ref = simulate(seed_params, make_controller(name, seed_params), (0.05, 0.0, 0.0, 0.0), 2.0, o)
        got = simulate(seed_params, Delegating(make_controller(name, seed_params)), (0.05, 0.0, 0.0, 0.0), 2.0, o)
        assert got.status == ref.status
        for key in ("t", "q", "qd", "tau2"):
            np.testing.assert_array_equal(getattr(got, key), getattr(ref, key), err_msg=key)


def test_a_user_written_controller_balances_where_the_builtin_it_imitates_does(seed_params):
    lqr = make_controller("lqr", seed_params)
    mine = UprightLQR(lqr.gains.K)
    for lean in (0.01, -0.015):
        ref = simulate(seed_params, lqr, (lean, 0, 0, 0), 6.0, tau_max=80.0)
        got = simulate(seed_params, mine, (lean, 0, 0, 0), 6.0, tau_max=80.0)
        assert ref.status == got.status == "balanced"
        assert got.max_abs_tau2 > 0.5  # it really commanded torque (a passive robot falls)
        np.testing.assert_allclose(got.q, ref.q, atol=1e-9)
    assert simulate(seed_params, make_controller("none", seed_params), (0.01, 0, 0, 0), 6.0).status == "fell"
    assert simulate(seed_params, mine, (0.01, 0, 0, 0), 6.0).controller["controller"] == "my-lqr"


def test_subclass_that_overrides_call_runs_its_own_call(seed_params):
    """A subclass of a built-in controller that overrides __call__ is not run as the parent's
    kernel: the Python loop calls what it defines."""
    from atlas_balance.controllers import LQR

    class Lazy(LQR):
        def __call__(self, t, q, qd):
            return Command(0.0, 0.0, 0.0, 0.0, 0.0)

    r = simulate(seed_params, Lazy(seed_params), (0.01, 0, 0, 0), 3.0)
    assert r.status == "fell" and r.max_abs_tau2 == 0.0


@pytest.mark.parametrize("workers", [1, pytest.param(2, marks=pytest.mark.slow)])  # 2: worker processes
def test_batch_runs_a_user_controller_in_process_and_in_worker_processes(seed_params, workers):
    lqr = make_controller("lqr", seed_params)
    X = np.array([[0.01, 0, 0, 0], [-0.01, 0, 0.05, 0], [0.2, 0, 0, 0], [0.0, 0.05, 0, 0]])
    ref = simulate_batch(seed_params, lqr, X, 2.0)
    got = simulate_batch(seed_params, UprightLQR(lqr.gains.K), X, 2.0, workers=workers, chunk_size=2)
    assert list(got.status) == list(ref.status)
    np.testing.assert_allclose(got.final_state, ref.final_state, atol=1e-9)
    assert got.backend == ("processes" if workers > 1 else "local")


def test_batch_python_chunk_equals_compiled_chunk(seed_params):
    """run_chunk on the Python loop equals run_chunk on the compiled kernel, noise included."""
    c = make_controller("sliding-pd", seed_params)
    o = SimulationOptions(angle_noise=1e-4, delay=0.002)
    X = np.array([[0.03, 0, 0, 0], [-0.02, 0.05, 0.1, 0.0]])
    law, cm, gains = c.kernel
    common = (o.plant(seed_params), o.option_vector(), o.sensor_vector(), X, 1500, 3)
    _, f1, r1 = run_chunk(ChunkTask(0, law, cm, gains, *common))
    _, f2, r2 = run_chunk(ChunkTask(0, Delegating(make_controller("sliding-pd", seed_params)), None, None, *common))
    np.testing.assert_allclose(f2, f1, atol=1e-12)
    np.testing.assert_array_equal(r2[:, 0], r1[:, 0])


def test_a_controller_that_cannot_be_pickled_is_refused_for_workers_before_any_work(seed_params):
    lqr = make_controller("lqr", seed_params)

    class Local:  # defined in a function: pickle cannot find it
        def reset(self, *a):
            pass

        def __call__(self, t, q, qd):
            return lqr(t, q, qd)

    X = np.zeros((4, 4))
    assert simulate_batch(seed_params, Local(), X, 0.1).n_runs == 4  # fine in this process
    with pytest.raises(SimulationError, match="cannot be pickled.*workers=1"):
        simulate_batch(seed_params, Local(), X, 0.1, workers=2)
    with pytest.raises(SimulationError, match="cannot be pickled"):
        simulate_batch(seed_params, Local(), X, 0.1, dask_scheduler="tcp://127.0.0.1:1")


@pytest.mark.parametrize("obj, missing", [(object(), "reset and __call__"), (lambda t, q, qd: None, "reset")])
def test_an_object_without_the_interface_gets_an_error_naming_what_is_missing(seed_params, obj, missing):
    for run in (lambda: simulate(seed_params, obj, (0.01, 0, 0, 0), 0.1),
                lambda: simulate_batch(seed_params, obj, np.zeros((2, 4)), 0.1)):
        with pytest.raises(ControllerInterfaceError, match=f"lacks {missing}"):
            run()


def test_a_controller_returning_garbage_gets_a_clear_error(seed_params):
    class Bad:
        def reset(self, *a):
            pass

        def __call__(self, t, q, qd):
            return "torque please"

    with pytest.raises(InputErrorType, match="must return a Command"):
        simulate(seed_params, Bad(), (0.01, 0, 0, 0), 0.1)


from atlas_balance.errors import InputError as InputErrorType  # noqa: E402


def test_built_in_controllers_pickle_and_run_after(seed_params):
    """What a worker process gets: the unpickled controller (gains, model, compiled law) runs
    the same closed loop, number for number, after the original ran a different one."""
    x0 = (0.05, 0.0, 0.0, 0.0)
    for name in names(balance=None):
        c = make_controller(name, seed_params, **({"lam": 3.0} if name.startswith("sliding") else {}))
        ref = simulate(seed_params, c, x0, 1.0)
        d = pickle.loads(pickle.dumps(c))
        simulate(seed_params, c, (-0.02, 0.1, 0.0, 0.3), 0.5)  # the original moves on
        got = simulate(seed_params, d, x0, 1.0)
        assert got.status == ref.status, name
        np.testing.assert_array_equal(got.q, ref.q)
        np.testing.assert_array_equal(got.tau2, ref.tau2)
        assert got.controller == ref.controller


def test_the_ankle_command_reaches_the_plant_only_when_the_ankle_is_actuated(seed_params):
    """Command.ankle is the stance ankle's servo (joint 1): ignored with the note's passive
    ankle (ankle_tau_max = 0, default), applied when the plant has ankle torque; an ankle PD
    then holds a small lean that the robot with the waist PD alone falls from."""

    class AnklePD:
        def reset(self, *a):
            pass

        def __call__(self, t, q, qd):
            return Command(0.0, 0.0, 0.0, 100.0, 10.0, ankle=JointCommand(0.0, 0.0, 0.0, 200.0, 40.0))

    passive = simulate(seed_params, AnklePD(), (0.02, 0, 0, 0), 4.0)
    actuated = simulate(seed_params, AnklePD(), (0.02, 0, 0, 0), 4.0, ankle_tau_max=50.0)
    assert passive.status == "fell"
    assert actuated.status == "balanced"
    assert np.max(np.abs(actuated.setpoints["ankle_kp"])) == 200.0
