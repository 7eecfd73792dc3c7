"""Where the chunks of a batch run: this process, local worker processes, or a Dask cluster.

Each executor takes an iterable of picklable tasks and a ``collect(result)`` callback and runs
:func:`~.batch.run_chunk` on every task; results are identical whichever executor runs them.
"""

from __future__ import annotations

from .simulate import SimulationError


def run_local(run_chunk, tasks, collect) -> None:
    for task in tasks:
        collect(run_chunk(task))


_POOLS: dict = {}


def _start_worker(initializer) -> None:
    """In each worker: Ctrl-C (sent to the whole terminal process group) is the parent's to
    handle, which then stops the workers; then the caller's initializer."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer()


def _pool(workers, initializer):
    """A process pool of ``workers`` spawned processes, kept for later batches (starting a
    process and loading the compiled kernels costs about a second)."""
    import atexit
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ex = _POOLS.get(workers)
    if ex is None:
        ctx = mp.get_context("spawn")  # numba's thread pool is not fork-safe
        ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_start_worker,
                                 initargs=(initializer,))
        if not _POOLS:
            atexit.register(shutdown_pools)
        _POOLS[workers] = ex
    return ex


def _terminate_pool(ex, timeout: float = 5.0) -> None:
    """Stop a pool now: cancel what is queued, terminate the workers mid-chunk (SIGTERM, then
    SIGKILL after ``timeout``), and wait for them, so none outlives the caller (an orphaned
    worker would keep computing and hold the caller's stdout open)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    for p in procs:
        try:
            p.terminate()
        except Exception:  # already gone
            pass
    try:
        ex.shutdown(wait=False, cancel_futures=True)
    except Exception:
        pass
    for p in procs:
        try:
            p.join(timeout)
            if p.is_alive():
                p.kill()
                p.join(timeout)
        except Exception:
            pass


def shutdown_pools(now: bool = False) -> None:
    """Stop the local worker processes kept by :func:`simulate_batch` (``now``: terminate them
    mid-work, as on an interrupt)."""
    while _POOLS:
        _, ex = _POOLS.popitem()
        if now:
            _terminate_pool(ex)
        else:
            ex.shutdown(wait=True, cancel_futures=True)


def run_processes(run_chunk, workers, tasks, collect, initializer=None) -> None:
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    ex = _pool(workers, initializer)
    futures = [ex.submit(run_chunk, t) for t in tasks]
    try:
        for fut in as_completed(futures):
            collect(fut.result())
    except BrokenProcessPool:
        _terminate_pool(_POOLS.pop(workers, ex))
        raise SimulationError(
            f"a local worker process died (workers={workers}); run with workers=1 to see why"
        ) from None
    except BaseException as exc:
        for f in futures:
            f.cancel()
        if isinstance(exc, KeyboardInterrupt):  # Ctrl-C or SIGTERM: stop the workers mid-chunk
            _terminate_pool(_POOLS.pop(workers, ex))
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


def run_dask(run_chunk, address, tasks, collect) -> None:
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

