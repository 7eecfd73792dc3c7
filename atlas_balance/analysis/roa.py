"""Region of attraction (ROA): which initial states a controller brings back upright
(docs/roa.md). A 2-D slice of (q1, q2, q1d, q2d) [rad, rad/s] is swept on a grid, the other two
fixed, or states are drawn (seeded) in a box; each state is one run of
:func:`atlas_balance.simulate_batch`. Success is ending ``balanced``, so no limit was broken
(a waist limit ends a run as ``joint_limit``, the fall bound as ``fell``). ``area`` = success
fraction x slice (or box) area in the swept axes' units: a cell count, not a boundary integral."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .. import rules
from ..sizes import BYTES_PER_GRID_POINT, MAX_GRID_POINTS, check_size, count
from ..simulation.batch import BatchResult, simulate_batch
from ..simulation.status import STATUS_NAMES

AXES = ("q1", "q2", "q1d", "q2d")
UNITS = {"q1": "rad", "q2": "rad", "q1d": "rad/s", "q2d": "rad/s"}
MAX_POINTS = MAX_GRID_POINTS  # states of one sweep (atlas_balance.sizes: about 500 bytes each)


class RoaError(InputError):
    """A grid, box or fixed-value specification that cannot be used."""


def _float(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise RoaError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise RoaError(f"{what}: {text!r} is not finite")
    return v


#: the state's rates are spelt q1d, q2d in grids and q1_dot, q2_dot in runs: both are accepted
AXIS_ALIASES = {"q1_dot": "q1d", "q2_dot": "q2d"}


def _axis_name(name: str, what: str) -> str:
    name = AXIS_ALIASES.get(name.strip(), name.strip())
    if name not in AXES:
        raise RoaError(f"{what}: unknown axis {name!r} (axes are {', '.join(AXES)}; q1_dot, q2_dot also accepted)")
    return name


def _items(spec: str, what: str):
    if not isinstance(spec, str) or not spec.strip():
        raise RoaError(f"{what} is empty")
    for item in spec.split(","):
        if "=" not in item:
            raise RoaError(f"{what}: {item.strip()!r} must look like NAME=...")
        name, _, value = item.partition("=")
        yield _axis_name(name, what), value.strip(), item.strip()


def _check_points(n, what: str) -> None:
    check_size(n, MAX_POINTS, f"{what} ({count(n)} states)", BYTES_PER_GRID_POINT, RoaError)


def parse_grid(spec: str) -> list[tuple[str, np.ndarray]]:
    """'q1=-0.1:0.1:81,q1d=-0.5:0.5:81' -> [(axis, values), (axis, values)]: exactly two
    distinct axes, each LOW:HIGH:N with LOW < HIGH and N >= 2 (np.linspace, ends included),
    at most MAX_POINTS states in all (checked before anything is allocated)."""
    axes = []
    for name, value, item in _items(spec, "--grid"):
        parts = value.split(":")
        if len(parts) != 3:
            raise RoaError(f"--grid: {item!r} must be NAME=LOW:HIGH:N")
        low = _float(parts[0], f"--grid {name} low")
        high = _float(parts[1], f"--grid {name} high")
        try:
            n = int(parts[2])
        except ValueError:
            raise RoaError(f"--grid {name}: N={parts[2]!r} is not a whole number") from None
        if n < 2:
            raise RoaError(f"--grid {name}: N={n} must be >= 2")
        if not low < high:
            raise RoaError(f"--grid {name}: low {low!r} must be < high {high!r}")
        axes.append((name, low, high, n))
    names = [a[0] for a in axes]
    if len(axes) != 2:
        raise RoaError(f"--grid must name exactly two axes, got {len(axes)} ({', '.join(names)})")
    if names[0] == names[1]:
        raise RoaError(f"--grid names axis {names[0]!r} twice")
    _check_points(axes[0][3] * axes[1][3], f"--grid {axes[0][3]}x{axes[1][3]}")
    return [(name, np.linspace(low, high, n)) for name, low, high, n in axes]


def parse_box(spec: str) -> list[tuple[str, float, float]]:
    """'q1=-0.1:0.1,q1d=-0.5:0.5' -> [(axis, low, high), ...]: one or more distinct axes."""
    box = []
    for name, value, item in _items(spec, "--box"):
        parts = value.split(":")
        if len(parts) != 2:
            raise RoaError(f"--box: {item!r} must be NAME=LOW:HIGH")
        low = _float(parts[0], f"--box {name} low")
        high = _float(parts[1], f"--box {name} high")
        if not low < high:
            raise RoaError(f"--box {name}: low {low!r} must be < high {high!r}")
        if any(b[0] == name for b in box):
            raise RoaError(f"--box names axis {name!r} twice")
        box.append((name, low, high))
    return box


def parse_fixed(spec: str | None) -> dict[str, float]:
    """'q2=0,q2d=0' -> {'q2': 0.0, 'q2d': 0.0} (None or '' -> {})."""
    if spec is None or not spec.strip():
        return {}
    out = {}
    for name, value, _ in _items(spec, "--fixed"):
        if name in out:
            raise RoaError(f"--fixed names axis {name!r} twice")
        out[name] = _float(value, f"--fixed {name}")
    return out


def _base_state(fixed: dict, swept: list[str]) -> np.ndarray:
    clash = [a for a in swept if a in fixed]
    if clash:
        raise RoaError(f"axis {clash[0]!r} is both swept and fixed")
    base = np.zeros(4)
    for name, v in fixed.items():
        base[AXES.index(name)] = v
    return base


def _check_lean(x: np.ndarray) -> None:
    lying = ~rules.LEAN.holds(x[:, 0])
    if lying.any():
        rules.LEAN(float(x[np.flatnonzero(lying)[0], 0]), "q1", RoaError)


@dataclass
class RoaResult:
    """Outcome of a sweep. Grid: ``axes`` = two names, ``values`` = their 1-D arrays and
    ``status`` has shape (n_first, n_second) (first axis along rows).  Samples: ``states``
    (N, 4), ``status`` (N,).  ``batch`` holds the per-run metrics."""

    kind: str  # "grid" or "samples"
    axes: list
    values: list
    fixed: dict
    status: np.ndarray
    success: np.ndarray
    batch: BatchResult
    states: np.ndarray | None = None
    box: list | None = None
    seed: int | None = None
    extent_area: float = math.nan
    meta: dict = field(default_factory=dict)

    @property
    def success_fraction(self) -> float:
        return float(np.count_nonzero(self.success)) / self.success.size

    @property
    def area(self) -> float:
        return self.success_fraction * self.extent_area

    @property
    def area_units(self) -> str:
        return " * ".join(UNITS[a] for a in self.axes)

    def summary(self) -> dict:
        b = self.batch.summary()
        out = {
            "kind": self.kind,
            "axes": list(self.axes),
            "fixed": dict(self.fixed),
            "success_fraction": self.success_fraction,
            "area": self.area,
            "area_units": self.area_units,
            "area_definition": "success_fraction * swept extent (product of the axis ranges)",
            "extent_area": self.extent_area,
            "n_runs": b["n_runs"],
            "counts": b["counts"],
            "state_steps": b["state_steps"],
            "control_steps": b["control_steps"],
            "elapsed": b["elapsed"],
            "state_steps_per_second": b["state_steps_per_second"],
            "control_steps_per_second": b["control_steps_per_second"],
            "state_step": b["state_step"],
            "workers": b["workers"],
            "backend": b["backend"],
        }
        if self.kind == "grid":
            out["grid"] = {a: {"low": float(v[0]), "high": float(v[-1]), "n": int(v.size)}
                           for a, v in zip(self.axes, self.values)}
        else:
            out["box"] = {a: {"low": lo, "high": hi} for a, lo, hi in self.box}
            out["seed"] = self.seed
        out.update(self.meta)
        return out

    def arrays(self) -> dict:
        """Arrays for an NPZ: one per swept axis (named after it), ``status`` (str),
        ``status_code``, ``success`` and the per-run metrics in the same shape."""
        shape = self.status.shape
        b = self.batch
        d = {}
        if self.kind == "grid":
            for a, v in zip(self.axes, self.values):
                d[a] = v
        else:
            for a in AXES:
                d[a] = self.states[:, AXES.index(a)]
        d["status"] = self.status.astype(str)
        d["status_code"] = b.status_code.reshape(shape)
        d["status_names"] = np.array(STATUS_NAMES)
        d["success"] = self.success
        d["settle_time"] = b.settle_time.reshape(shape)
        d["max_abs_q2"] = b.max_abs_q2.reshape(shape)
        d["max_abs_tau2"] = b.max_abs_tau2.reshape(shape)
        d["final_state"] = b.final_state.reshape(*shape, 4)
        for k, v in self.fixed.items():
            d[f"fixed_{k}"] = np.array(v)
        return d


def grid_states(axes, fixed) -> np.ndarray:
    """States (n_first * n_second, 4) of a grid slice, row-major with the first axis slow."""
    (a0, v0), (a1, v1) = axes
    base = _base_state(fixed, [a0, a1])
    A, B = np.meshgrid(v0, v1, indexing="ij")
    x = np.tile(base, (A.size, 1))
    x[:, AXES.index(a0)] = A.ravel()
    x[:, AXES.index(a1)] = B.ravel()
    return x


def sample_states(box, fixed, n: int, seed: int) -> np.ndarray:
    """n states uniform in the box (numpy default_rng(seed), axes drawn in box order)."""
    rules.whole_in(1)(n, "samples", RoaError)
    rules.SEED(seed, "seed", RoaError)
    _check_points(n, "--samples")
    base = _base_state(fixed, [b[0] for b in box])
    rng = np.random.default_rng(seed)
    x = np.tile(base, (n, 1))
    for name, lo, hi in box:
        x[:, AXES.index(name)] = rng.uniform(lo, hi, n)
    return x


def roa_grid(params, controller, axes, duration, options=None, fixed=None, plant_params=None, **batch_kw) -> RoaResult:
    """Sweep a 2-D grid slice; ``axes`` as returned by :func:`parse_grid` (or a spec string)."""
    if isinstance(axes, str):
        axes = parse_grid(axes)
    _check_points(np.size(axes[0][1]) * np.size(axes[1][1]), "a grid")
    fixed = parse_fixed(fixed) if isinstance(fixed, str) or fixed is None else dict(fixed)
    x = grid_states(axes, fixed)
    _check_lean(x)
    b = simulate_batch(params, controller, x, duration, options, plant_params, **batch_kw)
    shape = (axes[0][1].size, axes[1][1].size)
    ext = float((axes[0][1][-1] - axes[0][1][0]) * (axes[1][1][-1] - axes[1][1][0]))
    return RoaResult("grid", [axes[0][0], axes[1][0]], [axes[0][1], axes[1][1]], fixed,
                     b.status.reshape(shape), b.success.reshape(shape), b, extent_area=ext)


def roa_samples(params, controller, box, n, duration, options=None, fixed=None, plant_params=None,
                seed: int = 0, **batch_kw) -> RoaResult:
    """Random states in a box (seeded); ``box`` as returned by :func:`parse_box` or a string."""
    if isinstance(box, str):
        box = parse_box(box)
    fixed = parse_fixed(fixed) if isinstance(fixed, str) or fixed is None else dict(fixed)
    x = sample_states(box, fixed, n, seed)
    _check_lean(x)
    b = simulate_batch(params, controller, x, duration, options, plant_params, **batch_kw)
    ext = float(np.prod([hi - lo for _, lo, hi in box]))
    return RoaResult("samples", [bx[0] for bx in box], [], fixed, b.status, b.success, b, states=x,
                     box=list(box), seed=seed, extent_area=ext)
