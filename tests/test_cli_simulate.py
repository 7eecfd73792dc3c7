"""`atlas-balance simulate` through the CLI's main() in this process (cli_helpers.run_main): JSON
output, saved runs, and bad inputs (each exit 2 with one stderr line naming the value, never a
traceback). The same through a real ``python -m atlas_balance`` process: test_cli_note."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import error_line, run_main

from atlas_balance.simulation.io import load_run

GOOD_TOML = "[acrobot]\nm1 = 1.0\nm2 = 1.0\nL1 = 1.0\nLc1 = 0.5\nLc2 = 0.5\nIc1 = 0.0833\nIc2 = 0.0833\n"


def run_cli(*args, cwd=None):
    return run_main("simulate", *args, cwd=cwd)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("cli")
    (d / "good.toml").write_text(GOOD_TOML)
    (d / "massless.toml").write_text(GOOD_TOML.replace("m2 = 1.0", "m2 = 0.0"))
    (d / "broken.toml").write_text("[acrobot\nm1 = 1.0\n")
    (d / "extra.toml").write_text(GOOD_TOML + "m3 = 4.0\n")
    return d


# name -> (arguments, text the single stderr line must contain)
BAD = {
    "mass_le_0": (["--params", "massless.toml"], "m2=0.0"),
    "malformed_toml": (["--params", "broken.toml"], "malformed"),
    "unknown_key": (["--params", "extra.toml"], "m3"),
    "missing_params_file": (["--params", "absent.toml"], "absent.toml"),
    "unknown_preset": (["--params", "atlas-v9"], "atlas-v9"),
    "unknown_controller": (["--controller", "pid"], "pid"),
    "q1_lying_down": (["--q1", "2"], "--q1"),
    "q1_nan": (["--q1", "nan"], "nan"),
    "q2_not_a_number": (["--q2", "abc"], "abc"),
    "duration_zero": (["--duration", "0"], "--duration"),
    "control_rate_zero": (["--control-rate", "0"], "--control-rate"),
    "tau_max_negative": (["--tau-max", "-1"], "-1"),
    "physics_dt_not_dividing": (["--physics-dt", "0.0003"], "physics_dt"),
    "bad_out_suffix": (["--out", "run.txt"], "run.txt"),
    "gain_for_wrong_controller": (["--controller", "none", "--lam", "3"], "--lam"),
    "bad_gain_value": (["--controller", "sliding-pd", "--lam", "-3"], "lam"),
    "bad_lqr_Q": (["--controller", "lqr", "--Q", "1,2"], "Q"),
    "lean_bias_beyond_fall_bound": (["--lean-bias", "0.4", "--fall-bound", "0.3"], "lean_bias=0.4"),
    "delay_too_many_periods_at_the_rate": (["--delay", "0.2", "--control-rate", "500"], "delay=0.2"),
    "lean_rate_noise_nan": (["--lean-rate-noise", "nan"], "--lean-rate-noise"),
}

#: the measurement flags' refusals: (arguments, words of the one line)
BAD_MEASUREMENT = {
    "lean_bias_nan": (["--lean-bias", "nan"], ["--lean-bias", "'nan'"]),
    "delay_negative": (["--delay", "-1"], ["--delay", "'-1'"]),
    "delay_too_many_periods": (["--delay", "1"], ["delay=1.0", "63 control periods"]),
    "seed_negative": (["--seed", "-1"], ["--seed", "'-1'"]),
    "lean_noise_negative": (["--lean-noise", "-0.1"], ["--lean-noise", "'-0.1'"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_exits_2_with_one_line(workdir, case):
    args, needle = BAD[case]
    short = [] if "--duration" in args else ["--duration", "0.01"]  # fail fast if accepted
    error_line(run_cli(*args, *short, cwd=workdir), needle)


@pytest.mark.parametrize("case", sorted(BAD_MEASUREMENT))
def test_bad_measurement_flags_exit_2_and_write_nothing(workdir, case):
    args, words = BAD_MEASUREMENT[case]
    out = workdir / f"refused-{case}.csv"
    error_line(run_cli(*args, "--duration", "0.01", "--out", out.name, cwd=workdir), *words)
    assert not out.exists() and not out.with_suffix(".meta.json").exists()


def test_measurement_flags_reach_the_run_and_the_seed_reproduces_it(workdir):
    """--lean-noise with --seed: the same seed the same run, another seed another run; the JSON
    options list what was measured with; the help says the noise is on both angles."""
    def run(*extra):
        proc = run_cli("--lean-noise", "0.001", "--duration", "1", "--json", *extra, cwd=workdir)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout)

    a, b, c = run("--seed", "3"), run("--seed", "3"), run("--seed", "4")
    assert a == b and a["final_state"] != c["final_state"]
    assert (a["options"]["angle_noise"], a["options"]["seed"], c["options"]["seed"]) == (0.001, 3, 4)
    d = run("--lean-rate-noise", "0.01", "--lean-bias", "0.002", "--delay", "0.003", "--seed", "3")
    assert (d["options"]["rate_noise"], d["options"]["lean_bias"], d["options"]["delay"]) == (0.01, 0.002, 0.003)
    assert d["final_state"] != a["final_state"]
    helptext = " ".join(run_cli("--help").stdout.split())
    from atlas_balance.simulation.kernels import MAX_DELAY

    assert "both measured angles" in helptext and f"at most {MAX_DELAY} of them" in helptext


@pytest.fixture(scope="module")
def sliding_json(workdir):
    proc = run_cli("--controller", "sliding-pd", "--q1", "0.05", "--duration", "3", "--json", cwd=workdir)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_json_output_keys_and_values(sliding_json):
    s = sliding_json
    for key in ("status", "settle_time", "reach_time", "max_abs_q2", "max_abs_tau2", "final_state", "params", "gains"):
        assert key in s
    assert s["status"] == "balanced"
    assert 0 < s["settle_time"] < 3 and 0 < s["reach_time"] < 1
    assert len(s["final_state"]) == 4 and max(abs(v) for v in s["final_state"]) < 0.01
    assert s["params"]["m1"] == 1.0 and s["params"]["Ic2"] == pytest.approx(1 / 12)
    assert s["gains"]["lam"] == 4.0 and s["gains"]["u_max"] is None  # inf is written as null
    assert s["controller"] == "sliding-pd"


def test_falling_run_exits_0_and_reach_time_null_for_non_sliding(workdir):
    proc = run_cli("--controller", "none", "--q1", "0.05", "--duration", "5", "--json", cwd=workdir)
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s["status"] == "fell"
    assert s["reach_time"] is None and s["settle_time"] is None
    assert abs(s["final_state"][0]) >= math.pi / 2


@pytest.mark.parametrize("suffix", ["csv", "npz"])
def test_out_file_is_written_and_loadable(workdir, suffix):
    out = workdir / f"run.{suffix}"
    proc = run_cli("--params", "good.toml", "--controller", "sliding-torque", "--q1", "0.05", "--duration", "0.5",
                   "--tau-max", "60", "--lam", "3.5", "--out", out.name, cwd=workdir)
    assert proc.returncode == 0, proc.stderr
    assert "status" in proc.stdout and "saved" in proc.stdout
    header, cols = load_run(out)
    assert header["params"]["Ic1"] == 0.0833
    assert header["gains"]["lam"] == 3.5 and header["controller"] == "sliding-torque"
    assert header["options"]["tau_max"] == 60.0
    for c in ("t", "q1", "q2", "q1_dot", "q2_dot", "tau2", "sigma", "u", "q2_ref"):
        assert c in cols and cols[c].shape == (501,)
    assert cols["q1"][0] == 0.05 and np.max(np.abs(cols["tau2"])) <= 60.0
    np.testing.assert_allclose(np.diff(cols["t"]), 1e-3, atol=1e-9)
    assert not [p.name for p in workdir.iterdir() if p.name.startswith(".run")]  # no temp files left
    if suffix == "csv":  # a plain table that standard readers take as it is, metadata beside it
        table = np.genfromtxt(out, delimiter=",", names=True)
        assert table.dtype.names[:6] == ("t_s", "q1_rad", "q2_rad", "q1_dot_rad_per_s", "q2_dot_rad_per_s", "tau2_N_m")
        np.testing.assert_array_equal(table["q1_rad"], cols["q1"])
        assert json.loads((workdir / "run.meta.json").read_text())["units"]["q1_dot"] == "rad/s"


def test_failing_write_leaves_no_file(workdir):
    target = workdir / "missing" / "run.csv"
    before = set(workdir.iterdir())
    proc = run_cli("--duration", "0.05", "--out", str(target), cwd=workdir)
    error_line(proc, "missing")
    assert not target.exists() and not target.parent.exists()
    assert set(workdir.iterdir()) == before


def test_human_readable_output(workdir):
    proc = run_cli("--controller", "sliding-torque", "--q1", "0.05", "--duration", "0.2", cwd=workdir)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].split() == ["controller", "sliding-torque"] and lines[1].startswith("status")
    assert "final_state" in proc.stdout and proc.stderr == ""


def test_a_diverged_run_is_printed_not_a_traceback(workdir):
    """From (q1, q1_dot) = (-0.1, -0.5) sliding-pd diverges; the text output prints the
    non-finite final state instead of failing to format it."""
    proc = run_cli("--q1", "-0.1", "--q1d", "-0.5", cwd=workdir)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "final_state" in proc.stdout


def test_non_utf8_params_file_exits_2(workdir):
    (workdir / "binary.toml").write_bytes(b"\xff\xfe\x00m1 = 1\n")
    proc = run_cli("--params", "binary.toml", "--duration", "0.01", cwd=workdir)
    error_line(proc, "binary.toml")


def test_output_file_has_default_permissions(workdir):
    """Atomic writes go through mkstemp (0600); the final file must get the umask's mode."""
    import os
    import stat

    mask = os.umask(0)
    os.umask(mask)
    proc = run_cli("--duration", "0.01", "--out", "run.csv", cwd=workdir)
    assert proc.returncode == 0, proc.stderr
    assert stat.S_IMODE((workdir / "run.csv").stat().st_mode) == 0o666 & ~mask
