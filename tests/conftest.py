"""Shared fixtures. Data from ../shared/ (beside the repository) is for tests only and never
copied into the project; tests that need it skip with a reason when it is absent.

Session-scoped fixtures hold read-only objects (frozen parameters, the parsed Atlas URDF, the
MuJoCo module): built once for the whole run, never modified by a test. Tests of the command
line run it in this process (cli_helpers.run_main) unless the process boundary is the point.
Slow tests (``@pytest.mark.slow``) are deselected by default: ``python -m pytest -q -m slow``.

The session starts by compiling (or loading) the numba loops once, here: the first session
after an install would otherwise compile them again in every command line test's interpreter
that gets there before the cache is written (atlas_balance.simulation.warmup)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from atlas_balance import AcrobotParams

# The physical-limit NLP runs in casadi's virtual machine in the tests (each grid the tests use
# would otherwise be compiled once per fresh machine, some seconds each, in every CI run);
# tests/test_limit_compiled.py checks the compiled library against it. Set it to 1 to run the
# whole suite compiled.
os.environ.setdefault("ATLAS_BALANCE_NLP_COMPILE", "0")


def pytest_sessionstart(session):
    from atlas_balance.simulation.warmup import compile_kernels, installed_elsewhere

    # command line tests run the *installed* package (their cwd is a temporary folder): when that
    # is another copy than the one imported here (pip install . beside the checkout), its caches
    # are other files, compiled at the same time in a second process
    other = installed_elsewhere()
    compile_kernels()
    if other is not None:
        other.wait()


REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("ATLAS_BALANCE_SHARED", REPO.parent / "shared"))


@pytest.fixture(scope="session")
def seed_params() -> AcrobotParams:
    return AcrobotParams.seed_example()  # frozen: safe to share


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip(f"shared data folder {SHARED} is absent (set ATLAS_BALANCE_SHARED)")
    return SHARED


@pytest.fixture(scope="session")
def atlas_urdf(shared_dir) -> Path:
    p = shared_dir / "atlas" / "atlas_v5.urdf"
    if not p.is_file():
        pytest.skip(f"Atlas URDF {p} is absent")
    return p


@pytest.fixture(scope="session")
def atlas_robot(atlas_urdf):
    """The Atlas URDF parsed once (identification and model building only read it)."""
    from atlas_balance.identification import load_urdf

    return load_urdf(atlas_urdf)


@pytest.fixture(scope="session")
def mujoco():
    return pytest.importorskip("mujoco", reason="MuJoCo extra not installed (pip install atlas-balance[mujoco])")
