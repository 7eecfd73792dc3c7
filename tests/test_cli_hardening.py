"""Bad command lines, in-process through ``atlas_balance.cli.main``: every output target is
checked before any work (and nothing is written), sizes are capped up front with the limit in
the message, empty specs are errors, negative values reach the value checks. Each case: exit
status 2, one line on stderr naming the bad value, no traceback, no file left behind."""

from __future__ import annotations


import pytest

from atlas_balance.cli import main

WORK = {  # the function each command's work starts with: must not be called on bad input
    "simulate": ("atlas_balance.cli.simulate_cmd", "simulate"),
    "roa": ("atlas_balance.analysis.roa", "roa_grid"),
    "compare": ("atlas_balance.analysis.compare", "compare_controllers"),
    "tune": ("atlas_balance.analysis.tune", "tune"),
    "robustness": ("atlas_balance.analysis.robustness", "robustness_study"),
    "identify": ("atlas_balance.cli.identify_cmd", "identify"),
    "demo": ("atlas_balance.analysis.experiments", "sliding_mode_runs"),
    "figures": ("atlas_balance.plotting.figures", "note_figures"),
}


class WorkStarted(AssertionError):
    pass


@pytest.fixture
def no_work(monkeypatch):
    """Make the start of every command's work fail the test."""
    import importlib

    def forbid(*a, **k):
        raise WorkStarted("the work started before the bad input was refused")

    for mod, attr in WORK.values():
        monkeypatch.setattr(importlib.import_module(mod), attr, forbid)
    return forbid


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """A working folder with a file notes.txt and a folder d.npz, d.csv, ... in it."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "notes.txt").write_text("notes")
    for ext in (".npz", ".csv", ".png", ".json", ".toml", ".gif", ".mp4"):
        (tmp_path / f"d{ext}").mkdir()
    return tmp_path


def contents(path):
    return sorted(p.name for p in path.iterdir())


def run(argv, capsys):
    """(exit status, stdout, stderr) of the command line, in this process."""
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc, err, *needles):
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("atlas-balance: error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


URDF_MISSING = "no-such-robot.urdf"

# (command line before the output flag, flag, suffix)
OUTPUTS = [
    (["simulate", "--duration", "0.01"], "--out", ".csv"),
    (["simulate", "--duration", "0.01"], "--out", ".npz"),
    (["roa", "--grid", "q1=-0.1:0.1:3,q1d=-0.5:0.5:3", "--duration", "0.01"], "--out", ".npz"),
    (["roa", "--grid", "q1=-0.1:0.1:3,q1d=-0.5:0.5:3", "--duration", "0.01"], "--plot", ".png"),
    (["compare", "--grid", "3"], "--plot", ".png"),
    (["tune", "--budget", "1", "--grid", "3"], "--out", ".json"),
    (["tune", "--budget", "1", "--grid", "3"], "--plot", ".png"),
    (["robustness", "--mc-samples", "0", "--factors", "delay"], "--out", ".json"),
    (["robustness", "--mc-samples", "0", "--factors", "delay"], "--plot", ".png"),
    (["identify", "--urdf", URDF_MISSING], "--out", ".toml"),
    (["identify", "--urdf", URDF_MISSING, "--measure"], "--plot", ".png"),
    (["atlas", "--urdf", URDF_MISSING], "--out", ".npz"),
    (["atlas", "--urdf", URDF_MISSING], "--plot", ".png"),
    (["atlas", "--urdf", URDF_MISSING], "--video", ".gif"),
]
BAD = {  # name -> (path for suffix, words expected in the message)
    "parent is a file": (lambda ext: f"notes.txt/x{ext}", "is a file, not a folder"),
    "is a folder": (lambda ext: f"d{ext}", "is a folder, not a file"),
    "missing folder": (lambda ext: f"missing_folder/x{ext}", "does not exist"),
    "pseudo file system": (lambda ext: f"/proc/x{ext}", "not writable"),
}


@pytest.mark.parametrize("bad", list(BAD))
@pytest.mark.parametrize("head,flag,ext", OUTPUTS, ids=[f"{h[0]} {f} {e}" for h, f, e in OUTPUTS])
def test_bad_output_target_refused_before_any_work(head, flag, ext, bad, folder, capsys, no_work):
    path_of, why = BAD[bad]
    path = path_of(ext)
    before = contents(folder)
    rc, _, err = run(head + [flag, path], capsys)
    assert_one_line_error(rc, err, flag, path, why)
    assert contents(folder) == before  # nothing written, no temporary left


@pytest.mark.parametrize("head,flag,ext", OUTPUTS, ids=[f"{h[0]} {f} {e}" for h, f, e in OUTPUTS])
def test_empty_output_name_is_an_error(head, flag, ext, folder, capsys, no_work):
    rc, _, err = run(head + [flag, ""], capsys)
    assert_one_line_error(rc, err, flag, "empty")


def test_roa_second_output_bad_writes_nothing(folder, capsys):
    """Was: ok.npz written, then exit 2 on the plot."""
    before = contents(folder)
    rc, _, err = run(["roa", "--grid", "q1=-0.1:0.1:3,q1d=-0.5:0.5:3", "--duration", "0.01",
                      "--out", "ok.npz", "--plot", "missing_folder/x.png"], capsys)
    assert_one_line_error(rc, err, "--plot", "missing_folder")
    assert contents(folder) == before


def test_compare_default_plot_checked_first(folder, capsys, no_work):
    """compare writes compare.png by default: a folder of that name is refused before the work."""
    (folder / "compare.png").mkdir()
    rc, _, err = run(["compare", "--grid", "3"], capsys)
    assert_one_line_error(rc, err, "--plot", "compare.png", "is a folder")


def test_atlas_mp4_without_ffmpeg_checks_the_gif_it_writes(folder, capsys, monkeypatch):
    import shutil

    real = shutil.which
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None if name == "ffmpeg" else real(name, *a, **k))
    (folder / "run.gif").mkdir()  # where the GIF would go
    rc, _, err = run(["atlas", "--urdf", URDF_MISSING, "--video", "run.mp4"], capsys)
    assert_one_line_error(rc, err, "--video", "run.gif", "is a folder")


@pytest.mark.parametrize("cmd", ["demo", "figures"])
@pytest.mark.parametrize("target,why", [
    ("notes.txt", "is a file, not a folder"),           # a file where the folder should be
    ("missing/out", "does not exist"),                   # its parent is missing
    ("notes.txt/out", "is a file, not a folder"),
    ("/proc/atlas-out", "not writable"),
    ("", "empty"),
])
def test_output_folder_refused_before_any_work(cmd, target, why, folder, capsys, no_work):
    before = contents(folder)
    rc, _, err = run([cmd, "--out", target], capsys)
    assert_one_line_error(rc, err, "--out", why)
    assert contents(folder) == before


def test_demo_file_inside_the_folder_that_is_a_folder(folder, capsys, no_work):
    (folder / "out").mkdir()
    (folder / "out" / "demo_summary.json").mkdir()
    rc, _, err = run(["demo", "--out", "out"], capsys)
    assert_one_line_error(rc, err, "--out", "demo_summary.json", "is a folder")


# ------------------------------------------------------------------------- empty specs


@pytest.mark.parametrize("argv,needle", [
    (["roa", "--grid", ""], "--grid"),
    (["roa", "--grid", " "], "--grid"),
    (["roa", "--samples", "10", "--box", ""], "--box"),
    (["roa", "--fixed", ""], "--fixed"),
    (["roa", "--dask-scheduler", ""], "--dask-scheduler"),
    (["robustness", "--factors", ""], "--factors"),
    (["compare", "--controllers", ""], "--controllers"),
    (["compare", "--controllers", ","], "--controllers"),
])
def test_empty_spec_is_an_error(argv, needle, folder, capsys, no_work):
    rc, _, err = run(argv, capsys)
    assert_one_line_error(rc, err, needle)
    assert "empty" in err or "at least one" in err or "not an address" in err


def test_roa_limit_overlay_needs_a_grid_plot_before_work(folder, capsys, no_work, monkeypatch):
    import atlas_balance.analysis.roa as R

    monkeypatch.setattr(R, "roa_samples", no_work)
    rc, _, err = run(["roa", "--samples", "10", "--limit-overlay", "--out", "x.npz", "--plot", "x.png"], capsys)
    assert_one_line_error(rc, err, "--limit-overlay")
    assert not (folder / "x.npz").exists()


# ------------------------------------------------------------------------- negative values


@pytest.mark.parametrize("argv,needles", [
    (["simulate", "--q2d", "-inf"], ("--q2d", "-inf", "not finite")),
    (["simulate", "--controller", "lqr", "--Q", "-1,1,1,1"], ("Q",)),
    (["simulate", "--lam=-1"], ("lam",)),
    (["simulate", "--lam", "-1"], ("lam",)),
    (["simulate", "--q1", "-2"], ("--q1", "-2")),
    (["simulate", "--q1", "-nan"], ("--q1", "not finite")),
    (["simulate", "--duration", "-1"], ("--duration",)),
    (["roa", "--grid", "q1=-0.1:0.1:3,q1d=-0.5:0.5:3", "--tau-max", "-5"], ("--tau-max", "-5")),
])
def test_negative_values_reach_the_value_checks(argv, needles, folder, capsys, no_work):
    rc, _, err = run(argv, capsys)
    assert_one_line_error(rc, err, *needles)
    assert "expected one argument" not in err


def test_negative_lean_is_accepted(folder, capsys):
    rc, out, err = run(["simulate", "--q1", "-0.05", "--duration", "0.05", "--json"], capsys)
    assert rc == 0, err
    assert '"final_state"' in out


# ------------------------------------------------------------------------- sizes, checked first


@pytest.mark.parametrize("argv,needles", [
    (["simulate", "--duration", "1e9"], ("1e+12 control steps", "limit of 5,000,000", "GB")),
    (["simulate", "--control-rate", "1e12"], ("control steps", "limit of 5,000,000", "GB")),
    (["simulate", "--physics-dt", "1e-12"], ("physics_dt", "at most 10000")),
    (["roa", "--grid", "q1=-0.1:0.1:10000000000,q1d=-0.5:0.5:81"], ("--grid", "limit of 4,000,000", "GB")),
    (["roa", "--samples", "100000000"], ("--samples", "100,000,000", "limit of 4,000,000", "GB")),
    (["roa", "--duration", "1e300"], ("control steps", "limit of 1,000,000,000")),
    (["tune", "--grid", "100000x100000"], ("100000x100000", "limit of 4,000,000", "GB")),
    (["tune", "--grid", "1000x1000", "--budget", "1000"], ("1,000 candidates", "limit of 500,000,000")),
    (["robustness", "--samples", "100000000"], ("100,000,002 test states", "limit of 10,000,000", "GB")),
    (["robustness", "--mc-samples", "100000000"], ("conditions", "limit of 10,000,000", "GB")),
])
def test_sizes_are_capped_before_anything_is_allocated(argv, needles, folder, capsys, monkeypatch):
    import numpy as np

    real_zeros, real_linspace = np.zeros, np.linspace

    def small(real):  # an allocation of more than 100 MB means the check came too late
        def f(*a, **k):
            out = real(*a, **k)
            assert out.nbytes < 1e8, "a huge array was allocated before the size check"
            return out
        return f

    monkeypatch.setattr(np, "zeros", small(real_zeros))
    monkeypatch.setattr(np, "linspace", small(real_linspace))
    rc, _, err = run(argv, capsys)
    assert_one_line_error(rc, err, *needles)
    assert "MemoryError" not in err


def test_library_size_checks_where_the_functions_start(seed_params):
    """Library users get the same caps (the command line only passes the values on)."""
    import numpy as np

    import atlas_balance as ab
    from atlas_balance import sizes
    from atlas_balance.analysis import roa as R
    from atlas_balance.analysis import robustness as RB
    from atlas_balance.analysis import tune as T
    from atlas_balance.errors import InputError
    from atlas_balance.simulation import SimulationError

    ctrl = ab.make_controller("sliding-pd", seed_params)
    with pytest.raises(SimulationError, match="limit of 5,000,000"):
        ab.simulate(seed_params, ctrl, (0.01, 0, 0, 0), 1e9)
    with pytest.raises(SimulationError, match="recorded run"):  # kept runs are recorded
        ab.simulate_batch(seed_params, ctrl, [(0.01, 0, 0, 0)], 6000.0, keep=[0])
    with pytest.raises(SimulationError, match="limit of 1,000,000,000"):
        ab.simulate_batch(seed_params, ctrl, [(0.01, 0, 0, 0)], 1e300)
    big = [("q1", np.linspace(-0.1, 0.1, 3000)), ("q1d", np.linspace(-0.5, 0.5, 3000))]
    with pytest.raises(R.RoaError, match="limit of 4,000,000"):
        R.roa_grid(seed_params, ctrl, big, 1.0)
    with pytest.raises(R.RoaError, match="limit of 4,000,000"):
        R.parse_grid("q1=-0.1:0.1:10000000000,q1d=-0.5:0.5:81")
    with pytest.raises(R.RoaError, match="limit of 4,000,000"):
        R.sample_states([("q1", -0.1, 0.1)], {}, 10**8, 0)
    with pytest.raises(T.TuneError, match="limit of 4,000,000"):
        T.grid_states(0.1, 0.5, (100_000, 100_000))
    with pytest.raises(T.TuneError, match="candidates"):
        T.tune(seed_params, "sliding-pd", states=np.zeros((1_000_000, 4)), budget=1000)
    with pytest.raises(RB.RobustnessError, match="limit of 10,000,000"):
        RB.make_test_states(0.03, 10**8)
    with pytest.raises(RB.RobustnessError, match="conditions"):
        RB.robustness_study(seed_params, "sliding-pd", states=np.full((10, 4), 0.01) * [1, 0, 0, 0],
                            mc_samples=10**8)
    for err in (SimulationError, R.RoaError, T.TuneError, RB.RobustnessError, sizes.SizeError):
        assert issubclass(err, InputError)


def test_long_recorded_run_within_the_cap_writes_a_streamed_csv(folder, capsys):
    rc, _, err = run(["simulate", "--duration", "20", "--control-rate", "200", "--out", "run.csv"], capsys)
    assert rc == 0, err
    lines = (folder / "run.csv").read_text().splitlines()
    assert lines[0].startswith("t_s,q1_rad") and len(lines) == 1 + 20 * 200 + 1
    assert (folder / "run.meta.json").is_file()


# ------------------------------------------------------------------------- robots that cannot be simulated

_INERTIAL = ("<inertial><mass value='{m}'/><origin xyz='0 0 {z}'/>"
             "<inertia ixx='{i}' iyy='{i}' izz='{i}' ixy='0' ixz='0' iyz='0'/></inertial>")


def mini_urdf(pelvis=(30, 0.1, 1), utorso=(50, 0.3, 2), foot=(2, 0, 0.01)) -> str:
    """Three links: pelvis (link 1) on the stance ankle r_leg_akx over r_foot, utorso (link 2)
    on back_bkx. Each mass is (mass, COM height, inertia) or None for no <inertial>."""
    def inertial(v):
        return "" if v is None else _INERTIAL.format(m=v[0], z=v[1], i=v[2])

    return f"""<robot name="mini">
  <link name="pelvis">{inertial(pelvis)}</link>
  <link name="r_foot">{inertial(foot)}<collision><origin xyz="0 0 -0.05"/>
    <geometry><box size="0.2 0.1 0.05"/></geometry></collision></link>
  <link name="utorso">{inertial(utorso)}</link>
  <joint name="r_leg_akx" type="revolute"><parent link="pelvis"/><child link="r_foot"/>
    <origin xyz="0 0 -1"/><axis xyz="1 0 0"/><limit lower="-0.8" upper="0.8" effort="100" velocity="10"/></joint>
  <joint name="back_bkx" type="revolute"><parent link="pelvis"/><child link="utorso"/>
    <origin xyz="0 0 0.1"/><axis xyz="1 0 0"/><limit lower="-0.5" upper="0.5" effort="300" velocity="10"/></joint>
