"""``atlas-balance roa``: outputs and bad input (one line, exit 2) through the CLI's main() in
this process (cli_helpers.run_main); as processes, where the boundary is the point: an
unreachable scheduler failing fast with one line (Dask's logging goes to the real stderr), and
worker processes and a Dask cluster giving the same NPZ (slow)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_helpers import error_line, run_main, run_subprocess
from figcheck import png_shape

GRID = "q1=-0.1:0.1:5,q1d=-0.5:0.5:4"
FAST = ["--duration", "1.5", "--control-rate", "250", "--quiet"]


def roa(*args):
    return run_main("roa", *args)


def roa_process(*args, timeout=120):
    return run_subprocess("roa", *args, timeout=timeout)


def test_grid_outputs(tmp_path):
    out, png = tmp_path / "roa.npz", tmp_path / "roa.png"
    p = roa("--grid", GRID, "--fixed", "q2=0,q2d=0", *FAST, "--q2-limit", "0.6", "--out", str(out),
            "--plot", str(png), "--json")
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""  # no progress bar when stderr is not a terminal
    s = json.loads(p.stdout)
    for key in ("success_fraction", "area", "area_units", "n_runs", "state_steps_per_second"):
        assert key in s
    assert s["n_runs"] == 20 and s["area_units"] == "rad * rad/s"
    assert s["area"] == pytest.approx(s["success_fraction"] * 0.2 * 1.0)
    with np.load(out) as d:
        np.testing.assert_allclose(d["q1"], np.linspace(-0.1, 0.1, 5))
        np.testing.assert_allclose(d["q1d"], np.linspace(-0.5, 0.5, 4))
        assert d["status"].shape == (5, 4) and d["status"].dtype.kind == "U"
        assert np.mean(d["status"] == "balanced") == pytest.approx(s["success_fraction"])
    # decoded: the 7.0 x 6.4 in figure at 120 dpi, trimmed or widened by bbox_inches="tight"
    h, w = png_shape(png)
    assert abs(w - 7.0 * 120) < 0.15 * 840 and abs(h - 6.4 * 120) < 0.15 * 768, (w, h)
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]  # no temp files left


def test_samples_text_output(tmp_path):
    out = tmp_path / "s.npz"
    p = roa("--samples", "12", "--box", "q1=-0.05:0.05,q2d=-0.3:0.3", "--seed", "3", *FAST, "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "success" in p.stdout and "state-steps/s" in p.stdout
    with np.load(out) as d:
        assert d["status"].shape == (12,) and d["q1"].shape == (12,)
        assert np.all(d["q1d"] == 0) and np.all(np.abs(d["q2d"]) <= 0.3)


BAD = [
    (["--grid", "q1=-0.1:0.1"], ["q1=-0.1:0.1"]),
    (["--grid", "q1=0.2:0.1:5,q1d=-1:1:5"], ["0.2", "0.1"]),
    (["--grid", GRID, "--q2-limit", "-1"], ["-1"]),
    (["--grid", "q1=-0.1:0.1:81"], ["exactly two"]),
    (["--grid", "q9=-0.1:0.1:5,q1d=-1:1:5"], ["q9"]),
    (["--grid", "q1=-0.1:0.1:1,q1d=-1:1:5"], ["N=1"]),
    (["--grid", GRID, "--fixed", "q1=0"], ["q1", "swept and fixed"]),
    (["--grid", GRID, "--tau-max", "lots"], ["lots"]),
    (["--grid", GRID, "--q2d-limit", "nan"], ["nan"]),
    (["--grid", GRID, "--fall-bound", "2"], ["--fall-bound"]),
    (["--grid", GRID, "--duration", "0"], ["--duration"]),
    (["--grid", GRID, "--physics-dt", "0.0003"], ["physics_dt"]),
    (["--grid", GRID, "--workers", "0"], ["0"]),
    (["--grid", GRID, "--controller", "magic"], ["magic"]),
    (["--samples", "5", "--box", "q1=0:0"], ["q1", "< high"]),
    (["--samples", "0"], ["0"]),
    (["--grid", "q1=-1.6:1.6:3,q1d=-1:1:3"], ["pi/2"]),
    (["--grid", GRID, "--out", "roa.txt"], ["roa.txt"]),
    (["--grid", GRID, "--plot", "/nonexistent-dir/roa.png"], ["nonexistent-dir"]),
    (["--grid", GRID, "--dask-scheduler", "not an address"], ["not an address"]),
]


@pytest.mark.parametrize("args, words", BAD)
def test_bad_input_one_line_exit_2(tmp_path, args, words):
    duration = [] if "--duration" in args else ["--duration", "0.1"]  # fail fast if accepted
    error_line(run_main("roa", *args, "--quiet", *duration, cwd=tmp_path), *words)
    assert list(tmp_path.iterdir()) == []  # refused before any output


def test_unreachable_dask_scheduler_fails_fast():
    p = roa_process("--grid", GRID, *FAST, "--dask-scheduler", "tcp://127.0.0.1:9", timeout=60)
    error_line(p, "tcp://127.0.0.1:9", "cannot reach")


def _npz(path):
    with np.load(path) as d:
        return {k: d[k] for k in d.files}


@pytest.mark.slow  # worker processes and a Dask cluster, each a new process importing the package
def test_workers_and_dask_give_the_same_result(tmp_path):
    distributed = pytest.importorskip("distributed", reason="Dask extra not installed")
    ref, loc, dsk = tmp_path / "ref.npz", tmp_path / "loc.npz", tmp_path / "dask.npz"
    base = ["--grid", GRID, "--controller", "sliding-pd", *FAST, "--tau-max", "60"]
    assert roa_process(*base, "--out", str(ref)).returncode == 0
    p = roa_process(*base, "--workers", "2", "--chunk-size", "6", "--out", str(loc))
    assert p.returncode == 0, p.stderr
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                                  host="127.0.0.1", scheduler_port=0, dashboard_address=None) as cluster:
        p = roa_process(*base, "--dask-scheduler", cluster.scheduler_address, "--chunk-size", "5", "--out", str(dsk), "--json")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["backend"] == "dask"
    a, b, c = _npz(ref), _npz(loc), _npz(dsk)
    for other in (b, c):
        assert set(other) == set(a)
        for k in a:
            assert np.array_equal(a[k], other[k], equal_nan=a[k].dtype.kind == "f"), k
