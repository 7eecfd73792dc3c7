"""atlas_balance.output: atomic writes, strict JSON, and output paths refused up front with an
InputError naming the path (never a traceback, never a temporary file left behind)."""

from __future__ import annotations

import errno
import json
import math
import os

import numpy as np
import pytest

from atlas_balance.errors import InputError
from atlas_balance.output import (
    OutputPathError, atomic_path, atomic_write, check_output_path, json_clean, save_json,
)


def _leftovers(folder):
    return [p.name for p in folder.iterdir() if p.name.startswith(".")]


@pytest.fixture
def read_only_dir(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    yield d
    d.chmod(0o700)


def _skip_if_writable(d):
    if os.access(d, os.W_OK):  # root ignores the mode bits
        pytest.skip(f"{d} (mode 0o500) is still writable for this user (root?)")


def test_output_path_error_is_an_input_error():
    assert issubclass(OutputPathError, InputError)


def test_json_clean_and_save_json(tmp_path):
    obj = {"a": math.inf, "b": [1.0, math.nan, np.float64(2.5)], 3: np.array([1, 2]), "c": "x"}
    assert json_clean(obj) == {"a": None, "b": [1.0, None, 2.5], "3": [1, 2], "c": "x"}
    p = tmp_path / "r.json"
    save_json(p, obj)
    assert json.loads(p.read_text()) == json_clean(obj)
    assert "NaN" not in p.read_text() and "Infinity" not in p.read_text()
    assert _leftovers(tmp_path) == []


def test_atomic_write_and_path_write_on_success_only(tmp_path):
    p = tmp_path / "x.bin"
    with atomic_write(p) as fh:
        fh.write(b"abc")
    assert p.read_bytes() == b"abc"
    with pytest.raises(RuntimeError):
        with atomic_write(p) as fh:
            fh.write(b"half")
            raise RuntimeError("saver failed")
    assert p.read_bytes() == b"abc"  # the old file stands, no temporary left
    q = tmp_path / "y.npz"
    with atomic_path(q) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".npz" and tmp != q
        np.savez(tmp, a=np.arange(3))
    with np.load(q) as z:
        assert z["a"].tolist() == [0, 1, 2]
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "z.csv") as tmp:
            tmp.write_text("half")
            raise RuntimeError("saver failed")
    assert not (tmp_path / "z.csv").exists()
    assert _leftovers(tmp_path) == []


def test_atomic_output_has_plain_open_permissions(tmp_path):
    mask = os.umask(0o022)
    try:
        with atomic_path(tmp_path / "m.csv") as tmp:
            tmp.write_text("1\n")
    finally:
        os.umask(mask)
    assert (tmp_path / "m.csv").stat().st_mode & 0o777 == 0o644


def test_missing_folder_keeps_its_message(tmp_path):
    p = tmp_path / "nope" / "x.csv"
    for opener in (lambda: atomic_write(p), lambda: atomic_path(p)):
        with pytest.raises(OutputPathError, match=r"output folder '.*nope' does not exist"):
            with opener():
                pass
    with pytest.raises(OutputPathError, match=r"--out '.*nope/x.csv': output folder '.*nope' does not exist"):
        check_output_path(p, "--out")


