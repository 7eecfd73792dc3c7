"""``identify`` and ``atlas`` subcommands: outputs, params files usable by --params, and exit
status 2 with one line for bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_helpers import error_line, run_main
from figcheck import assert_png_size, legend_texts, png_shape

from atlas_balance.cli import main


def _savefig_dpi():
    import matplotlib

    dpi = matplotlib.rcParams["savefig.dpi"]
    return matplotlib.rcParams["figure.dpi"] if dpi == "figure" else dpi


def _err(capsys):
    err = capsys.readouterr().err
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


BAD_URDFS = {
    "missing": None,
    "malformed": "<robot><link name='a'>",
    "no_joints": "<robot name='r'><link name='pelvis'><inertial><mass value='1'/>"
                 "<inertia ixx='1' iyy='1' izz='1'/></inertial></link></robot>",
    "not_robot": "<sdf/>",
}


@pytest.mark.parametrize("cmd", ["identify", "atlas"])
@pytest.mark.parametrize("case", sorted(BAD_URDFS))
def test_bad_urdf_exit_2(cmd, case, tmp_path, capsys):
    path = tmp_path / f"{case}.urdf"
    if BAD_URDFS[case] is not None:
        path.write_text(BAD_URDFS[case])
    if cmd == "atlas":
        pytest.importorskip("mujoco")
    assert main([cmd, "--urdf", str(path)]) == 2
    line = _err(capsys)
    assert line.startswith("atlas-balance: error:")
    assert str(path) in line or "r_leg_akx" in line


@pytest.mark.parametrize("cmd", ["identify", "atlas"])
def test_unknown_stance_exit_2(cmd, atlas_urdf, capsys):
    assert main([cmd, "--urdf", str(atlas_urdf), "--stance", "middle"]) == 2
    assert "'middle'" in _err(capsys)


@pytest.mark.parametrize("argv, word", [
    (["--posture", "sideways"], "sideways"),
    (["--out", "p.txt"], "p.txt"),
    (["--lift", "nan"], "nan"),
])
def test_identify_bad_options(argv, word, atlas_urdf, tmp_path):
    error_line(run_main("identify", "--urdf", atlas_urdf, *argv, cwd=tmp_path), word)


@pytest.mark.parametrize("argv, word", [
    (["--controller", "pid"], "pid"),
    (["--lean", "abc"], "abc"),
    (["--lean", "0.5"], "0.5"),
    (["--duration", "-1"], "-1"),
    (["--out", "run.csv"], "run.csv"),
    (["--video", "run.avi"], "run.avi"),
    (["--lean-bias", "0.3"], "--lean-bias"),
    (["--lean-bias", "nan"], "'nan'"),
    (["--lean-noise", "-0.1"], "--lean-noise"),
    (["--lean-rate-noise", "inf"], "--lean-rate-noise"),
    (["--delay", "-1"], "--delay"),
    (["--delay", "0.1"], "delay=0.1 exceeds 63 control periods"),
    (["--seed", "-1"], "--seed"),
])
def test_atlas_bad_options(argv, word, atlas_urdf):
    error_line(run_main("atlas", "--urdf", atlas_urdf, *argv), word)


@pytest.mark.slow  # four 3D runs with their acrobot predictions (a few seconds on a slow machine)
def test_atlas_json_reports_the_true_final_pose_and_the_measurement(atlas_urdf, mujoco, tmp_path, capsys):
    """atlas --json: final_q1/final_q2 are the recorded run's last lean and waist (the true ones,
    whatever the controller measured), the measurement options are in the summary, and each
    flag reaches the run: a 5 ms delay, a bias, a seeded noise each move the robot elsewhere."""
    def run(*extra):
        npz = tmp_path / "run.npz"
        assert main(["atlas", "--urdf", str(atlas_urdf), "--lean", "0.005", "--duration", "1.5", "--json",
                     "--out", str(npz), *extra]) == 0
        d = json.loads(capsys.readouterr().out)
        with np.load(npz) as r:
            assert (d["final_q1"], d["final_q2"]) == (float(r["q"][-1, 0]), float(r["q"][-1, 1]))
        return d

    plain = run()
    late = run("--delay", "0.005")
    noisy = run("--lean-noise", "0.001", "--lean-rate-noise", "0.01", "--seed", "3")
    biased = run("--lean-bias", "0.002")
    assert plain["measurement"]["delay_ticks"] == 0 and late["measurement"]["delay_ticks"] == 5
    assert late["measurement"]["delay"] == 0.005 and biased["measurement"]["lean_bias"] == 0.002
    assert (noisy["measurement"]["lean_noise"], noisy["measurement"]["seed"]) == (0.001, 3)
    assert abs(plain["final_q1"] - plain["final_state"][0]) == 0.0 and abs(plain["final_q1"]) < 0.02
    for other in (late, noisy, biased):
        assert (other["final_q1"], other["final_q2"]) != (plain["final_q1"], plain["final_q2"])


def test_identify_json_and_params_file(atlas_urdf, tmp_path, capsys):
    out = tmp_path / "atlas.toml"
    assert main(["identify", "--urdf", str(atlas_urdf), "--out", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for k in ("L1", "m1", "Lc1", "Ic1", "m2", "Lc2", "Ic2", "total_mass", "M12_M11", "Kg1", "Kg2",
              "waist_limits", "posture_offset", "com_exit_lean"):
        assert k in d, k
    assert d["total_mass"] == pytest.approx(174.308, abs=1e-3)
    assert d["waist_limits"]["effort"] == 300.0
    assert d["posture_offset"] == pytest.approx(-0.0974, abs=1e-3)
    # the file works with --params
    assert main(["simulate", "--params", str(out), "--q1", "0.005", "--duration", "0.2", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["params"]["m2"] == pytest.approx(d["m2"])
    js = tmp_path / "atlas.json"
    assert main(["identify", "--urdf", str(atlas_urdf), "--posture", "arms-down", "--out", str(js)]) == 0
    capsys.readouterr()
    from atlas_balance import load_params

    assert load_params(str(js)).Ic2 < d["Ic2"]


def test_atlas_json(atlas_urdf, mujoco, tmp_path, capsys):
    npz = tmp_path / "run.npz"
    png = tmp_path / "run.png"
    assert main(["atlas", "--urdf", str(atlas_urdf), "--controller", "lqr", "--lean", "0.005",
                 "--duration", "1.5", "--json", "--out", str(npz), "--plot", str(png)]) == 0
    d = json.loads(capsys.readouterr().out)
    for k in ("status", "max_abs_back_bkx", "max_abs_back_torque", "max_abs_ankle_torque",
              "acrobot_prediction", "real_time_factor"):
        assert k in d, k
    assert d["max_abs_ankle_torque"] == 0.0
    assert d["max_abs_back_bkx"] < 0.5236
    assert d["status"] in ("balanced", "unsettled")
    from atlas_balance import load_run

    meta, cols = load_run(npz)  # the same metadata as simulate's runs
    assert meta["controller"] == "lqr" and meta["lean"] == 0.005 and meta["status"] == d["status"]
    assert meta["gains"]["R"] == 0.1 and meta["identified_params"]["robot"] == "atlas"
    assert cols["q"].shape == (len(cols["t"]), 2)
    with np.load(npz) as run:  # the recorded run: 1.5 s from the requested lean, as summarised
        n = len(run["t"])
        assert run["t"][-1] == pytest.approx(1.5, abs=0.02) and run["q"].shape == (n, 2)
        assert run["q"][0, 0] == pytest.approx(0.005, abs=2e-3)
        assert str(run["status"]) == d["status"]
        assert np.max(np.abs(run["back_torque"])) == pytest.approx(d["max_abs_back_torque"])
        assert np.all(run["ankle_torque"] == 0.0)
    assert_png_size(png, 8, 9, _savefig_dpi())  # decoded: plot_atlas_run's three panels


def test_mujoco_missing_is_a_one_line_error(atlas_urdf, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco -> ImportError
    assert main(["atlas", "--urdf", str(atlas_urdf), "--duration", "0.1"]) == 2
    assert "install atlas-balance[mujoco]" in _err(capsys)
    assert main(["identify", "--urdf", str(atlas_urdf), "--measure"]) == 2
    assert "install atlas-balance[mujoco]" in _err(capsys)
    # the computed reduction itself needs no MuJoCo
    assert main(["identify", "--urdf", str(atlas_urdf), "--json"]) == 0


def test_atlas_video_png(atlas_urdf, mujoco, tmp_path, capsys):
    png = tmp_path / "v.png"
    assert main(["atlas", "--urdf", str(atlas_urdf), "--controller", "none", "--lean", "0.005",
                 "--duration", "0.3", "--video", str(png), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert png.stat().st_size > 1000
    assert str(png) in d["video"]
    # decoded: 8 frames side by side, MuJoCo-rendered (640 x 480 each) or the stick-figure strip
    size = {"MuJoCo-rendered": (480, 8 * 640), "stick-figure": (3 * _savefig_dpi(), 16 * _savefig_dpi())}
    kind = "MuJoCo-rendered" if "MuJoCo-rendered strip" in d["video"] else "stick-figure"
    h, w = png_shape(png)
    assert abs(h - size[kind][0]) <= 1 and abs(w - size[kind][1]) <= 1, (d["video"], h, w)


# --- the Atlas figures, from made-up runs (no MuJoCo needed) ---------------------------------
def _atlas_run():
    from types import SimpleNamespace

    t = np.linspace(0.0, 2.0, 201)
    return SimpleNamespace(t=t, q=np.stack([0.01 * np.cos(3 * t), 0.2 * np.sin(3 * t)], 1),
                           waist_limits=(-0.5, 0.6), controller="lqr", lean=0.005, push=-2.0,
                           status="balanced", back_torque=50 * np.sin(t), ankle_torque=0 * t,
                           com_y=0.01 * np.cos(t), foot_edges=(-0.06, 0.07))


def test_plot_atlas_run_figure(tmp_path):
    import matplotlib.pyplot as plt

    from atlas_balance.plotting import close_figure
    from atlas_balance.plotting.atlas_plots import plot_atlas_run

    r = _atlas_run()
    fig = plot_atlas_run(r, tmp_path / "a.png", {"status": "fell"})
    angles, torques, com = fig.axes
    assert angles.get_title() == "lqr: lean +0.0050 rad, push -2.0 N s -> balanced (acrobot: fell)"
    q1, q2, hi, lo = angles.get_lines()
    np.testing.assert_array_equal(q1.get_xdata(), r.t)
    np.testing.assert_array_equal(q2.get_ydata(), r.q[:, 1])
    assert list(hi.get_ydata()) == [0.6, 0.6] and list(lo.get_ydata()) == [-0.5, -0.5]
    assert legend_texts(angles) == ["q1 (lean from balanced pose)", "q2 (waist)", "back_bkx limits (as q2)"]
    np.testing.assert_array_equal(torques.get_lines()[0].get_ydata(), r.back_torque)
    assert legend_texts(torques) == ["back_bkx torque", "stance ankle roll torque"]
    assert [list(line.get_ydata()) for line in com.get_lines()[1:]] == [[-0.06, -0.06], [0.07, 0.07]]
    assert com.get_xlabel() == "t [s]"
    assert_png_size(tmp_path / "a.png", 8, 9, _savefig_dpi())
    close_figure(fig)
    fig = plot_atlas_run(r)  # no prediction, no file
    assert fig.axes[0].get_title().endswith("-> balanced") and list(tmp_path.iterdir()) == [tmp_path / "a.png"]
    close_figure(fig)
    given = plt.figure()
    assert plot_atlas_run(r, fig=given) is given and len(given.axes) == 3
    plt.close(given)


def _frames():
    parents = [0, 0, 1, 2, 2]
    frames = [(k * 0.05, np.array([[0, 0, 0], [0, 0.01 * k, 0.1], [0, 0.02 * k, 0.9], [0, 0.3, 1.2],
                                   [0, -0.3, 1.2]], float)) for k in range(10)]
    return frames, parents


def test_stick_animation_strip_and_gif(tmp_path):
    import matplotlib.pyplot as plt

    from atlas_balance.plotting.atlas_plots import stick_animation

    frames, parents = _frames()
    before = set(plt.get_fignums())
    note = stick_animation(frames, parents, tmp_path / "s.png")
    assert note == f"stick-figure strip {tmp_path / 's.png'} (PNG, 8 frames)"
    h, w = png_shape(tmp_path / "s.png")  # 8 panels of 2 x 3 in
    assert abs(h - 3 * _savefig_dpi()) <= 1 and abs(w - 16 * _savefig_dpi()) <= 1
    note = stick_animation(frames, parents, tmp_path / "s.gif", fps=10)
    if note.startswith("stick-figure animation"):
        from PIL import Image

        with Image.open(tmp_path / "s.gif") as im:
            assert im.n_frames == len(frames) and im.size == (400, 500)  # 4 x 5 in at 100 dpi
    assert set(plt.get_fignums()) == before  # an animation writer closes what it drew


def test_save_frames_video(tmp_path):
    import shutil

    if shutil.which("ffmpeg") is None:
        pytest.skip("ffmpeg not installed")
    from atlas_balance.plotting.atlas_plots import save_frames_video

    images = [np.full((40, 32, 3), 20 * k, np.uint8) for k in range(5)]
    save_frames_video(images, tmp_path / "v.mp4", fps=5)
    assert (tmp_path / "v.mp4").stat().st_size > 0


def _small_robot(without: str = "") -> str:
    """A URDF with the joints identify and atlas stand on (both ankle rolls, back_bkx), one
    of them (``without``) left out."""
    inertial = "<inertial><mass value='1'/><inertia ixx='0.1' iyy='0.1' izz='0.1'/></inertial>"
    links = "".join(f"<link name='{n}'>{inertial}</link>" for n in ("pelvis", "utorso", "r_foot", "l_foot"))
    joints = {"back_bkx": ("pelvis", "utorso"), "r_leg_akx": ("pelvis", "r_foot"), "l_leg_akx": ("pelvis", "l_foot")}
    text = "".join(f"<joint name='{n}' type='revolute'><parent link='{p}'/><child link='{c}'/><axis xyz='1 0 0'/>"
                   f"<limit lower='-1' upper='1' effort='100' velocity='5'/></joint>"
                   for n, (p, c) in joints.items() if n != without)
    return f"<robot name='small'>{links}{text}</robot>"


@pytest.mark.parametrize("cmd", ["identify", "atlas"])
@pytest.mark.parametrize("without, stance, words", [
    ("back_bkx", "right", ["has no joint 'back_bkx'", "waist"]),
    ("r_leg_akx", "right", ["has no joint 'r_leg_akx'", "right ankle roll"]),
    ("l_leg_akx", "left", ["has no joint 'l_leg_akx'", "left ankle roll", "--stance left"]),
])
def test_a_urdf_without_a_joint_the_acrobot_needs_names_the_joint(cmd, without, stance, words, tmp_path, capsys):
    if cmd == "atlas":
        pytest.importorskip("mujoco")
    path = tmp_path / "robot.urdf"
    path.write_text(_small_robot(without))
    assert main([cmd, "--urdf", str(path), "--stance", stance]) == 2
    line = _err(capsys)
    assert "root link" not in line and str(path) in line
    for w in words:
        assert w in line, (w, line)


@pytest.mark.parametrize("cmd", ["identify", "atlas"])
def test_a_folder_given_as_urdf_is_called_a_folder(cmd, tmp_path, capsys):
    if cmd == "atlas":
        pytest.importorskip("mujoco")
    assert main([cmd, "--urdf", str(tmp_path)]) == 2
    line = _err(capsys)
    assert "is a folder" in line and "does not exist" not in line
