"""The physical-limit NLP compiled to C (analysis.limit.problem.compiled_library) against the
same NLP in casadi's virtual machine, the library cache, and what happens without a compiler.

The rest of the suite runs the NLP in the virtual machine (conftest sets
ATLAS_BALANCE_NLP_COMPILE=0); these tests switch compilation on with a cache folder of their
own, on a tiny grid (a few seconds to compile)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from atlas_balance.analysis.limit import Limits, LimitSettings

pytest.importorskip("casadi")
from atlas_balance.analysis.limit import problem  # noqa: E402

TINY = LimitSettings(horizon=1.0, n_intervals=10, step=0.02, replay_rate=50.0, fine_time=0.0)
X0 = np.array([0.01, 0.0, 0.0, 0.0])
LIM = Limits(q2_max=0.6)

needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler (cc) on this machine")


@pytest.fixture
def compiled(tmp_path, monkeypatch):
    """Compilation on, a fresh cache folder, an empty in-process cache (restored after)."""
    monkeypatch.setenv(problem.COMPILE_ENV, "1")
    monkeypatch.setenv(problem.CACHE_ENV, str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    saved = dict(problem._CACHE)
    problem._CACHE.clear()
    problem._NO_LIBRARY.clear()
    yield tmp_path / "nlp"
    problem._CACHE.clear()
    problem._CACHE.update(saved)
    problem._NO_LIBRARY.clear()


def _vm_solve(seed_params, monkeypatch, **kw):
    monkeypatch.setenv(problem.COMPILE_ENV, "0")
    problem._CACHE.clear()
    try:
        return problem._solve(seed_params, np.zeros(4), X0, LIM, TINY, **kw)
    finally:
        monkeypatch.setenv(problem.COMPILE_ENV, "1")
        problem._CACHE.clear()


@needs_cc
def test_compiled_library_solves_as_the_virtual_machine(compiled, seed_params, monkeypatch):
    """The same functions: the same IPOPT iterations and the same solution (to rounding), for a
    feasibility solve and a maximisation, and for a second model through the same library."""
    messages = []
    lib = problem.compiled_library(TINY, messages.append)
    assert lib is not None and lib.startswith(str(compiled)) and any("compiling" in m for m in messages)
    for kw in ({"free_scale": False}, {"free_scale": True, "s_max": 10.0}):
        c = problem._solve(seed_params, np.zeros(4), X0, LIM, TINY, **kw)
        assert problem._CACHE[problem._problem_key(TINY)].library == lib
        v = _vm_solve(seed_params, monkeypatch, **kw)
        assert c.success and v.success
        assert c.iterations == v.iterations
        assert c.scale == pytest.approx(v.scale, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(c.x, v.x, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(c.tau, v.tau, rtol=1e-7, atol=1e-6)
    other = seed_params.scaled(m2=1.2, Lc2=0.9)
    c2 = problem._solve(other, np.zeros(4), X0, LIM, TINY, free_scale=True, s_max=10.0)
    v2 = _vm_solve(other, monkeypatch, free_scale=True, s_max=10.0)
    assert c2.scale == pytest.approx(v2.scale, rel=1e-9)
    assert c2.scale != pytest.approx(c.scale, rel=1e-3)  # the model is really a parameter


@pytest.mark.slow  # two C compilations (~8 s cold): the cache, not the NLP's answers
@needs_cc
def test_library_is_compiled_once_per_grid_and_reused(compiled, seed_params):
    """A second process (here: an emptied in-process cache) loads the library from the cache
    folder without compiling; another grid is another library; nothing else is left behind."""
    n0 = problem._BUILDS["compiled"]
    a = problem.compiled_library(TINY)
    problem._CACHE.clear()
    assert problem.compiled_library(TINY) == a
    problem._solve(seed_params, np.zeros(4), X0, LIM, TINY, False)
    assert problem._BUILDS["compiled"] - n0 == 1
    b = problem.compiled_library(LimitSettings(horizon=1.0, n_intervals=5, step=0.02, replay_rate=50.0,
                                               fine_time=0.0))
    assert b != a and problem._BUILDS["compiled"] - n0 == 2
    assert sorted(p.name for p in compiled.iterdir()) == sorted({a.split("/")[-1], b.split("/")[-1]})


def test_without_a_compiler_the_nlp_runs_in_the_virtual_machine(compiled, seed_params, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    assert problem.compiled_library(TINY) is None
    sol = problem._solve(seed_params, np.zeros(4), X0, LIM, TINY, False)
    assert sol.success and problem._CACHE[problem._problem_key(TINY)].library is None
    monkeypatch.delenv("CC")
    monkeypatch.setenv(problem.COMPILE_ENV, "0")
    assert problem.compiled_library(TINY) is None


def test_a_failed_compilation_is_said_and_leaves_no_file(compiled, seed_params, monkeypatch):
    """A compiler that fails (here `false`): the message names it, the NLP runs in the virtual
    machine, no library or build folder stays in the cache folder, and it is not retried."""
    false = shutil.which("false")
    if false is None:
        pytest.skip("no `false` program")
    monkeypatch.setenv("CC", false)
    messages = []
    assert problem.compiled_library(TINY, messages.append) is None
    assert any("could not compile" in m and "virtual machine" in m for m in messages)
    assert list(compiled.iterdir()) == []
    messages.clear()
    assert problem.compiled_library(TINY, messages.append) is None and messages == []
    assert problem._solve(seed_params, np.zeros(4), X0, LIM, TINY, False).success
