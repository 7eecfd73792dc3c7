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
        for key, text in DN.marked(path.read_text()).items():
            assert key in NUMBERS, f"{path.name}: {key} is quoted but not in docs/numbers.json"
            assert text == NUMBERS[key]["text"], f"{path.name}: {key} says {text!r}, measured {NUMBERS[key]['text']!r}"
            seen += 1
    assert seen >= 60  # README's numbers are marked, not typed


@pytest.mark.parametrize("measure", ["measure_note", "measure_roa", "measure_identify"])
def test_the_fast_numbers_measure_what_the_json_says(measure, request):
    if measure == "measure_identify":
        request.getfixturevalue("atlas_urdf")  # skips with a reason when ../shared is absent
    got = getattr(DN, measure)()
    assert got, f"{measure} measured nothing"
    for key, entry in got.items():
        assert entry["text"] == NUMBERS[key]["text"], f"{key}: measured {entry['text']}, docs/numbers.json {NUMBERS[key]['text']}"


def test_formatting_never_prints_minus_zero():
    assert DN.fmt(-0.00001, ".4f") == "0.0000" and DN.fmt(-0.3, ".1f") == "-0.3" and DN.fmt(None, ".2f") == "–"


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
