"""Caps on what one call may allocate, checked where the library functions start (so library
users get them too, not only the command line) and before any array is allocated.

The machine this is planned for has 24 GB shared by a few processes (local workers, other
jobs), so no single call may plan for more than about 2 GB. Each cap is stated with the memory
it implies, measured on the package's own code (tracemalloc peak per unit, rounded up):

=======================  =======================  ==============  ===========================
what                     cap                      bytes per unit  memory at the cap
=======================  =======================  ==============  ===========================
recorded run             5e6 control steps        400             2 GB (run, copies, NPZ/CSV)
batch run (not kept)     1e9 control steps        0               (time: days of simulation)
ROA grid or samples      4e6 states               500             2 GB (results, NPZ, map)
tuning test states       4e6 states               300             1.2 GB
tuning search            5e8 states x candidates  1               0.5 GB (per-candidate maps)
robustness study         1e7 state-runs           150             1.5 GB (per-run lists, JSON)
local worker processes   4 per CPU, at least 8    170 MB          1.4 GB on a 2-CPU machine
physical-limit NLP       1e4 intervals, 1e5 RK4   -               (the NLP and IPOPT grow
                         steps                                     with both, a node per RK4
                                                                   step; default 345, 1650)
=======================  =======================  ==============  ===========================

A *recorded* run (:func:`~atlas_balance.simulation.simulate`) keeps every control step (time,
state, torque, the controller's internals and set-points: about 400 bytes with the result's
copies and the file writer's), so 5e6 steps is 5000 s at 1 kHz. A batch run keeps nothing per
step; its cap only keeps the step count a machine integer and the wait finite.
"""

from __future__ import annotations

from .errors import InputError


class SizeError(InputError):
    """A request that would allocate more than the package allows in one call."""


MAX_RECORDED_STEPS = 5_000_000
BYTES_PER_RECORDED_STEP = 400
MAX_RUN_STEPS = 1_000_000_000
MAX_GRID_POINTS = 4_000_000
BYTES_PER_GRID_POINT = 500
MAX_TUNE_STATES = 4_000_000
BYTES_PER_TUNE_STATE = 300
MAX_TUNE_EVALUATIONS = 500_000_000  # test states x candidates (one byte each)
MAX_ROBUSTNESS_RUNS = 10_000_000
BYTES_PER_ROBUSTNESS_RUN = 150
MAX_NLP_INTERVALS = 10_000
MAX_NLP_STEPS = 100_000
BYTES_PER_WORKER = 170_000_000  # resident size of a spawned worker with the compiled kernels


def max_workers() -> int:
    """Local worker processes one batch may start: 4 per CPU, at least 8 (each is a spawned
    Python with numba and the kernels loaded; more than the CPUs only share them)."""
    import os

    return max(8, 4 * (os.cpu_count() or 1))


def memory(nbytes: float) -> str:
    """A size for a message: 1.4 GB, 170 MB."""
    return f"{nbytes / 1e9:.2g} GB" if nbytes >= 1e8 else f"{nbytes / 1e6:.2g} MB"


def count(n) -> str:
    """A count for a message: 4,000,000 or 1e+10 when long."""
    n = int(n)
    return f"{n:,}" if n < 10**10 else f"{n:.3g}"


def check_size(n, limit: int, what: str, bytes_each: float = 0.0, error=SizeError, hint: str = "") -> None:
    """Raise ``error`` (an :class:`InputError`) when ``n`` exceeds ``limit``, with a message
    that says ``what`` was asked (``what`` includes the count, e.g. "a grid of 1e+10 points"),
    the limit and the memory the limit implies."""
    if n <= limit:
        return
    mem = f" (about {memory(limit * bytes_each)})" if bytes_each else ""
    raise error(f"{what} exceeds the limit of {count(limit)}{mem}{'; ' + hint if hint else ''}")
