"""Batch simulation: many initial states through the one compiled closed loop.

:func:`simulate_batch` runs ``simulation.kernels.run_one`` (the same loop :func:`simulate`
uses, so the same control rate, physics step, limits and statuses) for every row of
``x0`` without recording trajectories, and returns per-run status, final state and summary
metrics in a :class:`BatchResult`.

Execution (results are bit-identical whichever way a batch runs; each run is independent and
run ``i`` draws its sensor noise from seed ``seed + i``):

* ``workers=1`` (default): this process, numba with one thread;
* ``workers=N > 1``: N local processes (``concurrent.futures.ProcessPoolExecutor``, spawn),
  each running numba with one thread over its chunks;
* ``dask_scheduler="tcp://host:port"``: chunks are mapped on an existing Dask cluster
  (optional extra ``atlas-balance[dask]``).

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

from ..controllers.base import Controller
from ..model.params import AcrobotParams
from . import kernels as SK
from .kernels import STATUS_NAMES
from .simulate import SimulationError, SimulationOptions, _check_duration

DEFAULT_CHUNK = 1024
_STATUS_ARRAY = np.array(STATUS_NAMES)


@dataclass
class BatchResult:
    """Per-run outcome of :func:`simulate_batch` (arrays of length n_runs).

    status: str names from STATUS_NAMES; status_code: int8 index into STATUS_NAMES;
    final_state (N, 4) (q1, q2, q1_dot, q2_dot) at the end of each run [rad, rad/s];
    settle_time, reach_time [s] (NaN where undefined); max_abs_q2 [rad]; max_abs_tau2 [N m];
    success: status == "balanced".  state_steps: physics steps integrated over all runs;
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
    duration: float = math.nan
    workers: int = 1
    backend: str = "local"
    options: dict = field(default_factory=dict)
    trajectories: dict = field(default_factory=dict)  # run index -> SimulationResult (``keep``)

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
    lying = np.abs(x[:, 0]) >= math.pi / 2
    if lying.any():
        i = int(np.flatnonzero(lying)[0])
        raise SimulationError(f"initial q1={x[i, 0]!r} (x0[{i}]) must satisfy |q1| < pi/2")
    return np.ascontiguousarray(x)


def _check_int(name, v, low):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
        raise SimulationError(f"{name}={v!r} must be a whole number >= {low}")
    return int(v)


# ---------------------------------------------------------------- chunk worker


def _set_threads(n: int) -> None:
    import numba

    n = max(1, min(int(n), numba.config.NUMBA_NUM_THREADS))
    if numba.get_num_threads() != n:
        numba.set_num_threads(n)


