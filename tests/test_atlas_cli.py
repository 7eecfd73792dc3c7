"""``identify`` and ``atlas`` subcommands: outputs, params files usable by --params, and exit
status 2 with one line for bad input."""

from __future__ import annotations

import json

import pytest

from atlas_balance.cli import main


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
def test_identify_bad_options(argv, word, atlas_urdf, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["identify", "--urdf", str(atlas_urdf), *argv]) == 2
    assert word in _err(capsys)


@pytest.mark.parametrize("argv, word", [
    (["--controller", "pid"], "pid"),
    (["--lean", "abc"], "abc"),
    (["--lean", "0.5"], "0.5"),
    (["--duration", "-1"], "-1"),
    (["--out", "run.csv"], "run.csv"),
    (["--video", "run.avi"], "run.avi"),
])
def test_atlas_bad_options(argv, word, atlas_urdf, capsys):
    assert main(["atlas", "--urdf", str(atlas_urdf), *argv]) == 2
    assert word in _err(capsys)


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
    assert npz.stat().st_size > 0 and png.stat().st_size > 0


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
