"""Where the chunks of a batch run: this process, local worker processes, or a Dask cluster.

Each executor takes an iterable of picklable tasks and a ``collect(result)`` callback and runs
:func:`~.batch.run_chunk` on every task; results are identical whichever executor runs them.
"""

from __future__ import annotations

from ..rules import POSITIVE, at_most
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
    """The Dask extra is missing, the scheduler cannot be reached, or the cluster failed (lost
    its scheduler or every worker) during a sweep; the message names the address and the cause."""


DEFAULT_DASK_TIMEOUT = 5.0  # s: connecting, and how long a sweep waits without workers/scheduler
#: the rule of that timeout: a day at most
TIMEOUT = POSITIVE & at_most(86400, "s")
_POLL = 0.5  # s between checks of a running sweep


def _why(exc: BaseException) -> str:
    """'Class: message' (the class alone when there is no message)."""
    msg = str(exc).strip()
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def _split_address(address: str) -> tuple[str, str, str]:
    """(scheme, host, port) of tcp://HOST:PORT, tcp://[IPv6]:PORT or HOST:PORT."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if rest.startswith("["):  # IPv6 literal
        host, close, port = rest[1:].partition("]")
        if not close or not port.startswith(":"):
            return scheme, "", ""
        return scheme, host, port[1:]
    host, _, port = rest.rpartition(":")
    return scheme, host, port


def _probe(address: str, timeout: float) -> None:
    """Fail fast, within ``timeout``, on a TCP address nothing listens on (refused,
    unroutable, unknown host) and on a listener that is not a Dask scheduler: a scheduler
    speaks first (its handshake) on every new connection; one that accepts and stays silent
    would otherwise leave the client waiting for ever."""
    import socket
    import time

    scheme, host, port = _split_address(address)
    if scheme not in ("tcp", "tls"):
        return
    if not host or not port.isdigit():
        raise DaskUnavailable(f"dask scheduler address {address!r} must look like tcp://HOST:PORT "
                              f"(an IPv6 address in brackets: tcp://[::1]:8786)")
    t0 = time.monotonic()
    try:
        with socket.create_connection((host, int(port)), timeout=timeout) as sock:
            if scheme != "tcp":  # TLS: the client speaks first
                return
            sock.settimeout(max(0.05, timeout - (time.monotonic() - t0)))
            try:
                first = sock.recv(1)
            except socket.timeout:
                raise DaskUnavailable(
                    f"the server at {address!r} accepted the connection but sent nothing within {timeout:g} s: "
                    f"not a Dask scheduler, or a stuck one") from None
            if not first:
                raise DaskUnavailable(
                    f"the server at {address!r} closed the connection without a word: not a Dask scheduler")
    except DaskUnavailable:
        raise
    except OSError as exc:
        why = exc.strerror or _why(exc)
        raise DaskUnavailable(f"cannot reach the Dask scheduler at {address!r} within {timeout:g} s ({why})") from None


def connect_dask(address: str, timeout: float = DEFAULT_DASK_TIMEOUT):
    """A ``distributed.Client`` for ``address`` or a :class:`DaskUnavailable` naming why, in at
    most about ``timeout`` seconds in all (probe, handshake and the client's start). The client
    remembers ``timeout`` as the grace period of :func:`run_dask`'s watchdog."""
    import threading
    import time

    try:
        import distributed
    except ImportError:
        raise DaskUnavailable("--dask-scheduler needs the Dask extra: pip install 'atlas-balance[dask]'") from None
    if not isinstance(address, str) or not address.strip():
        raise DaskUnavailable(f"dask scheduler address {address!r} is empty")
    timeout = TIMEOUT(timeout, "dask timeout", DaskUnavailable)
    address = address.strip()
    t0 = time.monotonic()
    _probe(address, timeout)
    made = []

    class _Client(distributed.Client):
        def __init__(self, *a, **k):
            made.append(self)
            super().__init__(*a, **k)

    def abandon():
        for c in made:  # a half-built client would try (and fail, noisily) to close at exit
            try:
                c.status = "closed"
            except Exception:
                pass

    left = max(0.5, timeout - (time.monotonic() - t0))
    box: dict = {}

    def start():
        try:
            box["client"] = _Client(address, timeout=f"{left}s", set_as_default=False)
        except BaseException as exc:  # reported by the caller's thread
            box["error"] = exc

    th = threading.Thread(target=start, name="atlas-balance-dask-connect", daemon=True)
    th.start()
    th.join(left + 1.0)  # the client's own timeout does not bound every step of its start
    if th.is_alive() or "error" in box:
        abandon()
        why = "no answer to the handshake" if th.is_alive() else _why(box["error"])
        raise DaskUnavailable(
            f"cannot connect to a Dask scheduler at {address!r} within {timeout:g} s ({why})") from None
    client = box["client"]
    client.atlas_balance_timeout = float(timeout)
    return client


def _cluster_problem(client, wait: float) -> str | None:
    """Why the cluster cannot make progress now (no scheduler answer, no workers), or None."""
    if getattr(client, "status", "running") in ("closed", "closing"):
        return "the client was closed"
    try:
        nthreads = client.nthreads(callback_timeout=wait)
    except Exception as exc:
        return f"the scheduler does not answer ({_why(exc)})"
    if not nthreads:
        return "the cluster has no workers"
    return None


def _quietly(fn, *a, wait: float = 5.0, **k) -> None:
    """Call ``fn`` (a client clean-up) in a helper thread, for at most ``wait`` seconds, and
    ignore what it raises: cleaning up after a lost scheduler must not hang or traceback."""
    import threading

    def call():
        try:
            fn(*a, **k)
        except BaseException:
            pass

    th = threading.Thread(target=call, name="atlas-balance-dask-cleanup", daemon=True)
    th.start()
    th.join(wait)


def close_dask(client, wait: float = 5.0) -> None:
    """Close a client made by :func:`connect_dask`, bounded in time and silently (also when its
    scheduler is gone)."""
    _quietly(client.close, timeout=wait, wait=wait + 1.0)
    try:
        client.status = "closed"  # nothing left for its __del__ to try at exit
    except Exception:
        pass


def run_dask(run_chunk, address, tasks, collect, timeout: float | None = None) -> None:
    """Map the chunks on a Dask cluster (``address`` or a ``distributed.Client``) and collect
    them in order. Every wait is bounded: a watchdog checks the scheduler every half second and
    gives up with :class:`DaskUnavailable` when it has not answered, or has had no worker, for
    ``timeout`` seconds (default the client's connect timeout, else 5 s). Losing a worker while
    others remain is not a fault: the scheduler reruns its chunks elsewhere (same results)."""
    import time
    from concurrent.futures import CancelledError

    own = not hasattr(address, "submit")
    client = connect_dask(address, timeout or DEFAULT_DASK_TIMEOUT) if own else address
    grace = float(timeout or getattr(client, "atlas_balance_timeout", DEFAULT_DASK_TIMEOUT))
    where = address if own else (getattr(getattr(client, "scheduler", None), "address", None) or "the cluster")
    try:
        futures = client.map(run_chunk, list(tasks), pure=False)
        n, done = len(futures), 0
        try:
            for fut in futures:  # in order; the cluster runs them concurrently meanwhile
                healthy = time.monotonic()
                while True:
                    try:
                        out = fut.result(timeout=_POLL)
                        break
                    except TimeoutError:
                        pass
                    except (CancelledError, OSError) as exc:  # lost, cancelled, comm closed
                        why = _cluster_problem(client, min(grace, 2.0)) or _why(exc)
                        raise DaskUnavailable(
                            f"the Dask cluster at {where!r} lost the sweep ({why}; {done}/{n} chunks done)") from None
                    except Exception as exc:
                        if type(exc).__name__ == "KilledWorker":
                            raise DaskUnavailable(
                                f"a chunk killed the Dask workers at {where!r} that ran it ({_why(exc)}; "
                                f"{done}/{n} chunks done)") from None
                        raise  # the chunk's own error
                    problem = _cluster_problem(client, min(grace, 2.0))
                    if problem is None:
                        healthy = time.monotonic()
                    elif time.monotonic() - healthy > grace:
                        raise DaskUnavailable(
                            f"Dask scheduler {where!r}: {problem} for {grace:g} s; gave up with {done}/{n} "
                            f"chunks done (start workers, raise the Dask timeout, or run without Dask)")
                collect(out)
                done += 1
        except BaseException:
            _quietly(client.cancel, futures)
            raise
    finally:
        if own:
            close_dask(client)