def run_chunk(task: tuple) -> tuple:
    """Run one chunk: task = (start, kind, cm, gains, plant, so, sensor, x0, n_steps, seed,
    threads). Returns (start, final (n, 4), results (n, N_RES)). Top-level and picklable, so
    local processes and Dask workers run exactly this."""
    start, kind, cm, gains, plant, so, sensor, x0, n_steps, seed, threads = task
    n = x0.shape[0]
    final = np.empty((n, 4))
    results = np.empty((n, SK.N_RES))
    x0 = np.ascontiguousarray(x0, dtype=np.float64)
    if threads <= 1:
        SK.run_batch_serial(kind, cm, gains, plant, so, sensor, x0, n_steps, seed + start, final, results)
    else:
        import numba

        _set_threads(threads)
        with numba.parallel_chunksize(1):  # dynamic-ish scheduling: runs end at different times
            SK.run_batch(kind, cm, gains, plant, so, sensor, x0, n_steps, seed + start, final, results)
    return start, final, results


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
    controller: Controller,
    x0,
    duration: float,
    options: SimulationOptions | None = None,
    plant_params: AcrobotParams | None = None,
    *,
    workers: int = 1,
    dask_scheduler: str | None = None,
    chunk_size: int | None = None,
    progress=None,
    seed: int | None = None,
    keep=None,
) -> BatchResult:
    """Simulate every initial state of ``x0`` (shape (N, 4): q1, q2, q1_dot, q2_dot) for
    ``duration`` seconds, with the semantics of :func:`simulate` (same options, same kernel).

    ``plant_params`` is the plant when it differs from the controller's model (default
    ``params``).  ``seed`` (default ``options.seed``): run i uses noise seed ``seed + i``, so
    run i equals ``simulate(..., x0[i], ..., options with seed=seed + i)``.
    ``workers``: 1 = this process; N > 1 = N local processes.  ``dask_scheduler``: address of
    an existing Dask scheduler to map the chunks on.  ``chunk_size``: states per chunk
    (default 1024, smaller when that would leave workers idle).  ``progress``: see
    :func:`_progress_callback`.  No trajectories are kept unless asked: ``keep`` = run indices
    whose recorded :class:`SimulationResult` (from :func:`simulate`, the same kernel) goes into
    ``result.trajectories``.
    """
    if options is None:
        options = SimulationOptions()
    if not isinstance(options, SimulationOptions):
        raise SimulationError(f"options={options!r} must be a SimulationOptions")
    if options.integrator != "rk4":
        raise SimulationError(f"integrator={options.integrator!r}: simulate_batch runs the compiled rk4 loop only")
    x = _check_states(x0)
    duration = _check_duration(duration)
    workers = _check_int("workers", workers, 1)
    n_steps = int(round(duration * options.control_rate))
    if n_steps < 1:
        raise SimulationError(f"duration={duration!r} is shorter than one control period")
    seed = int(options.seed if seed is None else _check_int("seed", seed, 0))
    n = x.shape[0]
    if chunk_size is None:
        chunk = DEFAULT_CHUNK
        if workers > 1 or dask_scheduler:
            chunk = max(64, min(DEFAULT_CHUNK, -(-n // (4 * max(workers, 2)))))
        if progress not in (None, False):  # about 50 updates of the bar
            chunk = max(256, min(chunk, -(-n // 50)))
    else:
        chunk = _check_int("chunk_size", chunk_size, 1)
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
    common = (
        int(controller.kind), np.ascontiguousarray(controller.model_vector, dtype=np.float64),
        np.ascontiguousarray(controller.gain_vector, dtype=np.float64),
        options.plant(plant_p), options.option_vector(), options.sensor_vector(),
    )
    starts = list(range(0, n, chunk))

    def tasks(threads):
        for s in starts:
            yield (s, *common, x[s:s + chunk], n_steps, seed, threads)

    final = np.empty((n, 4))
    res = np.empty((n, SK.N_RES))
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
            _run_dask(dask_scheduler, tasks(1), collect)
        elif workers > 1 and len(starts) > 1:
            backend = "processes"
            _run_processes(workers, tasks(1), collect)
        else:
            for task in tasks(1):
                collect(run_chunk(task))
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
        success=code == SK.STATUS_BALANCED,
        n_runs=int(final.shape[0]),
        state_steps=state_steps,
        elapsed=elapsed,
        state_steps_per_second=state_steps / elapsed if elapsed > 0 else math.inf,
        control_steps=ctrl_steps,
        end_time=res[:, 6].copy(),
        duration=duration,
        workers=workers,
        backend=backend,
        options=options.to_dict(),
    )


_POOLS: dict = {}


def _pool(workers):
    """A process pool of ``workers`` spawned processes, kept for later batches (starting a
    process and loading the compiled kernels costs about a second)."""
    import atexit
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ex = _POOLS.get(workers)
    if ex is None:
        ctx = mp.get_context("spawn")  # numba's thread pool is not fork-safe
        ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
        if not _POOLS:
            atexit.register(shutdown_pools)
        _POOLS[workers] = ex
    return ex


def shutdown_pools() -> None:
    """Stop the local worker processes kept by :func:`simulate_batch`."""
    while _POOLS:
        _, ex = _POOLS.popitem()
        ex.shutdown(wait=True, cancel_futures=True)


def _run_processes(workers, tasks, collect) -> None:
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    ex = _pool(workers)
    futures = [ex.submit(run_chunk, t) for t in tasks]
    try:
        for fut in as_completed(futures):
            collect(fut.result())
    except BrokenProcessPool:
        _POOLS.pop(workers, None)
        raise SimulationError(
            f"a local worker process died (workers={workers}); run with workers=1 to see why"
        ) from None
    except BaseException:
        for f in futures:
            f.cancel()
        raise


class DaskUnavailable(SimulationError):
    """The Dask extra is missing or the scheduler cannot be reached."""


def _probe(address: str, timeout: float) -> None:
    """Fail fast on a TCP address nothing listens on (refused, unroutable, unknown host)."""
    import socket

    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme not in ("tcp", "tls"):
        return
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit():
        raise DaskUnavailable(f"dask scheduler address {address!r} must look like tcp://HOST:PORT")
    host = host.strip("[]")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise DaskUnavailable(f"cannot reach the Dask scheduler at {address!r} within {timeout:g} s ({why})") from None


def connect_dask(address: str, timeout: float = 5.0):
    """A ``distributed.Client`` for ``address`` or a :class:`DaskUnavailable` naming why."""
    try:
        import distributed
    except ImportError:
        raise DaskUnavailable("--dask-scheduler needs the Dask extra: pip install 'atlas-balance[dask]'") from None
    if not isinstance(address, str) or not address.strip():
        raise DaskUnavailable(f"dask scheduler address {address!r} is empty")
    address = address.strip()
    _probe(address, timeout)
    made = []

    class _Client(distributed.Client):
        def __init__(self, *a, **k):
            made.append(self)
            super().__init__(*a, **k)

    try:
        return _Client(address, timeout=f"{timeout}s", set_as_default=False)
    except Exception as exc:
        for c in made:  # a half-built client would try (and fail, noisily) to close at exit
            try:
                c.status = "closed"
            except Exception:
                pass
        raise DaskUnavailable(
            f"cannot connect to a Dask scheduler at {address!r} within {timeout:g} s ({type(exc).__name__})"
        ) from None


def _run_dask(address, tasks, collect) -> None:
    own = not hasattr(address, "submit")
    client = connect_dask(address) if own else address
    try:
        futures = client.map(run_chunk, list(tasks), pure=False)
        try:
            for fut in futures:  # in order; the cluster runs them concurrently meanwhile
                collect(fut.result())
        except BaseException:
            client.cancel(futures)
            raise
    finally:
        if own:
            client.close()

