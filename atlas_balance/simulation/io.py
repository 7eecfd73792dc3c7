"""Save a run as CSV or NPZ with a header recording parameters, controller and gains."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..output import atomic_path, json_clean


def _columns(result) -> dict:
    cols = {"t": result.t, "q1": result.q[:, 0], "q2": result.q[:, 1], "q1_dot": result.qd[:, 0],
            "q2_dot": result.qd[:, 1], "tau2": result.tau2}
    cols.update(result.internals)
    cols.update({k: v for k, v in result.setpoints.items()})
    return cols


def _header(result) -> dict:
    s = result.summary()
    return {"format": "atlas-balance run v1", **s}


def save_result(result, path: str | Path) -> Path:
    """Write ``result`` to ``path`` (.csv or .npz), atomically (no half-written file)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".npz"):
        raise InputError(f"output file {str(path)!r} must end in .csv or .npz")
    header = json.dumps(json_clean(_header(result)))
    cols = _columns(result)
    with atomic_path(path) as tmp:
        if suffix == ".npz":
            np.savez_compressed(tmp, header=np.array(header), **cols)
        else:
            with open(tmp, "w") as fh:  # streamed: a long run's text is never held in memory
                fh.write("# " + header + "\n")
                fh.write(",".join(cols) + "\n")
                np.savetxt(fh, np.column_stack(list(cols.values())), delimiter=",", fmt="%.10g")
    return path


def load_run(path: str | Path) -> tuple[dict, dict]:
    """(header, columns) of a saved run."""
    path = Path(path)
    if path.suffix.lower() == ".npz":
        with np.load(path) as z:
            header = json.loads(str(z["header"]))
            cols = {k: z[k] for k in z.files if k != "header"}
        return header, cols
    lines = path.read_text().splitlines()
    header = json.loads(lines[0][2:])
    names = lines[1].split(",")
    data = np.loadtxt(lines[2:], delimiter=",", ndmin=2)
    return header, {n: data[:, i] for i, n in enumerate(names)}
