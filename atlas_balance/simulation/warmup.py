"""Compile (or load from numba's on-disk cache) every compiled loop of the package, once.

The first run after an install compiles the loops: about a minute on 2 cores, then milliseconds
from the cache. Anything that starts many fresh processes at once — a test session whose command
line tests each start an interpreter, a pool of worker processes — pays that minute in every
process that gets there before the cache is written. :func:`compile_kernels` pays it once, up
front: the test suite calls it at session start (tests/conftest.py).

What it runs: one short closed-loop run through each path — :func:`~.kernels.run_one` (recorded,
as :func:`~.simulate.simulate` calls it), the Python loop (a plain Python controller), the batch
loops (:func:`~.kernels.run_batch_serial` with :func:`~.kernels.run_lanes`, and with run_one for
a noisy sensor) — and the status rule and command guard on their own, as the 3D Atlas and ROS 2
loops call them. The compiled laws themselves are compiled at import of
:mod:`atlas_balance.controllers`.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["compile_kernels", "installed_elsewhere", "warm_status_and_guard"]


class _Passive:
    """The smallest Python controller: no command (exercises the Python loop)."""

    def reset(self, t0, q, qd, dt):
        pass

    def __call__(self, t, q, qd):
        from ..controllers.base import Command

        return Command(0.0, 0.0, 0.0, 0.0, 0.0)


def compile_kernels() -> float:
    """Compile or load every compiled loop; returns the seconds it took."""
    from ..controllers.registry import make_controller
    from ..model.kernels import plant_vector
    from ..model.params import AcrobotParams
    from .batch import simulate_batch
    from .simulate import SimulationOptions, simulate

    t0 = time.perf_counter()
    p = AcrobotParams.seed_example()
    law = make_controller("sliding-pd", p)
    x = np.array([0.001, 0.0, 0.0, 0.0])
    simulate(p, law, x, 0.01)
    simulate(p, _Passive(), x, 0.01)
    simulate_batch(p, law, x[None, :], 0.01)
    simulate_batch(p, law, x[None, :], 0.01, SimulationOptions(angle_noise=1e-6))
    simulate(p, law, x, 0.01, SimulationOptions(estimator="kf"))  # the filter in the compiled tick
    from ..estimation import Estimated

    behind = Estimated(law, p)  # and called from Python (the 3D loop, the ROS node)
    behind.reset(0.0, x[:2], x[2:], 1e-3)
    behind(1e-3, x[:2], x[2:])
    warm_status_and_guard(SimulationOptions().option_vector(), plant_vector(p))
    return time.perf_counter() - t0


def warm_status_and_guard(so, plant) -> None:
    """Call the status rule and the command guard once on scratch data, as the loops that call
    them from Python do (the 3D Atlas loop calls it before its clock starts)."""
    from ..model.kernels import N_CMD, guard_command
    from .status import StatusTracker

    scratch = StatusTracker(so, 0.0, 0.0)
    scratch.observe(0.0, 0.0, 0.0, 0.0, 0.0)
    scratch.after_control(0, 0.0, float("nan"))
    scratch.note_torque(0.0)
    scratch.finish()
    guard_command(plant, np.zeros(N_CMD), np.zeros(N_CMD))


def installed_elsewhere():
    """When ``python`` run outside this checkout imports another copy of the package than this
    process did (a non-editable install beside a checkout), start compiling that copy's kernels in
    a subprocess and return it (``wait()`` for it); else None. Its numba caches are other files."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    here = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as cwd:
        found = subprocess.run([sys.executable, "-c", "import atlas_balance, sys; print(atlas_balance.__file__)"],
                               cwd=cwd, capture_output=True, text=True)
        if found.returncode != 0 or not found.stdout.strip():
            return None
        other = Path(found.stdout.strip().splitlines()[-1]).resolve().parent
        if other == here:
            return None
        return subprocess.Popen([sys.executable, "-c", "from atlas_balance.simulation.warmup import compile_kernels; "
                                 "compile_kernels()"], cwd=tempfile.gettempdir(),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
