"""Output files: written atomically (never half-written), as strict JSON where JSON.

Every file the package writes goes through :func:`atomic_write` (an open temporary file) or
:func:`atomic_path` (a temporary name, for savers that take a name), created next to the target
and renamed over it only on success; on any failure the temporary file is removed. A target
that cannot be written (missing folder, a file where a folder should be, a folder where the
file should be, no permission, a read-only file system) raises :class:`OutputPathError`, an
:class:`~atlas_balance.errors.InputError` naming the path. :func:`check_output_path` runs the
same checks up front, so a command can refuse a bad ``--out`` before any work
(:func:`check_output_folder` for an output folder).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError


class OutputPathError(InputError):
    """An output file cannot be written where asked; the message names the path."""


def _parent(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def _missing(path: Path) -> str:
    return f"output folder {str(_parent(path))!r} does not exist"


def _folder_problem(path: Path) -> str | None:
    """Why the folder of ``path`` cannot hold it (without writing anything), or None."""
    parent = _parent(path)
    if parent.is_dir():
        return None
    # the nearest ancestor that exists: a file there ("notes.txt/x.csv") or nothing at all
    for p in (parent, *parent.parents):
        if p.exists() or p.is_symlink():
            if not p.is_dir():
                return f"{str(p)!r} is a file, not a folder"
            break
    return _missing(path)


def _unwritable(parent: Path, exc: OSError) -> str:
    return f"folder {str(parent)!r} is not writable ({exc.strerror or exc})"


def _error(path: Path, exc: OSError) -> OutputPathError:
    """The OutputPathError, naming ``path``, for an OSError met while writing it."""
    if isinstance(exc, IsADirectoryError) or path.is_dir():
        why = "it is a folder, not a file"
    elif isinstance(exc, NotADirectoryError):
        why = _folder_problem(path) or "a part of the path is not a folder"
    else:
        why = exc.strerror or str(exc)
    return OutputPathError(f"cannot write {str(path)!r}: {why}")


def _ours(exc: OSError, path: Path, tmp) -> bool:
    """Did ``exc`` come from writing the output (not, say, from reading some input)?"""
    names = {str(path), str(tmp), str(_parent(path))}
    return exc.filename is None or str(exc.filename) in names


def check_output_path(path: str | Path | None, flag: str | None = None) -> Path | None:
    """Raise :class:`OutputPathError` unless a file can be written at ``path``; checked before
    any work, so a bad output name never costs a run. ``flag`` (``"--out"``) starts the message.

    Refused: a parent folder that does not exist, a parent that is a file (``notes.txt/x.csv``),
    a ``path`` that is an existing folder, and a folder in which no file can be created (tried
    by creating and removing a temporary file: permissions, read-only or pseudo file systems).
    Returns ``path`` as a :class:`~pathlib.Path` (None for None).
    """
    if path is None:
        return None
    empty = not str(path).strip()
    lead = f"{flag} {str(path)!r}" if flag else repr(str(path))
    path = Path(path)
    why = "the file name is empty" if empty else _path_problem(path)
    if why is not None:
        raise OutputPathError(f"{lead}: {why}")
    return path


def _path_problem(path: Path) -> str | None:
    """Why no file can be written at ``path`` (trying a temporary file beside it), or None."""
    why = _folder_problem(path)
    if why is None and path.is_dir():
        why = "is a folder, not a file"
    if why is None:
        parent = _parent(path)
        try:
            fd, tmp = tempfile.mkstemp(dir=parent, prefix=f".{path.name}.", suffix=".check")
        except OSError as exc:
            why = _unwritable(parent, exc)
        else:
            os.close(fd)
            os.unlink(tmp)
    return why


def check_output_folder(path: str | Path | None, flag: str | None = None,
                        files: tuple[str, ...] = ()) -> Path | None:
    """Raise :class:`OutputPathError` unless ``path`` can be (or is) a folder to write into,
    before any work: an existing folder must accept a new file, a missing one needs an existing
    parent that does (it is not created here, and a missing grandparent is an error, never
    created silently), and a regular file there is refused. ``files`` (names inside the folder)
    are checked like :func:`check_output_path` (e.g. one that exists as a folder)."""
    if path is None:
        return None
    if not str(path).strip():
        raise OutputPathError(f"{flag + ' ' if flag else ''}{str(path)!r}: the folder name is empty")
    path = Path(path)
    lead = f"{flag} {str(path)!r}" if flag else repr(str(path))
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            raise OutputPathError(f"{lead}: is a file, not a folder")
        probe = path / ".check"
    else:
        probe = path  # the folder itself will be created in its parent
    why = _path_problem(probe)
    if why is not None:
        raise OutputPathError(f"{lead}: {why}")
    if path.is_dir():
        for name in files:
            check_output_path(path / name, flag)
    return path


def _temporary(path: Path, prefix: str) -> str:
    """Create the temporary file next to ``path`` (0666 & ~umask, like a plain open())."""
    parent = _parent(path)
    why = _folder_problem(path)
    if why == _missing(path):
        raise OutputPathError(why)  # names the folder, as it always has
    if why is None and path.is_dir():
        why = "it is a folder, not a file"
    if why is not None:
        raise OutputPathError(f"cannot write {str(path)!r}: {why}")
    try:
        fd, tmp = tempfile.mkstemp(dir=parent, prefix=prefix, suffix=path.suffix.lower())  # savers that append
        # ".npz" or pick a format by suffix see the lower-case one (X.NPZ would become X.NPZ.npz)
    except OSError as exc:
        raise OutputPathError(f"cannot write {str(path)!r}: {_unwritable(parent, exc)}") from None
    os.close(fd)
    try:
        _public_mode(tmp)
    except OSError as exc:
        _remove(tmp)
        raise _error(path, exc) from None
    return tmp


def _remove(tmp) -> None:
    try:
        os.unlink(tmp)
    except OSError:
        pass


@contextmanager
def atomic_write(path: str | Path, mode: str = "wb"):
    """Yield a temporary file next to ``path``; rename it into place only on success."""
    path = Path(path)
    tmp = _temporary(path, f".{path.name}.")
    try:
        with open(tmp, mode) as fh:
            yield fh
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        if _ours(exc, path, tmp):
            raise _error(path, exc) from None
        raise
    except BaseException:
        _remove(tmp)
        raise


def atomic_path(path: str | Path):
    """Like :func:`atomic_write` but yields a temporary *path* (for savers that take a name)."""
    return _AtomicPath(Path(path))


class _AtomicPath:
    def __init__(self, path: Path):
        self.path = path

    def __enter__(self):
        self.tmp = _temporary(self.path, f".{self.path.stem}.")
        return Path(self.tmp)

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            try:
                os.replace(self.tmp, self.path)
            except OSError as e:
                _remove(self.tmp)
                raise _error(self.path, e) from None
            return False
        _remove(self.tmp)
        if isinstance(exc, OSError) and _ours(exc, self.path, self.tmp):
            raise _error(self.path, exc) from None
        return False


def _public_mode(tmp) -> None:
    """mkstemp creates 0600 files; give the output the permissions a plain open() would."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)


def json_clean(obj):
    """Replace non-finite floats by None so the output is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_clean(v) for v in obj]
    if hasattr(obj, "tolist"):
        return json_clean(obj.tolist())
    return obj


def save_json(path: str | Path, obj) -> None:
    """Write ``obj`` as strict JSON (see :func:`json_clean`) to ``path``, atomically."""
    with atomic_write(path, "w") as fh:
        json.dump(json_clean(obj), fh, indent=2)
