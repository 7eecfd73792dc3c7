"""Faults of the batch executors and of the process around them: SIGTERM/SIGINT mid-sweep
(no file, no temporary, no worker process left; one line; exit 143 or 2), and Dask clusters
that lose their workers, their scheduler, or never answer (one line naming the address and the
cause, exit 2, every wait bounded). Networking only on loopback (127.0.0.1, ::1)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def descendants(pid: int) -> list[int]:
    """Live (non-zombie) descendant processes of ``pid``: psutil if installed, else /proc."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        try:
            kids = psutil.Process(pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return []
        return [k.pid for k in kids if k.is_running() and k.status() != psutil.STATUS_ZOMBIE]
    parent = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if fields[0] != "Z":
                parent[int(d.name)] = int(fields[1])
    out, frontier = [], {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier}
        out += sorted(frontier)
    return out


def alive(pids) -> list[int]:
    out = []
    for p in pids:
        try:
            stat = Path(f"/proc/{p}/stat").read_text()
        except OSError:
            continue
        if stat.rsplit(")", 1)[1].split()[0] != "Z":
            out.append(p)
    return out


def start_cli(args, cwd, **kw):
    return subprocess.Popen([sys.executable, "-m", "atlas_balance", *args], cwd=cwd, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, **kw)


def wait_for_workers(p, n, timeout=60.0, settle=1.5):
    """Wait until ``p`` has at least ``n`` descendants (the work has started), then a little."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if p.poll() is not None:
            raise AssertionError(f"the command ended early: {p.communicate()}")
        kids = descendants(p.pid)
        if len(kids) >= n:
            time.sleep(settle)
            return descendants(p.pid)
        time.sleep(0.1)
    raise AssertionError(f"no {n} worker processes after {timeout} s")


ROA_BIG = ["roa", "--grid", "q1=-0.1:0.1:200,q1d=-0.5:0.5:200", "--duration", "5", "--out", "big.npz"]


@pytest.mark.slow
@pytest.mark.parametrize("sig,status,line", [
    (signal.SIGTERM, 143, "atlas-balance: error: terminated (SIGTERM)"),
    (signal.SIGINT, 2, "atlas-balance: error: interrupted"),
])
def test_signal_mid_sweep_with_workers_leaves_nothing(tmp_path, sig, status, line):
    p = start_cli(ROA_BIG + ["--workers", "2"], tmp_path)
    kids = wait_for_workers(p, 3)  # 2 workers and the resource tracker
    t0 = time.monotonic()
    p.send_signal(sig)
    out, err = p.communicate(timeout=20)  # fails if orphaned workers hold the pipes open
    assert time.monotonic() - t0 < 10
    assert p.returncode == status, err
    assert err.decode().strip().splitlines() == [line]
    assert list(tmp_path.iterdir()) == []  # no output, no hidden temporary
    deadline = time.monotonic() + 5
    while alive(kids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert alive(kids) == [], "worker processes outlived the command"


@pytest.mark.slow
def test_sigterm_to_the_whole_process_group(tmp_path):
    """What `timeout` and job schedulers do: the workers get SIGTERM too (and die first)."""
    p = start_cli(ROA_BIG + ["--workers", "2"], tmp_path, start_new_session=True)
    kids = wait_for_workers(p, 3)
    os.killpg(p.pid, signal.SIGTERM)
    out, err = p.communicate(timeout=20)
    assert p.returncode == 143, err
    assert err.decode().strip().splitlines() == ["atlas-balance: error: terminated (SIGTERM)"]
    assert list(tmp_path.iterdir()) == []
    deadline = time.monotonic() + 5
    while alive(kids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert alive(kids) == []


@pytest.mark.slow
def test_sigterm_single_process(tmp_path):
    p = start_cli(ROA_BIG, tmp_path)
    time.sleep(4)
    assert p.poll() is None
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=20)
    assert p.returncode == 143
    assert err.decode().strip().splitlines() == ["atlas-balance: error: terminated (SIGTERM)"]
    assert list(tmp_path.iterdir()) == []


def test_sigterm_while_writing_removes_the_temporary(tmp_path, monkeypatch, capsys):
    """SIGTERM in the middle of writing the output: the atomic writer removes its partial
    temporary file, main() returns 143 with one line and restores the previous handler."""
    import numpy as np

    from atlas_balance.cli import TERMINATED, main

    monkeypatch.chdir(tmp_path)
    real = np.savez_compressed
    seen = {}

    def savez_then_terminated(file, **arrays):
        real(file, **arrays)  # a complete-looking temporary file...
        seen["tmp"] = Path(file)
        assert seen["tmp"].exists() and seen["tmp"].name.startswith(".")
        os.kill(os.getpid(), signal.SIGTERM)  # ...and then the scheduler's SIGTERM
        time.sleep(1)  # the handler raises here
        raise AssertionError("SIGTERM was not handled")

    monkeypatch.setattr(np, "savez_compressed", savez_then_terminated)
    before = signal.getsignal(signal.SIGTERM)
    rc = main(["roa", "--grid", "q1=-0.1:0.1:3,q1d=-0.5:0.5:3", "--duration", "0.05", "--out", "x.npz"])
    err = capsys.readouterr().err
    assert rc == TERMINATED == 143
    assert err.strip().splitlines() == ["atlas-balance: error: terminated (SIGTERM)"]
    assert "tmp" in seen and list(tmp_path.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) == before
