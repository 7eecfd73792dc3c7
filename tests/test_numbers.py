"""The numbers in README.md and docs/*.md cannot drift: each marked number equals the measured
value in docs/numbers.json (written by scripts/doc_numbers.py), and the fast ones are measured
again here. The README's library example prints what its comment says."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("doc_numbers", REPO / "scripts" / "doc_numbers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


DN = _script()
NUMBERS = json.loads(DN.NUMBERS.read_text())


def test_every_marked_number_in_the_text_is_the_measured_one():
    seen = 0
    for path in DN.TEXTS:
        text = path.read_text()
        opened = text.count("<!--n:")
        assert opened == len(list(DN.MARK.finditer(text))), f"{path.name}: a marker whose key or end the script cannot read"
        for key, text in DN.marked(path.read_text()).items():
            assert key in NUMBERS, f"{path.name}: {key} is quoted but not in docs/numbers.json"
            assert text == NUMBERS[key]["text"], f"{path.name}: {key} says {text!r}, measured {NUMBERS[key]['text']!r}"
            seen += 1
    assert seen >= 60  # README's numbers are marked, not typed


NEEDS_URDF = {"measure_identify", "measure_gains_atlas", "measure_atlas_model"}


def test_every_fast_measure_is_checked_here():
    assert [f.__name__ for f in DN.FAST] == FAST_MEASURES


FAST_MEASURES = ["measure_note", "measure_capture", "measure_gains", "measure_gains_atlas", "measure_roa",
                 "measure_identify", "measure_atlas_model", "measure_limit3d", "measure_estimation",
                 "measure_estimation_3d"]


@pytest.mark.parametrize("measure", FAST_MEASURES)
def test_the_fast_numbers_measure_what_the_json_says(measure, request):
    if measure in NEEDS_URDF:
        request.getfixturevalue("atlas_urdf")  # skips with a reason when ../shared is absent
    if measure == "measure_atlas_model":
        pytest.importorskip("mujoco", reason="the MuJoCo extra is not installed")
    got = getattr(DN, measure)()
    assert got, f"{measure} measured nothing"
    for key, entry in got.items():
        assert entry["text"] == NUMBERS[key]["text"], f"{key}: measured {entry['text']}, docs/numbers.json {NUMBERS[key]['text']}"


def test_the_derived_numbers_follow_from_the_measured_ones():
    for key, entry in DN.derive(NUMBERS).items():
        assert entry["text"] == NUMBERS[key]["text"], f"{key}: derived {entry['text']}, docs/numbers.json {NUMBERS[key]['text']}"


def test_a_robustness_sweep_reads_as_grouped_levels():
    text = DN.sweep_text([0.7, 0.8, 0.9, 1.0, 1.1, 1.3], [0.0, 0.0, 1.0, 1.0, 1.0, 0.7])
    assert text == "0.7–0.8: 0, 0.9–1.1: 1, 1.3: 0.7"
    assert DN.sweep_text([None, 1.5, 0.6, 0.2], [1.0, 1.0, 1.0, 0.6], unit="× peak") == \
        "no limit to 0.6 × peak: 1, 0.2 × peak: 0.6"
    sweep = {"levels": [0.9, 0.95, 1.0, 1.05, 1.1], "success_rate": [0.0, 1.0, 1.0, 0.9, 0.0]}
    assert DN.param_tolerance(sweep) == pytest.approx(0.05)


def test_formatting_never_prints_minus_zero():
    assert DN.fmt(-0.00001, ".4f") == "0.0000" and DN.fmt(-0.3, ".1f") == "-0.3" and DN.fmt(None, ".2f") == "–"
    assert DN.fmt(-1.3131, ".3fu") == "−1.313" and DN.fmt(-0.00001, ".2fu") == "0.00"


def test_the_readme_library_example_prints_what_it_says():
    readme = (REPO / "README.md").read_text()
    block = re.search(r"## Using the library\n\n```python\n(.*?)```", readme, flags=re.S).group(1)
    promised = re.search(r"# (balanced [\d. ]+)", block).group(1).strip()
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(compile(block, "README.md", "exec"), {})
    printed = buf.getvalue().split()
    status, settle, tau = (w.rstrip(".") for w in promised.split())
    assert printed[0] == status and printed[1].startswith(settle) and printed[2].startswith(tau)
