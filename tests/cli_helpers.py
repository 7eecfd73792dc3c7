"""Running the command line from tests.

``run_main`` calls :func:`atlas_balance.cli.main` in this process (no interpreter start, no
imports: milliseconds per bad command line instead of a second or two) and returns what a
subprocess would: the exit status, stdout and stderr. argparse errors and ``--help`` leave
through ``sys.exit``; that is caught here and its code returned, as the interpreter would.

``run_subprocess`` is for the few tests where the process boundary is the point (the README's
commands, the installed entry point, ``python -m atlas_balance``, nothing written at import time):
it inherits this process's environment, so ``PYTHONPATH`` reaches the child.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class CliResult:
    """The fields of ``subprocess.CompletedProcess`` a test reads."""

    returncode: int
    stdout: str
    stderr: str


def run_main(*argv, cwd: str | os.PathLike | None = None) -> CliResult:
    """``atlas-balance *argv`` in this process, from the folder ``cwd`` (restored after)."""
    from atlas_balance.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        if cwd is not None:
            stack.enter_context(contextlib.chdir(cwd))
        stack.enter_context(contextlib.redirect_stdout(out))
        stack.enter_context(contextlib.redirect_stderr(err))
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse: exit 2 on a usage error, 0 after --help
            code = exc.code
            if code is not None and not isinstance(code, int):  # sys.exit("message")
                print(code, file=sys.stderr)
                code = 1
    return CliResult(0 if code is None else int(code), out.getvalue(), err.getvalue())


def run_subprocess(*argv, cwd=None, timeout: float = 600) -> subprocess.CompletedProcess:
    """``python -m atlas_balance *argv`` in a new interpreter (environment inherited)."""
    return subprocess.run([sys.executable, "-m", "atlas_balance", *map(str, argv)], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def entry_point() -> list[str]:
    """The installed ``atlas-balance`` script beside this interpreter (what a user types after
    ``pip install``), else ``python -m atlas_balance``."""
    script = Path(sys.executable).with_name("atlas-balance")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    found = shutil.which("atlas-balance")
    return [found] if found else [sys.executable, "-m", "atlas_balance"]


def error_line(result, *words) -> str:
    """The single stderr line of a refused command line (exit status 2, nothing on stdout, no
    traceback), checked to contain each of ``words``; returned for further checks."""
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert lines[0].startswith("atlas-balance: error:"), lines[0]
    assert result.stdout == "", result.stdout
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]
