"""Save a run as CSV or NPZ, and load it back (:func:`load_run`).

* CSV: a plain table that standard readers take as it is (``pandas.read_csv("run.csv")``,
  ``numpy.genfromtxt("run.csv", delimiter=",", names=True)``): one header row of column names
  with their units (``t_s``, ``q1_rad``, ``q1_dot_rad_per_s``, ``tau2_N_m``, ...), then numbers.
  The run's metadata (format, status, controller, gains, parameters, options) is written beside
  it as JSON, ``<stem>.meta.json``.
* NPZ: one array per signal under its plain name (``t``, ``q1``, ...), ``header`` (the same
  metadata as a JSON string) and ``units`` (a JSON string: signal -> unit).

:func:`load_run` reads either back as ``(metadata, columns)`` with the plain signal names.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import InputError
from ..output import atomic_path, json_clean

FORMAT = "atlas-balance run v2"

#: unit of each recorded signal (docs/conventions.md); "-" for dimensionless
UNITS = {
    "t": "s", "q1": "rad", "q2": "rad", "q1_dot": "rad/s", "q2_dot": "rad/s", "tau2": "N m",
    "sigma": "N m/s", "D": "kg m^2 rad", "h": "N m s", "g": "N m", "g_dot": "N m/s", "u": "rad/s^2",
    "phase": "-", "b4": "N m/rad", "tau_ff": "N m", "q2_ref": "rad", "q2d_ref": "rad/s", "kp": "N m/rad",
    "kv": "N m s/rad", "ankle_tau_ff": "N m", "ankle_q_ref": "rad", "ankle_qd_ref": "rad/s",
    "ankle_kp": "N m/rad", "ankle_kv": "N m s/rad",
    "q1_hat": "rad", "q1_dot_hat": "rad/s", "offset_hat": "rad", "q1_sd": "rad", "q1_dot_sd": "rad/s",
    "offset_sd": "rad", "P_QQ": "rad^2", "P_Qh": "rad N m s", "P_Qbeta": "rad^2", "P_hh": "N^2 m^2 s^2",
    "P_hbeta": "rad N m s", "P_betabeta": "rad^2",
}


class RunFileError(InputError):
    """A file that is not a saved run."""


class Run(NamedTuple):
    metadata: dict
    columns: dict


def column_name(signal: str) -> str:
    """The CSV column of a signal: its name and unit in characters every reader keeps
    (``q1_dot`` -> ``q1_dot_rad_per_s``, ``tau2`` -> ``tau2_N_m``)."""
    unit = UNITS.get(signal, "-")
    if unit == "-":
        return signal
    return signal + "_" + unit.replace("/", "_per_").replace("^", "").replace(" ", "_")


def meta_path(path: str | Path) -> Path:
    """Where the metadata of a CSV run is written: ``run.csv`` -> ``run.meta.json``."""
    path = Path(path)
    return path.with_name(path.stem + ".meta.json")


def _columns(result) -> dict:
    cols = {"t": result.t, "q1": result.q[:, 0], "q2": result.q[:, 1], "q1_dot": result.qd[:, 0],
            "q2_dot": result.qd[:, 1], "tau2": result.tau2}
    cols.update(result.internals)
    cols.update({k: v for k, v in result.setpoints.items()})
    cols.update(getattr(result, "estimate", None) or {})  # behind the estimator: its estimate and stds
    return cols


def _metadata(result) -> dict:
    cols = _columns(result)
    return {"format": FORMAT, **result.summary(), "units": {k: UNITS.get(k, "-") for k in cols}}


def save_result(result, path: str | Path) -> Path:
    """Write ``result`` to ``path`` (.csv with its ``.meta.json`` beside it, or .npz),
    atomically (no half-written file)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".npz"):
        raise InputError(f"output file {str(path)!r} must end in .csv or .npz")
    meta = _metadata(result)
    text = json.dumps(json_clean(meta), indent=2)
    cols = _columns(result)
    if suffix == ".npz":
        with atomic_path(path) as tmp:
            np.savez_compressed(tmp, header=np.array(text), units=np.array(json.dumps(meta["units"])), **cols)
        return path
    with atomic_path(meta_path(path)) as tmp_meta, atomic_path(path) as tmp:
        Path(tmp_meta).write_text(text + "\n")
        with open(tmp, "w") as fh:  # streamed: a long run's text is never held in memory
            fh.write(",".join(column_name(k) for k in cols) + "\n")
            np.savetxt(fh, np.column_stack(list(cols.values())), delimiter=",", fmt="%.10g")
    return path


def load_run(path: str | Path) -> Run:
    """``(metadata, columns)`` of a run saved by :func:`save_result` (CSV or NPZ); columns by
    their plain signal names (``t``, ``q1``, ``q1_dot``, ...), metadata from the NPZ header or
    the CSV's ``.meta.json`` (empty if that file is missing)."""
    path = Path(path)
    try:
        if path.suffix.lower() == ".npz":
            with np.load(path) as z:
                meta = json.loads(str(z["header"]))
                cols = {k: z[k] for k in z.files if k not in ("header", "units")}
            return Run(meta, cols)
        lines = path.read_text().splitlines()
    except (OSError, KeyError, ValueError) as exc:
        raise RunFileError(f"cannot read run {str(path)!r}: {exc}") from None
    mp = meta_path(path)
    meta = json.loads(mp.read_text()) if mp.is_file() else {}
    by_column = {column_name(k): k for k in {**UNITS, **{k: "-" for k in meta.get("units", {})}}}
    names = [by_column.get(n, n) for n in lines[0].split(",")]
    data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    return Run(meta, {n: data[:, i] for i, n in enumerate(names)})
