"""The lane kernel of the batch simulator (simulation.kernels.run_lanes) equals run_one bit for
bit, with lanes refilled as runs end at different times and with measurement delay, and
run_batch takes it only where it applies."""

from __future__ import annotations

import re

import numba
import numpy as np
import pytest

from atlas_balance import SimulationOptions, make_controller
from atlas_balance.controllers import names
from atlas_balance.model import kernels as MK
from atlas_balance.simulation import kernels as SK


def _kernel(ctrl):
    """(step, reset, cm, gains): the compiled law's arguments of the loops."""
    law, cm, gains = ctrl.kernel
    return (*law.functions, cm, gains)


def _looped_run_one(ctrl, plant, so, sensor, x0, n_steps, seed=0):
    final = np.empty_like(x0)
    res = np.zeros((len(x0), SK.N_RES))
    dummy_t, dummy_x, dummy_o = np.zeros(1), np.zeros((1, 4)), np.zeros((1, SK.N_OUT))
    for i in range(len(x0)):
        s = x0[i].copy()
        SK.run_one(*_kernel(ctrl), plant, so, sensor, s, 0.0, n_steps, 0,
                   dummy_t, dummy_x, dummy_t, dummy_o, seed + i, res[i])
        final[i] = s
    return final, res


def _states(n, seed=7):
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 4))
    x[:, 0] = rng.uniform(-0.08, 0.08, n)
    x[:, 1] = rng.uniform(-0.2, 0.2, n)
    x[:, 2] = rng.uniform(-0.4, 0.4, n)
    x[:, 3] = rng.uniform(-1.0, 1.0, n)
    x[0] = 0.0  # at rest upright from the start
    x[1] = (0.5, 0.0, 0.0, 0.0)  # fallen at once: ends at the first tick
    return x


def _same(a, b):
    return bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


@pytest.mark.parametrize("delay, bias", [(0.0, 0.0), (0.006, 0.0), (0.0, 0.004), (0.006, -0.003)],
                         ids=["no-delay", "delay", "bias", "delay+bias"])
@pytest.mark.parametrize("name", names(balance=None, compiled=True))
def test_lanes_bit_identical_to_run_one(seed_params, name, delay, bias):
    """41 states (not a multiple of the lane count, so the last lanes idle) whose runs end at
    different ticks (so lanes are refilled mid-run): every number equal, not just close; with a
    lean bias too (deterministic, so the lanes take it: lanes_apply)."""
    ctrl = make_controller(name, seed_params)
    opts = SimulationOptions(control_rate=500.0, tau_max=80.0, q2_limit=1.2, fall_bound=0.45, settle_hold=0.1,
                             delay=delay, lean_bias=bias)
    plant, so, sensor = opts.plant(seed_params), opts.option_vector(), opts.sensor_vector()
    assert SK.lanes_apply(sensor, plant)
    n_steps = 500
    x0 = _states(41)
    ref_final, ref_res = _looped_run_one(ctrl, plant, so, sensor, x0, n_steps)
    final, res = np.empty_like(x0), np.zeros((41, SK.N_RES))
    SK.run_lanes(*_kernel(ctrl), plant, so, sensor, x0, n_steps, final, res)
    assert _same(final, ref_final) and _same(res, ref_res)
    steps = ref_res[:, 1]
    assert len(np.unique(steps)) > 2, "runs should end at different ticks for the refill to be exercised"


def test_the_lanes_apply_the_bias(seed_params):
    """A biased run is not the unbiased one in the lanes (the bit-identity above is not two loops
    both ignoring it): sliding-pd drives the measured lean, so its runs end elsewhere."""
    ctrl = make_controller("sliding-pd", seed_params)
    x0 = _states(20)
    finals = []
    for bias in (0.0, 0.004):
        opts = SimulationOptions(lean_bias=bias)
        final, res = np.empty_like(x0), np.zeros((20, SK.N_RES))
        SK.run_lanes(*_kernel(ctrl), opts.plant(seed_params), opts.option_vector(), opts.sensor_vector(), x0, 300,
                     final, res)
        finals.append(final)
    assert not np.array_equal(finals[0][2:], finals[1][2:])


