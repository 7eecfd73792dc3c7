"""Independent NLP searches as picklable calls, in this process or on local worker processes
(``compare --workers N``, ``limit --workers N``): the rays of a slice and the directions of a
lean are independent problems."""

from __future__ import annotations


def run_tasks(calls, workers: int = 1, done=None) -> list:
    """``fn(arg)`` for every (fn, arg) of ``calls`` (module-level functions, picklable
    arguments), in this process (workers=1) or on ``workers`` local processes (the package's
    pool: spawned, kept for later calls, so each worker keeps its NLP cache; terminated on an
    interrupt or SIGTERM). Results come back in the order of ``calls``; ``done()`` is called
    after each. Each call is computed the same way wherever it runs, so the answers do not
    depend on ``workers``."""
    calls = list(calls)
    if workers <= 1 or not calls:
        out = []
        for fn, arg in calls:
            out.append(fn(arg))
            if done is not None:
                done()
        return out
    from ...simulation.executors import run_processes

    results = [None] * len(calls)

    def collect(res):
        i, r = res
        results[i] = r
        if done is not None:
            done()

    run_processes(_numbered, int(workers), [(i, fn, arg) for i, (fn, arg) in enumerate(calls)], collect)
    return results


def _numbered(item):
    i, fn, arg = item
    return i, fn(arg)