def test_parent_is_a_file(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("hello")
    for p in (notes / "x.csv", notes / "sub" / "x.csv"):
        with pytest.raises(OutputPathError, match=r"--out '.*notes.txt/.*x.csv': '.*notes.txt' is a file, not a folder"):
            check_output_path(p, "--out")
        for opener in (lambda: atomic_write(p), lambda: atomic_path(p)):
            with pytest.raises(OutputPathError, match=r"cannot write '.*x.csv': '.*notes.txt' is a file"):
                with opener():
                    pass
    assert notes.read_text() == "hello"
    assert _leftovers(tmp_path) == []


def test_path_is_a_folder(tmp_path):
    d = tmp_path / "d.npz"
    d.mkdir()
    with pytest.raises(OutputPathError, match=r"--out '.*d.npz': is a folder, not a file"):
        check_output_path(d, "--out")
    with pytest.raises(OutputPathError, match=r"cannot write '.*d.npz': it is a folder"):
        with atomic_path(d) as tmp:
            np.savez(tmp, a=1)
    with pytest.raises(OutputPathError, match=r"cannot write '.*d.npz': it is a folder"):
        with atomic_write(d) as fh:
            fh.write(b"x")
    assert d.is_dir() and _leftovers(tmp_path) == []


def test_folder_becoming_a_folder_mid_write_is_reported(tmp_path):
    """The target turning into a folder while the saver runs: the rename fails with
    IsADirectoryError, reported as OutputPathError, and the temporary file is removed."""
    d = tmp_path / "late.csv"
    with pytest.raises(OutputPathError, match=r"cannot write '.*late.csv': it is a folder"):
        with atomic_path(d) as tmp:
            tmp.write_text("1\n")
            d.mkdir()
    e = tmp_path / "late.json"
    with pytest.raises(OutputPathError, match=r"cannot write '.*late.json': it is a folder"):
        with atomic_write(e, "w") as fh:
            fh.write("1\n")
            e.mkdir()
    assert _leftovers(tmp_path) == []


def test_read_only_folder(read_only_dir):
    _skip_if_writable(read_only_dir)
    p = read_only_dir / "x.csv"
    with pytest.raises(OutputPathError, match=r"--plot '.*ro/x.csv': folder '.*ro' is not writable"):
        check_output_path(p, "--plot")
    for opener in (lambda: atomic_write(p), lambda: atomic_path(p)):
        with pytest.raises(OutputPathError, match=r"cannot write '.*ro/x.csv': folder '.*ro' is not writable"):
            with opener():
                pass
    assert list(read_only_dir.iterdir()) == []


@pytest.mark.parametrize("err", [(errno.EROFS, "Read-only file system"), (errno.EACCES, "Permission denied")])
def test_unwritable_folder_whoever_runs(tmp_path, monkeypatch, err):
    """The same reports when the folder refuses new files (simulated: root can write anywhere
    on tmp_path, and a read-only file system cannot be mounted here)."""
    import atlas_balance.output as output

    def refuse(*args, **kwargs):
        raise OSError(err[0], err[1], str(tmp_path / ".x.tmp"))

    monkeypatch.setattr(output.tempfile, "mkstemp", refuse)
    p = tmp_path / "x.npz"
    with pytest.raises(OutputPathError, match=rf"--out '.*x.npz': folder '.*' is not writable \({err[1]}\)"):
        check_output_path(p, "--out")
    for opener in (lambda: atomic_write(p), lambda: atomic_path(p)):
        with pytest.raises(OutputPathError, match=rf"cannot write '.*x.npz': folder '.*' is not writable \({err[1]}\)"):
            with opener():
                pass
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="no /proc")
def test_pseudo_file_system_is_unwritable():
    p = "/proc/x.csv"
    with pytest.raises(OutputPathError, match=r"--out '/proc/x.csv': folder '/proc' is not writable"):
        check_output_path(p, "--out")
    for opener in (lambda: atomic_write(p), lambda: atomic_path(p)):
        with pytest.raises(OutputPathError, match=r"cannot write '/proc/x.csv'"):
            with opener():
                pass


def test_check_output_path_accepts_good_paths_and_writes_nothing(tmp_path, monkeypatch):
    assert check_output_path(None, "--out") is None
    assert check_output_path(tmp_path / "new.csv", "--out") == tmp_path / "new.csv"
    existing = tmp_path / "old.csv"
    existing.write_text("keep")
    assert check_output_path(str(existing)) == existing
    monkeypatch.chdir(tmp_path)
    here = check_output_path("here.png", "--plot")  # a bare name: the current folder
    assert here.resolve() == (tmp_path / "here.png").resolve()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.csv"]
    assert existing.read_text() == "keep"
    with pytest.raises(OutputPathError, match=r"^'.*nope/x.csv': output folder"):
        check_output_path(tmp_path / "nope" / "x.csv")  # no flag: the message starts at the path


def test_os_errors_of_the_saver_become_output_errors(tmp_path):
    """A write error on the temporary file (disk full, say) names the target; an OSError about
    some other file (an input the body reads) passes through unchanged."""
    p = tmp_path / "full.csv"
    with pytest.raises(OutputPathError, match=r"cannot write '.*full.csv': No space left on device"):
        with atomic_path(p):
            raise OSError(28, "No space left on device")
    with pytest.raises(OutputPathError, match=r"cannot write '.*full.csv': No space left on device"):
        with atomic_write(p):
            raise OSError(28, "No space left on device")
    other = tmp_path / "input.toml"
    with pytest.raises(FileNotFoundError):
        with atomic_path(p):
            open(other).close()
    with pytest.raises(FileNotFoundError):
        with atomic_write(p):
            open(other).close()
    assert not p.exists() and _leftovers(tmp_path) == []


def test_cli_common_reexports_the_same_objects():
    from atlas_balance import output
    from atlas_balance.cli import common

    for name in ("atomic_path", "atomic_write", "json_clean", "save_json", "check_output_path"):
        assert getattr(common, name) is getattr(output, name)


def test_output_module_imports_no_cli():
    import subprocess
    import sys

    code = "import sys, atlas_balance.output; print(any(m.startswith('atlas_balance.cli') for m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "False"
