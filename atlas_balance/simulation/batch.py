"""Batch simulation: many initial states through the loops :func:`simulate` uses.

:func:`simulate_batch` runs every row of ``x0`` without recording trajectories — a compiled
controller in ``simulation.kernels`` (run_lanes/run_one), any other controller object in the
Python loop (``simulation.loop``), so the same control rate, physics step, limits and statuses
as :func:`simulate` — and returns per-run status, final state and summary metrics in a
:class:`BatchResult`.

Execution (results are bit-identical whichever way a batch runs; each run is independent and
run ``i`` draws its sensor noise from seed ``seed + i``):

* ``workers=1`` (default): this process, numba with one thread;
* ``workers=N > 1``: N local processes (``concurrent.futures.ProcessPoolExecutor``, spawn),
  each running numba with one thread over its chunks;
* ``dask_scheduler="tcp://host:port"``: chunks are mapped on an existing Dask cluster
  (optional extra ``atlas-balance[dask]``).

(executors: :mod:`.executors`). A compiled controller travels to workers as the import paths of
its law and its model and gains vectors; any other controller object is pickled, and one that
cannot be pickled is refused before any work with a message saying so.

Work is done in chunks of ``chunk_size`` states, so memory stays bounded: per run only the
final state and eight summary numbers are kept (about 150 bytes with the status strings).

Units of work: a *state-step* is one physics (RK4) step of one state; a *control step* is one
control period of one state (``n_sub`` state-steps).  Runs stop at their first terminal status
(fell, joint limit, diverged), so ``state_steps`` counts only the steps actually integrated.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .. import rules
from ..controllers.base import check_controller, compiled_kernel
from ..controllers.kernels import KernelLaw
from ..model.params import AcrobotParams
from . import kernels as SK
from . import status as ST
from .executors import run_dask, run_local, run_processes
from .loop import run_python
from .status import STATUS_NAMES
from .simulate import SimulationError, SimulationOptions, _check_duration, control_steps, with_overrides

DEFAULT_CHUNK = 1024
_STATUS_ARRAY = np.array(STATUS_NAMES)


@dataclass
class BatchResult:
    """Per-run outcome of :func:`simulate_batch` (arrays of length n_runs).

    status: str names from STATUS_NAMES; status_code: int8 index into STATUS_NAMES;
    final_state (N, 4) (q1, q2, q1_dot, q2_dot) at the end of each run [rad, rad/s];
    settle_time, reach_time [s] (NaN where undefined); max_abs_q2 [rad]; max_abs_tau2 [N m];
    success: status == "balanced" (= ``settled``); ``upright``: the run stayed upright within its
    limits (balanced or unsettled).  state_steps: physics steps integrated over all runs;
    control_steps: control periods over all runs; elapsed: wall time [s].
    """

    status: np.ndarray
    status_code: np.ndarray
    final_state: np.ndarray
    settle_time: np.ndarray
    reach_time: np.ndarray
    max_abs_q2: np.ndarray
    max_abs_tau2: np.ndarray
    success: np.ndarray
    n_runs: int
    state_steps: int
    elapsed: float
    state_steps_per_second: float
    control_steps: int = 0
    end_time: np.ndarray | None = None
    held_commands: np.ndarray | None = None
    duration: float = math.nan
    workers: int = 1
    backend: str = "local"
    options: dict = field(default_factory=dict)
    trajectories: dict = field(default_factory=dict)  # run index -> SimulationResult (``keep``)

    @property
    def upright(self) -> np.ndarray:
        return ST.upright(self.status)

    @property
    def settled(self) -> np.ndarray:
        return self.success

    @property
    def control_steps_per_second(self) -> float:
        return self.control_steps / self.elapsed if self.elapsed > 0 else math.inf

    def counts(self) -> dict:
        return {name: int(np.count_nonzero(self.status_code == i)) for i, name in enumerate(STATUS_NAMES)}

    def summary(self) -> dict:
        n = self.n_runs
        ok = int(np.count_nonzero(self.success))
        return {
            "n_runs": n,
            "counts": self.counts(),
            "n_success": ok,
            "held_commands": int(self.held_commands.sum()) if self.held_commands is not None else 0,
            "success_fraction": ok / n if n else math.nan,
            "duration": self.duration,
            "state_steps": int(self.state_steps),
            "control_steps": int(self.control_steps),
            "elapsed": float(self.elapsed),
            "state_steps_per_second": float(self.state_steps_per_second),
            "control_steps_per_second": float(self.control_steps_per_second),
            "state_step": "one physics (RK4) step of one state",
            "workers": self.workers,
            "backend": self.backend,
        }


# ---------------------------------------------------------------- input checks


def _check_states(x0) -> np.ndarray:
    try:
        x = np.array(x0, dtype=np.float64)
    except (TypeError, ValueError):
        raise SimulationError("x0 must be an array of shape (N, 4) of numbers") from None
    if x.ndim == 1 and x.shape == (4,):
        x = x.reshape(1, 4)
    if x.ndim != 2 or x.shape[1] != 4:
        raise SimulationError(f"x0 has shape {x.shape}; it must be (N, 4) (q1, q2, q1_dot, q2_dot)")
    bad = ~np.isfinite(x).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise SimulationError(f"initial state x0[{i}]={x[i].tolist()!r} is not finite")
    lying = ~rules.LEAN.holds(x[:, 0])
    if lying.any():
        i = int(np.flatnonzero(lying)[0])
        rules.LEAN(float(x[i, 0]), f"initial q1 of x0[{i}]", SimulationError)
    return np.ascontiguousarray(x)


# ---------------------------------------------------------------- chunk worker


def _set_threads(n: int) -> None:
    import numba

    n = max(1, min(int(n), numba.config.NUMBA_NUM_THREADS))
    if numba.get_num_threads() != n:
        numba.set_num_threads(n)


@dataclass(frozen=True)
class ChunkTask:
    """One chunk of a batch: rows ``x0`` starting at run index ``start``. ``controller`` is a
    :class:`KernelLaw` (compiled: then ``cm`` and ``gains`` are its vectors) or a controller
    object (Python loop). Picklable, so local processes and Dask workers run exactly this."""

    start: int
    controller: object
    cm: np.ndarray | None
    gains: np.ndarray | None
    plant: np.ndarray
    so: np.ndarray
    sensor: np.ndarray
    x0: np.ndarray
    n_steps: int
    seed: int
    threads: int = 1


def run_chunk(task: ChunkTask) -> tuple:
    """Run one chunk; returns (start, final (n, 4), results (n, N_RES))."""
    n = task.x0.shape[0]
    final = np.empty((n, 4))
    results = np.empty((n, ST.N_RES))
    x0 = np.ascontiguousarray(task.x0, dtype=np.float64)
    seed = task.seed + task.start
    if not isinstance(task.controller, KernelLaw):
        _run_python_chunk(task.controller, task, x0, seed, final, results)
        return task.start, final, results
    step, reset = task.controller.functions
    args = (step, reset, task.cm, task.gains, task.plant, task.so, task.sensor, x0, task.n_steps, seed, final, results)
    if task.threads <= 1:
        SK.run_batch_serial(*args)
    else:
        import numba

        _set_threads(task.threads)
        with numba.parallel_chunksize(1):  # dynamic-ish scheduling: runs end at different times
            SK.run_batch(*args)
    return task.start, final, results


def _run_python_chunk(controller, task, x0, seed, final, results) -> None:
    dummy_t, dummy_x, dummy_o = np.zeros(1), np.zeros((1, 4)), np.zeros((1, 1))
    for i in range(x0.shape[0]):
        s = x0[i].copy()
        run_python(controller, task.plant, task.so, task.sensor, s, 0.0, task.n_steps, 0, dummy_t, dummy_x,
                   dummy_t, dummy_o, seed + i, results[i])
        final[i] = s


def _check_picklable(controller, where: str) -> None:
    import pickle

    try:
        pickle.dumps(controller)
    except Exception as exc:  # pickle raises several types (PicklingError, TypeError, AttributeError)
        raise SimulationError(
            f"controller {controller!r} cannot be sent to {where}: it cannot be pickled ({type(exc).__name__}: "
            f"{exc}); define its class at module level with picklable attributes, or run with workers=1"
        ) from None


def _worker_init() -> None:
    _set_threads(1)


# ---------------------------------------------------------------- progress


def _progress_callback(progress, total):
    """progress: None/False (none), True (bar on stderr if it is a terminal), a callable
    f(done, total), or an object with update(done, total) / close()."""
    if progress is None or progress is False:
        return None, None
    if progress is True:
        from ..progress import ProgressBar

        bar = ProgressBar(total, label="runs")
        return bar.update, bar.close
    if hasattr(progress, "update"):
        return (lambda d, t: progress.update(d, t)), getattr(progress, "close", None)
    if callable(progress):
        return progress, None
    raise SimulationError(f"progress={progress!r} must be None, a bool, a callable or a progress bar")


# ---------------------------------------------------------------- entry point


def simulate_batch(
    params: AcrobotParams,
    controller,
    x0,
    duration: float,
    options: SimulationOptions | None = None,
    plant_params: AcrobotParams | None = None,
    *,
    workers: int = 1,
    dask_scheduler: str | None = None,
    chunk_size: int | None = None,
    progress=None,
    keep=None,
    **option_overrides,
) -> BatchResult:
    """Simulate every initial state of ``x0`` (shape (N, 4): q1, q2, q1_dot, q2_dot) for
    ``duration`` seconds, with the semantics of :func:`simulate` (same options, same loops):
    ``controller`` is any object with the controller interface.

    ``plant_params`` is the plant when it differs from the controller's model (default
    ``params``).  Run i uses noise seed ``options.seed + i``, so it equals
    ``simulate(..., x0[i], ..., options with seed=options.seed + i)``.
    ``workers``: 1 = this process; N > 1 = N local processes.  ``dask_scheduler``: address of
    an existing Dask scheduler to map the chunks on.  ``chunk_size``: states per chunk
    (default 1024, smaller when that would leave workers idle).  ``progress``: see
    :func:`_progress_callback`.  No trajectories are kept unless asked: ``keep`` = run indices
    whose recorded :class:`SimulationResult` (from :func:`simulate`, the same kernel) goes into
    ``result.trajectories``. Options are a :class:`SimulationOptions` or keyword overrides of its
    fields, as :func:`simulate` takes them.
    """
    options = with_overrides(options, option_overrides)
    if options.integrator != "rk4":
        raise SimulationError(f"integrator={options.integrator!r}: simulate_batch runs the compiled rk4 loop only")
    check_controller(controller)
    x = _check_states(x0)
    duration = _check_duration(duration)
    workers = rules.WORKERS(workers, "workers", SimulationError)
    n_steps = control_steps(duration, options, recorded=keep is not None)  # kept runs are recorded
    seed = int(options.seed)  # run i uses seed + i (SimulationOptions keeps seed <= 2**62: a 64-bit integer)
    n = x.shape[0]
    if chunk_size is None:
        chunk = DEFAULT_CHUNK
        if workers > 1 or dask_scheduler:
            chunk = max(64, min(DEFAULT_CHUNK, -(-n // (4 * max(workers, 2)))))
        if progress not in (None, False):  # about 50 updates of the bar
            chunk = max(256, min(chunk, -(-n // 50)))
    else:
        chunk = rules.whole_in(1)(chunk_size, "chunk_size", SimulationError)
    keep_idx = []
    if keep is not None:
        try:
            keep_idx = [int(i) for i in np.atleast_1d(np.asarray(keep, dtype=np.int64))]
        except (TypeError, ValueError):
            raise SimulationError(f"keep={keep!r} must be run indices") from None
        for i in keep_idx:
            if not -n <= i < n:
                raise SimulationError(f"keep index {i} is outside 0..{n - 1}")
        keep_idx = [i % n for i in keep_idx]
    plant_p = plant_params or params
    kernel = compiled_kernel(controller)
    if kernel is not None:
        law, cm, gains = kernel
        who, cm, gains = law, np.ascontiguousarray(cm, dtype=np.float64), np.ascontiguousarray(gains, dtype=np.float64)
    else:
        who, cm, gains = controller, None, None
        if dask_scheduler:
            _check_picklable(controller, "Dask workers")
        elif workers > 1:
            _check_picklable(controller, f"{workers} worker processes")
    plant, so, sensor = options.plant(plant_p), options.option_vector(), options.sensor_vector()
    starts = list(range(0, n, chunk))

    def tasks(threads):
        for s in starts:
            yield ChunkTask(s, who, cm, gains, plant, so, sensor, x[s:s + chunk], n_steps, seed, threads)

    final = np.empty((n, 4))
    res = np.empty((n, ST.N_RES))
    update, close = _progress_callback(progress, n)
    done = 0

    def collect(out):
        nonlocal done
        s, f, r = out
        final[s:s + f.shape[0]] = f
        res[s:s + f.shape[0]] = r
        done += f.shape[0]
        if update is not None:
            update(done, n)

    backend = "local"
    t0 = time.perf_counter()
    try:
        if dask_scheduler:
            backend = "dask"
            run_dask(run_chunk, dask_scheduler, tasks(1), collect)
        elif workers > 1 and len(starts) > 1:
            backend = "processes"
            run_processes(run_chunk, workers, tasks(1), collect, initializer=_worker_init)
        else:
            run_local(run_chunk, tasks(1), collect)
    finally:
        if close is not None:
            close()
    elapsed = time.perf_counter() - t0
    out = _assemble(final, res, options, duration, elapsed, workers, backend)
    if keep is not None:
        from dataclasses import replace

        from .simulate import simulate

        for i in keep_idx:
            out.trajectories[i] = simulate(params, controller, x[i], duration,
                                           replace(options, seed=seed + i), plant_params)
    return out


def _assemble(final, res, options, duration, elapsed, workers, backend) -> BatchResult:
    code = res[:, 0].astype(np.int8)
    ctrl_steps = int(res[:, 1].sum())
    state_steps = ctrl_steps * options.n_sub
    return BatchResult(
        status=_STATUS_ARRAY[code],
        status_code=code,
        final_state=final,
        settle_time=res[:, 2].copy(),
        reach_time=res[:, 5].copy(),
        max_abs_q2=res[:, 3].copy(),
        max_abs_tau2=res[:, 4].copy(),
        success=code == ST.STATUS_BALANCED,
        n_runs=int(final.shape[0]),
        state_steps=state_steps,
        elapsed=elapsed,
        state_steps_per_second=state_steps / elapsed if elapsed > 0 else math.inf,
        control_steps=ctrl_steps,
        end_time=res[:, ST.R_T_END].copy(),
        held_commands=res[:, ST.R_HELD].astype(np.int64),
        duration=duration,
        workers=workers,
        backend=backend,
        options=options.to_dict(),
    )