def _check_batch_kernel(kernel, seed_params):
    ctrl = make_controller("sliding-pd", seed_params)
    x0 = _states(300)
    for opts in (SimulationOptions(), SimulationOptions(coulomb=0.5, viscous=0.3),
                 SimulationOptions(delay=0.003), SimulationOptions(angle_noise=1e-4, seed=3),
                 SimulationOptions(lean_bias=-0.002, delay=0.002), SimulationOptions(lean_bias=0.002, rate_noise=1e-3)):
        plant, so, sensor = opts.plant(seed_params), opts.option_vector(), opts.sensor_vector()
        uses_lanes = SK.lanes_apply(sensor, plant)
        assert uses_lanes == (opts.coulomb == 0 and opts.angle_noise == 0 and opts.rate_noise == 0)
        ref_final, ref_res = _looped_run_one(ctrl, plant, so, sensor, x0, 300, seed=4)
        final, res = np.empty_like(x0), np.zeros((300, SK.N_RES))
        kernel(*_kernel(ctrl), plant, so, sensor, x0, 300, 4, final, res)
        assert _same(final, ref_final) and _same(res, ref_res), (kernel.__name__, opts)


def test_run_batch_serial_paths(seed_params):
    """run_batch_serial (blocks of lanes: what every batch runs) gives run_one's answers on the
    lane path (also with delay) and on the fallback (noise, Coulomb friction)."""
    _check_batch_kernel(SK.run_batch_serial, seed_params)


@pytest.mark.slow  # compiles numba's parallel run_batch, which no batch path calls: ~15 s cold
def test_run_batch_threaded_paths(seed_params):
    """run_batch (numba threads over the blocks) gives the same answers, and is cacheable."""
    _check_batch_kernel(SK.run_batch, seed_params)
    _check_cacheable("run_batch")


def test_rk4_on_scalars_equals_general_step(seed_params):
    """The lane loop's call (scalars, literal coulomb = 0) is the general step exactly."""
    plant = MK.plant_vector(seed_params, tau_max=100.0, viscous=0.4)
    rng = np.random.default_rng(5)
    for _ in range(50):
        x = rng.uniform(-1, 1, 4)
        cmd = MK.command_vector(*rng.uniform(-50, 50, 5))
        s = x.copy()
        tau = MK.rk4_step(plant, cmd, s, 2.5e-4)
        got = MK.rk4_scalar(*plant, *cmd, *x, 2.5e-4)
        assert got == (*s, tau)


@pytest.mark.slow  # compiles run_lanes afresh (no cache: its LLVM IR is inspected), ~10 s
def test_lane_loop_is_vectorised(seed_params):
    """The reason run_lanes exists: its physics loop compiles to SIMD arithmetic on doubles.
    (A libm call or a branch left in rk4_scalar would silently make it scalar again.)"""
    ctrl = make_controller("sliding-pd", seed_params)
    opts = SimulationOptions()
    x0 = _states(4)
    final, res = np.empty_like(x0), np.zeros((4, SK.N_RES))
    args = (*_kernel(ctrl), opts.plant(seed_params), opts.option_vector(),
            opts.sensor_vector(), x0, 10, final, res)
    fresh = numba.njit(SK.run_lanes.py_func, error_model="numpy")  # cached code cannot be inspected
    fresh(*args)
    ir = "\n".join(fresh.inspect_llvm().values())
    assert re.search(r"fdiv[^\n]*<\d+ x double>", ir), "no vector division of doubles in run_lanes"


_CACHE_CHILD = r"""
import warnings
import numpy as np
from numba.core.errors import NumbaWarning
warnings.simplefilter("error", NumbaWarning)
from atlas_balance import AcrobotParams, SimulationOptions, make_controller
from atlas_balance.simulation import kernels as SK
p = AcrobotParams.seed_example()
c = make_controller("sliding-pd", p)
o = SimulationOptions()
x0 = np.zeros((40, 4)); x0[:, 0] = np.linspace(-0.02, 0.02, 40)
law, cm, gains = c.kernel
for kernel in (getattr(SK, name) for name in KERNELS):
    final, res = np.empty_like(x0), np.zeros((40, SK.N_RES))
    kernel(*law.functions, cm, gains, o.plant(p), o.option_vector(), o.sensor_vector(), x0, 20, 0, final, res)
"""


def _check_cacheable(*kernels):
    import subprocess
    import sys

    child = f"KERNELS = {kernels!r}\n" + _CACHE_CHILD
    p = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]


def test_batch_kernels_are_cacheable():
    """numba must be able to cache the batch kernel (a kernel that reads a dynamic global, such
    as numba.get_num_threads(), silently recompiles in every process and worker)."""
    _check_cacheable("run_batch_serial")
