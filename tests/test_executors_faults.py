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


def _default_sigint():
    """In the child: SIGINT as a terminal delivers it. A test run started in the background of a
    non-interactive shell inherits SIGINT ignored, and Python then installs no Ctrl-C handler
    (the command would finish its sweep and exit 0 when the test interrupts it)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_cli(args, cwd, **kw):
    return subprocess.Popen([sys.executable, "-m", "atlas_balance", *args], cwd=cwd, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                            preexec_fn=_default_sigint, **kw)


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


STUCK = """
import sys, time
import atlas_balance.analysis.roa as R
import atlas_balance.cli as C
C.GRACE = 1.0
real = R.roa_grid
def work(*a, **k):
    print("working", file=sys.stderr, flush=True)
    if sys.argv[1] == "swallow":  # an interrupt swallowed on the way, as casadi's callbacks do
        try:
            time.sleep(30)
        except KeyboardInterrupt:
            pass
        return real(*a, **k)
    while True:  # a library that swallows every interrupt and goes on (in Python or in C without the GIL)
        try:
            time.sleep(100)
        except KeyboardInterrupt:
            pass
R.roa_grid = work
sys.exit(C.main(["roa", "--grid", "q1=-0.1:0.1:3,q1d=-0.5:0.5:3", "--duration", "0.01", "--out", "x.npz"]))
"""


@pytest.mark.slow
@pytest.mark.parametrize("how", ["swallow", "swallow-forever"])
def test_sigterm_when_the_interrupt_is_swallowed(how, tmp_path):
    """swallow: the work goes on and finishes after SIGTERM, but publishes nothing; forever: the
    watchdog woken by the signal ends the process after GRACE seconds. Both: 143, one line."""
    p = subprocess.Popen([sys.executable, "-c", STUCK, how], cwd=tmp_path, env=ENV, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    assert p.stderr.readline().strip() == b"working"
    time.sleep(0.3)
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=30)
    assert time.monotonic() - t0 < 10
    assert p.returncode == 143, err
    assert err.decode().strip().splitlines() == ["atlas-balance: error: terminated (SIGTERM)"]
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------- Dask faults (loopback only)

distributed = pytest.importorskip("distributed", reason="Dask extra not installed")

import socket  # noqa: E402
import threading  # noqa: E402

ROA_DASK = ["roa", "--grid", "q1=-0.1:0.1:120,q1d=-0.5:0.5:120", "--duration", "5", "--chunk-size", "100"]


def ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_STREAM) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


def free_port(host="127.0.0.1") -> int:
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(fam, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class Listener:
    """A TCP listener on loopback that accepts and then never speaks (or closes at once)."""

    def __init__(self, close_at_once=False):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.conns = []
        self.close_at_once = close_at_once
        self.thread = threading.Thread(target=self._accept, daemon=True)
        self.thread.start()

    def _accept(self):
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            if self.close_at_once:
                c.close()
            else:
                self.conns.append(c)

    def close(self):
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.mark.parametrize("close_at_once,why", [(False, "sent nothing within 1 s"), (True, "closed the connection")])
def test_listener_that_is_not_a_scheduler(close_at_once, why, tmp_path, capsys, monkeypatch):
    from atlas_balance.cli import main

    monkeypatch.chdir(tmp_path)
    lis = Listener(close_at_once)
    try:
        t0 = time.monotonic()
        rc = main(ROA_DASK + ["--dask-scheduler", lis.address, "--dask-timeout", "1", "--out", "x.npz"])
        elapsed = time.monotonic() - t0
    finally:
        lis.close()
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and lis.address in err and why in err, err
    assert elapsed < 4, "the connect timeout was not honoured"
    assert list(tmp_path.iterdir()) == []


def test_ipv6_literal_address_is_accepted(capsys):
    """tcp://[::1]:PORT is an address (was: 'is not an address like tcp://HOST:PORT'); with
    nothing listening the error is the connection's, naming the address."""
    from atlas_balance.cli import main

    if not ipv6_loopback():
        pytest.skip("no IPv6 on the loopback interface")
    addr = f"tcp://[::1]:{free_port('::1')}"
    rc = main(ROA_DASK + ["--dask-scheduler", addr, "--dask-timeout", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "not an address" not in err and addr in err and "cannot reach" in err, err


def test_connect_failure_names_class_and_message(monkeypatch):
    """Failures name the exception class *and* its message (was: only "(TypeError)")."""
    from atlas_balance.simulation import executors as E

    monkeypatch.setattr(E, "_probe", lambda address, timeout: None)

    def broken(*a, **k):
        raise TypeError("unexpected keyword 'frobnicate'")

    monkeypatch.setattr(distributed, "Client", type("Broken", (), {"__init__": broken}))
    with pytest.raises(E.DaskUnavailable, match=r"TypeError: unexpected keyword 'frobnicate'") as e:
        E.connect_dask("tcp://127.0.0.1:1", timeout=1.0)
    assert "tcp://127.0.0.1:1" in str(e.value)


class Cluster:
    """A `dask scheduler` and `dask worker --no-nanny` subprocesses on loopback."""

    def __init__(self, n_workers, host="127.0.0.1"):
        self.host = host
        port = free_port(host)
        h = f"[{host}]" if ":" in host else host
        self.address = f"tcp://{h}:{port}"
        dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
        self.scheduler = subprocess.Popen(
            dask + ["--host", h, "--port", str(port), "--no-dashboard"], env=ENV,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        import tempfile

        self.scratch = tempfile.mkdtemp(prefix="atlas-balance-dask-")
        self.workers = [subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", self.address, "--no-nanny", "--nthreads", "1",
             "--no-dashboard", "--host", h, "--local-directory", self.scratch], env=ENV,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True) for _ in range(n_workers)]
        self.client = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if self.client is None:
                    self.client = distributed.Client(self.address, timeout="2s", set_as_default=False)
                if len(self.client.nthreads()) >= n_workers:
                    return
            except Exception as exc:
                self.error = exc
            time.sleep(0.2)
        self.close()
        raise AssertionError(f"no cluster of {n_workers} workers at {self.address} within 60 s "
                             f"({getattr(self, 'error', None)!r})")

    def wait_for_tasks(self, p, timeout=60):
        """Until the sweep of process ``p`` has been submitted to the scheduler."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            assert p.poll() is None, p.communicate()
            n = self.client.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks))
            if n:
                return n
            time.sleep(0.1)
        raise AssertionError("the sweep never reached the scheduler")

    def close(self):
        if self.client is not None:
            try:
                self.client.close(timeout=2)
            except Exception:
                pass
        for p in [*self.workers, self.scheduler]:
            if p.poll() is None:
                p.kill()
            p.wait(10)
        import shutil

        shutil.rmtree(self.scratch, ignore_errors=True)


@pytest.fixture
def cluster2():
    c = Cluster(2)
    yield c
    c.close()


@pytest.fixture
def cluster1():
    c = Cluster(1)
    yield c
    c.close()


def _npz(path):
    import numpy as np

    with np.load(path) as d:
        return {k: d[k] for k in d.files}


@pytest.mark.slow
def test_losing_one_of_two_workers_still_gives_the_same_answer(cluster2, tmp_path):
    import numpy as np

    from atlas_balance.cli import main

    ref = tmp_path / "ref.npz"
    grid = ["roa", "--grid", "q1=-0.1:0.1:60,q1d=-0.5:0.5:60", "--duration", "4", "--chunk-size", "40", "--quiet"]
    assert main(grid + ["--out", str(ref)]) == 0
    p = start_cli(grid + ["--dask-scheduler", cluster2.address, "--out", "dask.npz"], tmp_path)
    cluster2.wait_for_tasks(p)
    time.sleep(1.0)
    cluster2.workers[0].kill()
    out, err = p.communicate(timeout=120)
    assert p.returncode == 0, err.decode()
    a, b = _npz(ref), _npz(tmp_path / "dask.npz")
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.slow
def test_losing_every_worker_gives_up_after_the_timeout(cluster1, tmp_path):
    p = start_cli(ROA_DASK + ["--dask-scheduler", cluster1.address, "--dask-timeout", "2", "--out", "x.npz"],
                  tmp_path)
    cluster1.wait_for_tasks(p)
    cluster1.workers[0].kill()
    t0 = time.monotonic()
    out, err = p.communicate(timeout=60)  # was: waits for ever
    lines = err.decode().strip().splitlines()
    assert p.returncode == 2, lines
    assert len(lines) == 1 and cluster1.address in lines[0] and "no workers" in lines[0], lines
    assert time.monotonic() - t0 < 15
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_killed_scheduler_is_one_line(cluster1, tmp_path):
    p = start_cli(ROA_DASK + ["--dask-scheduler", cluster1.address, "--dask-timeout", "2", "--out", "x.npz"],
                  tmp_path)
    cluster1.wait_for_tasks(p)
    cluster1.scheduler.kill()
    t0 = time.monotonic()
    out, err = p.communicate(timeout=60)
    lines = err.decode().strip().splitlines()
    assert p.returncode == 2, lines  # was: an 81-line traceback
    assert len(lines) == 1 and cluster1.address in lines[0] and "Traceback" not in err.decode(), lines
    assert time.monotonic() - t0 < 20
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_ipv6_cluster_gives_the_same_answer(tmp_path):
    import numpy as np

    from atlas_balance.cli import main

    if not ipv6_loopback():
        pytest.skip("no IPv6 on the loopback interface")
    c = Cluster(1, host="::1")
    try:
        grid = ["roa", "--grid", "q1=-0.1:0.1:9,q1d=-0.5:0.5:9", "--duration", "1", "--chunk-size", "20", "--quiet"]
        assert main(grid + ["--out", str(tmp_path / "ref.npz")]) == 0
        p = start_cli(grid + ["--dask-scheduler", c.address, "--out", "v6.npz", "--json"], tmp_path)
        out, err = p.communicate(timeout=120)
    finally:
        c.close()
    assert p.returncode == 0, err.decode()
    assert '"backend": "dask"' in out.decode()
    a, b = _npz(tmp_path / "ref.npz"), _npz(tmp_path / "v6.npz")
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
