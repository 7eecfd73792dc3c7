"""docs/extending.md is true: its examples, run as written, give what the page says — a plain
Python controller balances, and a compiled controller added in one module with one registry
entry runs in the compiled loops (the same trajectory as the built-in LQR with its gain) and is
offered by the command line."""

from __future__ import annotations

import contextlib
import io
import re
import sys
from pathlib import Path

import numpy as np

DOC = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def _blocks():
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def _run(code: str, namespace=None) -> tuple[str, dict]:
    ns = {} if namespace is None else namespace
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(compile(code, str(DOC), "exec"), ns)
    return buf.getvalue(), ns


def test_the_page_has_its_three_examples():
    assert len(_blocks()) == 3


def test_plain_python_controller_example():
    out, ns = _run(_blocks()[0])
    assert out.strip() == "balanced"
    assert ns["run"].max_abs_tau2 > 0  # it really acted


def test_compiled_controller_example(tmp_path, monkeypatch):
    module, use = _blocks()[1], _blocks()[2]
    (tmp_path / "my_feedback.py").write_text(module)
    monkeypatch.syspath_prepend(str(tmp_path))
    from atlas_balance.controllers import registry

    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))  # leave no entry behind
    try:
        out, ns = _run(use)
        assert out.strip() == "balanced"
        import atlas_balance as ab
        from atlas_balance.controllers import compiled_kernel

        mine, lqr, params = ns["mine"], ns["lqr"], ns["params"]
        assert compiled_kernel(mine) is not None  # the compiled path, not the Python loop
        ref = ab.simulate(params, lqr, (0.01, 0, 0, 0), 6.0, tau_max=80.0)
        np.testing.assert_array_equal(ns["run"].q, ref.q)  # same arithmetic, bit for bit
        X = np.array([[0.01, 0, 0, 0], [-0.02, 0, 0.1, 0]])
        np.testing.assert_array_equal(ab.simulate_batch(params, mine, X, 2.0).final_state,
                                      ab.simulate_batch(params, lqr, X, 2.0).final_state)
        # the command line now offers it, with a flag per gain
        from atlas_balance.cli import main

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            code = main(["simulate", "--controller", "my-feedback", "--q1", "0.01", "--k-q1", "-60", "--json"])
        assert code == 0 and '"controller": "my-feedback"' in buf.getvalue()
    finally:
        sys.modules.pop("my_feedback", None)