</robot>"""


def test_mini_urdf_reduces(tmp_path, capsys):
    path = tmp_path / "mini.urdf"
    path.write_text(mini_urdf())
    rc, out, err = run(["identify", "--urdf", str(path), "--json"], capsys)
    assert rc == 0, err
    import json

    d = json.loads(out)
    assert d["m1"] == pytest.approx(30) and d["m2"] == pytest.approx(50) and d["Lc2"] == pytest.approx(0.3)


@pytest.mark.parametrize("kw,needles", [
    (dict(pelvis=None, utorso=None, foot=None), ("no mass", "'pelvis'", "'utorso'", "<inertial>")),
    (dict(pelvis=(0, 0.1, 0), utorso=(0, 0.3, 0), foot=(0, 0, 0)), ("no mass", "'pelvis'", "'utorso'")),
    (dict(utorso=(0, 0.3, 0)), ("no mass above joint 'back_bkx'", "'utorso'")),
    (dict(utorso=None), ("no mass above joint 'back_bkx'", "'utorso'")),
    (dict(pelvis=(0, 0.1, 0)), ("no mass between the stance ankle 'r_leg_akx'", "'pelvis'")),
    (dict(utorso=(50, 0.3, -2)), ("'utorso'", "negative inertia ixx=-2.0")),
])
def test_robot_that_cannot_be_simulated_is_named(kw, needles, tmp_path, capsys):
    import warnings

    path = tmp_path / "bad.urdf"
    path.write_text(mini_urdf(**kw))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # was: RuntimeWarnings and "Lc2=nan"
        rc, _, err = run(["identify", "--urdf", str(path)], capsys)
    assert_one_line_error(rc, err, "bad.urdf", *needles)
    assert "nan" not in err


def test_library_identify_raises_an_input_error(tmp_path):
    from atlas_balance.errors import InputError
    from atlas_balance.identification import identify, parse_urdf

    robot = parse_urdf(mini_urdf(pelvis=None, utorso=None, foot=None), source="mini")
    with pytest.raises(InputError, match="has no mass"):
        identify(robot)


# ------------------------------------------------------------------------- found by trying bad command lines


@pytest.mark.parametrize("argv,name", [
    (["simulate", "--duration", "0.01", "--out", "X.NPZ"], "X.NPZ"),
    (["roa", "--grid", "q1=-0.1:0.1:3,q1d=-0.5:0.5:3", "--duration", "0.01", "--out", "X.NPZ"], "X.NPZ"),
])
def test_upper_case_suffix_writes_exactly_that_file(argv, name, folder, capsys):
    """Was: numpy appended .npz to the temporary (.X.abc.NPZ.npz left beside an empty X.NPZ)."""
    import numpy as np

    before = set(contents(folder))
    rc, _, err = run(argv, capsys)
    assert rc == 0, err
    assert set(contents(folder)) - before == {name}
    with np.load(folder / name) as z:
        assert z.files


@pytest.mark.parametrize("argv,needles", [
    (["roa", "--workers", "100000"], ("--workers", "'100000'", "whole number in [1, ", "GB")),
    (["tune", "--workers", "1000", "--budget", "1", "--grid", "2"], ("--workers", "'1000'", "whole number in [1, ")),
    (["robustness", "--factors", ","], ("--factors", "names nothing")),
    (["limit", "--horizon", "1e300"], ("RK4 steps", "limit of 100,000")),
    (["limit", "--intervals", "1000000000", "--horizon", "1e9", "--step", "1"], ("n_intervals", "limit of 10,000")),
    (["identify", "--urdf", ""], ("URDF path is empty",)),
    (["roa", "--dask-scheduler", "tcp://127.0.0.1:1", "--dask-timeout", "1e300"], ("--dask-timeout",)),
])
def test_more_bad_values(argv, needles, folder, capsys):
    rc, _, err = run(argv, capsys)
    assert_one_line_error(rc, err, *needles)
    assert contents(folder) == sorted(["notes.txt", *[f"d{e}" for e in (".npz", ".csv", ".png", ".json", ".toml",
                                                                         ".gif", ".mp4")]])


@pytest.mark.parametrize("argv,needles", [
    (["roa", "--seed", "99999999999999999999", "--grid", "q1=-0.1:0.1:3,q1d=-0.5:0.5:3", "--duration", "0.01"],
     ("--seed", "'99999999999999999999'", "2**62")),  # not a numba OverflowError traceback
])
def test_seed_beyond_64_bits_is_refused(argv, needles, folder, capsys):
    rc, _, err = run(argv, capsys)
    assert_one_line_error(rc, err, *needles)


def test_library_seed_check(seed_params):
    import atlas_balance as ab
    from atlas_balance.simulation import SimulationError, SimulationOptions

    with pytest.raises(SimulationError, match="seed"):
        SimulationOptions(seed=2**64)
    with pytest.raises(SimulationError, match="seed"):
        ab.simulate_batch(seed_params, ab.make_controller("none", seed_params), [(0.01, 0, 0, 0)], 0.01, seed=2**63)


def test_too_many_limit_rays_are_refused_before_the_nlp_is_built(folder, capsys):
    """--limit-rays 100000 built casadi problems for minutes (and a SIGTERM cannot interrupt C
    code): the count is checked first."""
    rc, _, err = run(["roa", "--limit-rays", "100000", "--limit-overlay", "--grid", "q1=-0.1:0.1:3,q1d=-0.5:0.5:3",
                      "--duration", "0.01", "--plot", "x.png"], capsys)
    assert_one_line_error(rc, err, "--limit-rays", "'100000'", "360")
    assert not (folder / "x.png").exists()


@pytest.mark.parametrize("sig, code, line", [
    ("SIGTERM", 143, "atlas-balance: error: terminated (SIGTERM)"),
    ("SIGINT", 2, "atlas-balance: error: interrupted"),
])
def test_a_signal_whose_exception_a_c_extension_replaced_still_stops_in_order(sig, code, line):
    """rclpy's take_message turned the SIGTERM handler's exception into "RuntimeError: Unable to
    convert call argument" (the handler ran inside its conversion of a message): the command
    still exits as for the signal, with its one line and no traceback."""
    import signal as _signal
    import subprocess
    import sys

    code_text = (
        "import signal, sys, types\n"
        "from atlas_balance.cli import _run_guarded\n"
        "def func(args):\n"
        "    try:\n"
        f"        signal.raise_signal(signal.{sig})\n"
        "    except BaseException:\n"
        "        raise RuntimeError(\"Unable to convert call argument '0' to Python object\") from None\n"
        "sys.exit(_run_guarded(types.SimpleNamespace(func=func)))\n")
    r = subprocess.run([sys.executable, "-c", code_text], capture_output=True, text=True, timeout=120,
                       preexec_fn=lambda: _signal.signal(_signal.SIGINT, _signal.SIG_DFL))
    assert r.returncode == code, r.stderr
    assert r.stderr.strip().splitlines() == [line]
