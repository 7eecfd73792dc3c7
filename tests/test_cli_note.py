"""The note's commands as a user runs them: reproduce, figures, demo (subprocesses)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "atlas_balance", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def test_reproduce_json_all_pass():
    r = run_cli("reproduce", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["all_passed"] is True
    assert out["total"] == len(out["claims"]) == 17
    keys = {c["key"] for c in out["claims"]}
    assert {"ratio_q2_0", "fit_Kg1", "oscillation_slope", "sliding_reach", "sliding_converge",
            "lean_into_fall", "pd_indistinguishable", "dh_dt", "switching_recovers"} <= keys


def test_reproduce_table():
    r = run_cli("reproduce")
    assert r.returncode == 0
    assert "17/17 claims reproduced" in r.stdout
    assert "FAIL" not in r.stdout


def test_figures_writes_figs_5_to_16(tmp_path):
    out = tmp_path / "figs"
    r = run_cli("figures", "--out", str(out))
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in out.glob("*.png"))
    numbers = sorted(int(n[3:5]) for n in names)
    assert numbers == list(range(5, 17))
    for p in out.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert p.stat().st_size > 10_000  # a real plot, not an empty canvas
    assert not list(out.glob(".*"))  # no temporary files left behind


def test_figures_bad_params_exit_2(tmp_path):
    r = run_cli("figures", "--out", str(tmp_path), "--params", "no-such-preset")
    assert r.returncode == 2
    assert "no-such-preset" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_demo(tmp_path):
    r = run_cli("demo", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "balanced" in r.stdout and "into the fall" in r.stdout
    out = tmp_path / "atlas-balance-output"
    summary = json.loads((out / "demo_summary.json").read_text())
    assert summary["run"]["status"] == "balanced"
    assert summary["run"]["controller"] == "sliding-pd"
    assert 0.15 < summary["run"]["reach_time"] < 0.45
    assert len(list(out.glob("fig*.png"))) == 12
    header = (out / "demo_sliding_pd_run.csv").read_text().splitlines()[0]
    assert header.startswith("# ") and json.loads(header[2:])["gains"]["lam"] == 4.0


def test_no_command_prints_help_and_exits_2():
    r = run_cli()
    assert r.returncode == 2
    assert "demo" in r.stdout


@pytest.mark.parametrize("cmd", ["reproduce", "figures", "demo", "simulate"])
def test_help(cmd):
    r = run_cli(cmd, "--help")
    assert r.returncode == 0 and "usage" in r.stdout
