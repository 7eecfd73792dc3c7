"""The params file ``identify --out`` and ``calibrate --out`` write (TOML or JSON): an
``[acrobot]`` table that every ``--params`` reads (AcrobotParams.from_file) and an
``[identification]`` table with everything else, whose terms RobotTerms reads (stance, posture,
posture_offset, waist_gravity_ff, waist_limits, imu_link, imu_reference) and whose other
entries are information for a person (ignored by ``--params``)."""

from __future__ import annotations

import json
import math

#: the seven mass properties and the derived constants: in [acrobot] or not written
_ACROBOT_KEYS = ("L1", "m1", "Lc1", "Ic1", "m2", "Lc2", "Ic2", "g", "a", "b", "c", "d", "e")


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if math.isfinite(v) else '"nan"'
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v))


def params_file_text(ident, fmt: str) -> str:
    """The file's text (``fmt`` ".toml" or ".json") for ``ident``: anything with ``.params`` (an
    AcrobotParams, the [acrobot] table) and ``.to_dict()`` (the [identification] entries; a
    value that is a dict becomes a sub-table of scalars), such as an Identification or an
    ``atlas.calibration.Calibration``."""
    info = {k: v for k, v in ident.to_dict().items() if k not in _ACROBOT_KEYS}
    if fmt == ".json":
        return json.dumps({"acrobot": ident.params.to_dict(), "identification": info}, indent=2) + "\n"
    lines = [ident.params.to_toml().rstrip("\n"), "", "# what the reduction found (--params of atlas and of the ROS controller read the robot's terms: stance,",
             "# posture, posture_offset, waist_gravity_ff, waist_limits, imu_*; the rest is information)",
             "[identification]"]
    tables = {}
    for k, v in info.items():
        if isinstance(v, dict):
            tables[k] = v
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for name, tab in tables.items():
        lines += ["", f"[identification.{name}]"]
        for k, v in tab.items():
            lines.append(f"{json.dumps(k) if not k.replace('_', '').isalnum() else k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"
