"""The estimation study on the whole robot (scripts/estimation_study.py): its flags are refused in
one line before any work, its figure draws what the result holds, its targets read the numbers
they name, and (slow, with MuJoCo and the Atlas URDF) one case runs through the study's function
and the library's caught_range."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from figcheck import assert_png_size, close_all, legend_texts, no_new_pyplot_figures

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "estimation_study.py"


@pytest.fixture(scope="module")
def study():
    name = "estimation_study_script"
    spec = importlib.util.spec_from_file_location(name, SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # its dataclasses look their module up
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(name, None)


@pytest.mark.parametrize("extra, word", [
    (["--cases", "nominal,bogus"], "'bogus'"),
    (["--cases", ","], "names no case"),
    (["--variants", "tomorrow"], "--variants"),
    (["--seeds", "0"], "--seeds"),
    (["--iterations", "13"], "--iterations"),
    (["--iterations", "two"], "--iterations"),
    (["--workers", "0"], "--workers"),
    (["--plot", "figure.svg"], ".png"),
    (["--urdf", "/nonexistent/atlas.urdf"], "--urdf"),
    (["--out", "/nonexistent/folder/r.json"], "--out"),
])
def test_bad_input_is_refused_in_one_line_and_writes_nothing(study, tmp_path, capsys, monkeypatch, extra, word):
    monkeypatch.chdir(tmp_path)

    def no_work(*a, **k):
        raise AssertionError("the study started before its flags were checked")

    monkeypatch.setattr(study, "run_study", no_work)
    urdf = tmp_path / "robot.urdf"
    urdf.write_text("<robot name='x'/>")
    out, plot = tmp_path / "r.json", tmp_path / "r.png"
    argv = ["--urdf", str(urdf), "--out", str(out), "--plot", str(plot), *extra]  # a later flag wins
    rc = _main(study, argv)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("atlas-balance: error:") and word in err[0], err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.urdf"]


def _main(study, argv) -> int:
    """The script's exit status (argparse's refusals leave through SystemExit)."""
    try:
        return study.main(argv)
    except SystemExit as exc:
        return exc.code


def _result(study):
    """A small result as run_study writes it: two cases, the second without the estimator run."""
    def side(caught, rests, probe=None):
        n = 0 if rests is None else 6
        s = {"caught": caught, "rests": rests, "caught_runs": n, "resting_runs": round(n * (rests or 0))}
        if probe is not None:
            s["probe"] = probe
        return s

    probe = [{"seed": 0, "lean": 0.005, "status": "balanced", "final_q1": 0.0011, "final_q2": -0.0066}]
    probe_r = [{"seed": 0, "lean": -0.005, "status": "balanced", "final_q1": 0.0016, "final_q2": -0.0091}]
    cases = [
        {"key": "nominal", "name": "nominal", "label": "nominal",
         "variants": {"today": {"left": side(0.013125, 1.0), "right": side(0.0135, 1.0)},
                      "estimator": {"left": side(0.012750, 1.0), "right": side(0.013125, 5 / 6)}}},
        {"key": "noise", "name": "IMU noise 2 mrad, 20 mrad/s", "label": "noise",
         "variants": {"today": {"left": side(0.0, None), "right": side(0.0, None)},
                      "estimator": {"left": side(0.012, 1.0), "right": side(0.012, 1.0)}}},
        {"key": "bias_plus", "name": "lean bias +2 mrad", "label": "bias +2 mrad",
         "variants": {"today": {"left": side(0.0105, 0.0), "right": side(0.0129, 0.0)},
                      "estimator": {"left": side(0.0131, 1.0, probe), "right": side(0.0131, 1.0, probe_r)}}},
    ]
    r = {"controller": "limit-aware", "duration": 6.0, "resolution": 0.024 / 64, "variants": study.VARIANTS,
         "cases": cases}
    r["targets"] = study.check_targets(r)
    return r


def test_targets_read_the_numbers_they_name(study):
    t = {x["case"]: x for x in _result(study)["targets"]}
    assert t["nominal"]["pass"] is True  # 12.750 >= 0.95 x 13.1 = 12.445 and 13.125 >= 0.95 x 13.5 = 12.825
    assert t["nominal"]["today"]["pass"] is True
    noise = t["noise"]["estimator"]
    assert t["noise"]["pass"] is False  # the left's 12.0 >= 11.8 and all at rest, the right's 12.0 < 12.2
    assert noise["numbers"]["caught_left"] == 0.012 and noise["numbers"]["rests"] == 1.0
    assert noise["why"] == "right 0.01200 < 0.01220"
    assert t["noise"]["today"]["pass"] is False and "at rest 0/0 caught runs" in t["noise"]["today"]["why"]
    assert t["bias_plus"]["pass"] is True  # balanced from 5 mrad, within 2 mrad and 0.02 rad
    assert t["bias_plus"]["today"]["pass"] is False and "no run from the probe lean" in t["bias_plus"]["today"]["why"]
    assert t["delay"]["pass"] is None and t["delay"]["estimator"]["why"] == "not run"


def test_figure_draws_each_case_and_variant_with_the_targets(study, tmp_path):
    from atlas_balance.plotting import close_figure
    from atlas_balance.plotting.estimation_plots import plot_study_ranges

    r = _result(study)
    path = tmp_path / "e.png"
    with no_new_pyplot_figures():
        fig = plot_study_ranges(r, path)
        close_figure(fig)
    assert_png_size(path, 12, 7.5, 110)
    try:
        fig = plot_study_ranges(r)
        top, bottom = fig.axes
        assert legend_texts(top) == ["target (caught >=)", "today (raw IMU lean)", "with the estimator (kf)"]
        bars = [p for p in top.patches]
        assert len(bars) == 2 * len(r["cases"])
        heights = sorted(round(b.get_height(), 6) for b in bars)
        assert heights == sorted(round(1e3 * c["variants"][v]["left"]["caught"], 6)
                                 for c in r["cases"] for v in ("today", "estimator"))
        assert [t.get_text() for t in bottom.get_xticklabels()] == ["nominal", "noise", "bias +2 mrad"]
        texts = {t.get_text() for t in top.texts}
        assert {"100%", "0%", "0.0"} <= texts  # the shares at rest, and a bar of nothing caught
        assert "83%" in {t.get_text() for t in bottom.texts}
        json.dumps(r, allow_nan=False)
    finally:
        close_all()


def test_a_case_outside_the_study_is_refused_before_any_run():
    from atlas_balance.atlas.robustness import RobustnessCase
    from atlas_balance.errors import InputError

    for bad in (-1e-3, 0.051, float("nan"), float("inf")):
        with pytest.raises(InputError, match="delay"):
            RobustnessCase("x", delay=bad).check()
    RobustnessCase("x", delay=0.05).check()
    assert not RobustnessCase("x", lean_bias=1e-3).noisy and RobustnessCase("x", lean_rate_noise=1e-3).noisy


@pytest.mark.slow
def test_the_nominal_case_through_the_study(study, atlas_urdf, mujoco, tmp_path, capsys):
    """--cases nominal --quick through main: both variants bisected per side (3 halvings of
    [0, 0.024]: 12 mrad is inside limit-aware's ~13 mrad, 18 and 15 mrad are not), the runs at
    1, 0.9, 0.5 x the caught lean at rest, the JSON and the figure written, the targets reported."""
    out, plot = tmp_path / "e.json", tmp_path / "e.png"
    rc = study.main(["--urdf", str(atlas_urdf), "--cases", "nominal", "--quick", "--workers", "1",
                     "--out", str(out), "--plot", str(plot)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    r = json.loads(out.read_text())
    assert [c["key"] for c in r["cases"]] == ["nominal"] and r["iterations"] == 3
    for variant in ("today", "estimator"):
        for side, sgn in (("left", 1.0), ("right", -1.0)):
            s = r["cases"][0]["variants"][variant][side]
            assert s["caught"] == pytest.approx(0.012)
            assert [b["lean"] for b in s["bisection"]] == pytest.approx([sgn * 0.012, sgn * 0.018, sgn * 0.015])
            assert [x["fraction"] for x in s["runs"]] == [1.0, 0.9, 0.5]  # one seed: noise-free
            assert s["rests"] == 1.0 and all(x["status"] == "balanced" for x in s["runs"])
    nominal = next(t for t in r["targets"] if t["case"] == "nominal")
    assert nominal["pass"] is False  # 12 mrad at 3 mrad resolution: below 0.95 x 13.1
    assert "FAIL    nominal" in cap.out and "not run" in cap.out
    assert_png_size(plot, 12, 7.5, 110)
