"""The controllers against the physical limit (docs/physical-limit.md, "Controllers against the limit"): for each,
the largest recoverable lean at rest in each direction (:func:`max_recoverable_lean`), the
area of its region of attraction on the standard slice, each as a fraction of the physical
limit (:mod:`.limit`), and the settle time from a reference lean; every run bounded as the
optimiser is (:func:`same_rules_options`).

The physical area on the slice is the grid points inside the star polygon of the optimised
boundary rays, united with those some controller recovers (such a run is itself an admissible
torque history), or with ``physical_area="capture"`` the linear capture band on the slice."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace

import numpy as np

from .. import rules
from ..controllers import check_controller, names
from ..errors import InputError
from ..model.limits import WAIST_FIELDS, WaistLimits
from ..model.params import AcrobotParams
from ..simulation import SimulationOptions, simulate
from ._controller import resolve_controller
from .capture import capture_constants, capture_lean_bound
from .limit import (
    STATE_NAMES, effective_bounds, Limits, LimitSettings, PhysicalLimit, SliceBoundary, inside_boundary, limit_boundary_on_slice, physical_limit,
)
from .robustness import run_states

#: the lean at rest of the settle time: a lean (|q1| < pi/2), and not upright
REFERENCE_LEAN = rules.LEAN & rules.Rule("must be non-zero (a lean to recover from)", lambda v: v != 0)
STANDARD_SLICE = {"axes": ("q1", "q1d"), "q1": (-0.1, 0.1), "q1d": (-0.5, 0.5), "n": 41}


class CompareError(InputError):
    """A comparison setting that cannot be used."""


LEAN_RESOLUTION = 1e-4  # rad: the bisection's bracket on the largest lean


def max_recoverable_lean(params, controller, sign, options, duration=8.0, q1_max=1.5,
                         n_scan=24, resolution=LEAN_RESOLUTION, q1_min=1e-3, details=False):
    """Largest |q1| at rest (q2 = rates = 0) in direction ``sign`` from which the controller
    balances: the largest balanced lean of a geometric scan of (q1_min, q1_max], refined by
    bisection towards the next (failed) scanned lean until the bracket is at most
    ``resolution`` rad (the balanced end is returned, so the value is a recovered lean and the
    true edge lies within ``resolution`` above it). 0 if no scanned lean balances, q1_max if
    all do. With ``details``, returns (value, gaps, bracket): whether some smaller scanned lean
    failed (the recoverable leans then do not form one interval around 0) and the final bracket
    width [rad] (0 where the scan decided: none or all balanced)."""
    if not (math.isfinite(resolution) and resolution > 0):
        raise CompareError(f"resolution={resolution!r} must be a finite number > 0")
    scan = np.geomspace(q1_min, q1_max, n_scan)
    X = np.zeros((n_scan, 4))
    X[:, 0] = sign * scan
    ok = run_states(params, controller, X, duration, options).success
    bracket = 0.0
    if not ok.any():
        value, gaps = 0.0, False
    elif ok.all():
        value, gaps = float(q1_max), False
    else:
        i = int(np.nonzero(ok)[0][-1])
        gaps = bool(not ok[: i + 1].all())
        if i == n_scan - 1:
            value = float(q1_max)
        else:
            lo, hi = scan[i], scan[i + 1]
            while hi - lo > resolution:
                mid = 0.5 * (lo + hi)
                r = simulate(params, controller, [sign * mid, 0.0, 0.0, 0.0], duration, options)
                if r.status == "balanced":
                    lo = mid
                else:
                    hi = mid
            value, bracket = float(lo), float(hi - lo)
    return (value, gaps, bracket) if details else value


def same_rules_options(limits: Limits, bounds: dict, options: SimulationOptions | None = None) -> SimulationOptions:
    """The simulator's options under the optimiser's rules: the bounds the NLP imposes
    (:func:`.limit.effective_bounds`: the limits, and the stated caps where a limit is free) as
    the waist's torque saturation, joint limit and rate limit, and its fall bound |q1| < q1_max;
    the rest from ``options`` (default: the simulator's, 1 kHz)."""
    base = options or SimulationOptions()
    imposed = WaistLimits(**{k: bounds[k] for k in WAIST_FIELDS})
    return replace(base.with_limits(imposed), fall_bound=min(base.fall_bound, bounds["q1_max"]))


def slice_grid(slice_spec=None):
    s = dict(STANDARD_SLICE if slice_spec is None else slice_spec)
    a, b = s["axes"]
    ga = np.linspace(*s[a], s["n"])
    gb = np.linspace(*s[b], s["n"])
    A, B = np.meshgrid(ga, gb, indexing="ij")
    return s, A, B


def _states_on_slice(s, A, B):
    X = np.zeros(A.shape + (4,))
    X[..., STATE_NAMES.index(s["axes"][0])] = A
    X[..., STATE_NAMES.index(s["axes"][1])] = B
    return X.reshape(-1, 4)


def _json(obj) -> dict:
    return {f.name: getattr(obj, f.name) for f in fields(obj)}


@dataclass(frozen=True)
class ControllerRow:
    """One controller against the physical limit: the largest recoverable leans at rest [rad]
    (negative side <= 0) and their fractions of the physical limit's (None where that is
    unknown or 0),
    ``lean_gaps`` (some smaller scanned lean failed), the ROA on the slice (area [slice units],
    grid points, points outside the optimised polygon, fraction of the physical area), and the
    run from the reference lean (settle time [s], None unless balanced; status; peak |q2|, |tau2|).
    ``lean_bracket`` [rad]: the wider final bisection bracket of the two leans (each true edge
    lies within it above the reported lean; 0 where the scan decided)."""

    controller: str
    max_lean_positive: float
    max_lean_negative: float
    lean_fraction_positive: float | None
    lean_fraction_negative: float | None
    lean_gaps: bool
    lean_bracket: float
    roa_area: float
    roa_points: int
    outside_physical_points: int
    settle_time: float | None
    reference_status: str
    reference_max_abs_q2: float
    reference_max_abs_tau2: float
    area_fraction: float | None

    def to_json(self) -> dict:
        return _json(self)


@dataclass(frozen=True)
class PhysicalArea:
    """The physical limit on the comparison: its leans at rest [rad], the linear capture bound
    [rad], the physical area on the slice (area, grid points, method ``rays`` or ``capture``,
    points inside the optimised polygon alone), the optimiser's imposed bounds and horizon [s]."""

    max_lean_positive: float | None
    max_lean_negative: float | None
    capture_bound: float
    area: float
    area_points: int
    area_method: str
    bounds: dict
    horizon: float
    area_points_polygon: int

    def to_json(self) -> dict:
        return _json(self)


@dataclass(frozen=True, eq=False)
class ComparisonResult:
    """rows: one :class:`ControllerRow` per controller; physical: the :class:`PhysicalArea`;
    slice: the standard slice spec; limits; grids for the plot (A, B, ``roa``: label -> success
    on the grid, physical mask); boundary: the optimised rays (``rays`` method).
    :meth:`to_json` is what ``atlas-balance compare --json`` prints."""

    rows: list
    physical: PhysicalArea
    slice: dict
    limits: Limits
    reference_lean: float
    duration: float
    grid_a: np.ndarray
    grid_b: np.ndarray
    roa: dict
    physical_mask: np.ndarray
    boundary: SliceBoundary | None = None
    notes: list = field(default_factory=list)
    resolution: float = LEAN_RESOLUTION
    simulation_bounds: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        b = self.boundary
        return {
            "limits": self.limits.to_dict(),
            "simulation_bounds": self.simulation_bounds,
            "lean_resolution": self.resolution,
            "slice": {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.slice.items()},
            "reference_lean": self.reference_lean,
            "duration": self.duration,
            "physical": self.physical.to_json(),
            "controllers": [r.to_json() for r in self.rows],
            "boundary_points": None if b is None else np.asarray(b.points).tolist(),
            "notes": self.notes,
        }


def _controllers(params: AcrobotParams, controllers, limits=None) -> dict:
    """label -> controller object (see :func:`compare_controllers`); registered names are built
    with the run's waist ``limits``."""
    if controllers is None:
        return {name: resolve_controller(params, name, limits=limits)[1] for name in names()}
    if isinstance(controllers, str):
        controllers = (controllers,)
    if isinstance(controllers, Mapping):
        for c in controllers.values():
            check_controller(c)
        items = [(str(k), c) for k, c in controllers.items()]
    else:
        items = [resolve_controller(params, c, limits=limits)[:2] for c in controllers]
    out = {}
    for label, c in items:
        if label in out:
            raise CompareError(f"two controllers are labelled {label!r}: give them as a mapping label -> controller")
        out[label] = c
    if not out:
        raise CompareError("no controllers to compare")
    return out


def compare_controllers(
    params: AcrobotParams,
    limits=None,
    controllers=None,
    reference_lean: float = 0.02,
    duration: float = 8.0,
    slice_spec=None,
    physical_area: str = "rays",
    n_rays: int = 16,
    refine_rays: int = 8,
    limit_settings=None,
    options: SimulationOptions | None = None,
    physical: PhysicalLimit | None = None,
    progress=None,
    workers: int = 1,
    symmetry: bool = True,
    resolution: float = LEAN_RESOLUTION,
) -> ComparisonResult:
    """Compare ``controllers`` under ``limits`` (a :class:`.limit.Limits`): None (every registered
    balance controller, default gains), registered names and controller objects (labelled by the
    name, the object's ``name``, else what ``describe_controller`` records), or a mapping label ->
    controller; labels must differ. The runs use ``options`` under the optimiser's bounds
    (:func:`same_rules_options`), so no controller is allowed what the physical limit was not.
    ``physical``: a precomputed :func:`.limit.physical_limit` for the same limits and settings.
    Leans are bisected to ``resolution`` (each row states its bracket); ``workers`` and
    ``symmetry`` are :func:`.limit.physical_limit`'s; ``progress(message)`` hears each stage."""

    def say(msg):
        if progress is not None:
            progress(msg)

    limits = limits or Limits()
    if physical_area not in ("rays", "capture"):
        raise CompareError(f"physical_area={physical_area!r} must be 'rays' or 'capture'")
    REFERENCE_LEAN(reference_lean, "reference_lean", CompareError)
    rules.DURATION(duration, "duration", CompareError)
    rules.WORKERS(workers, "workers", CompareError)
    rules.POSITIVE(resolution, "resolution", CompareError)
    limit_settings = limit_settings or LimitSettings()
    # registered controllers plan with the bounds the simulations will have (limit-aware)
    ctrls = _controllers(params, controllers, same_rules_options(limits, effective_bounds(limits, limit_settings),
                                                                 options))
    notes = []
    if physical is None:
        physical = physical_limit(params, limits, limit_settings, progress=progress, symmetry=symmetry,
                                  workers=workers)
    elif physical.limits != limits:
        raise CompareError(f"the precomputed physical limit is for {physical.limits}, not {limits}")
    opts = same_rules_options(limits, physical.bounds, options)
    say(f"physical limit: lean {physical.max_lean_positive}, {physical.max_lean_negative}")
    lean_pos, lean_neg = physical.max_lean_positive, physical.max_lean_negative
    s, A, B = slice_grid(slice_spec)
    X = _states_on_slice(s, A, B)
    cell = (s[s["axes"][0]][1] - s[s["axes"][0]][0]) / (s["n"] - 1) * (
        s[s["axes"][1]][1] - s[s["axes"][1]][0]) / (s["n"] - 1)
    boundary = None
    if physical_area == "rays":
        boundary = limit_boundary_on_slice(
            params, s["axes"], {}, limits, n_rays=n_rays, settings=limit_settings,
            box=(s[s["axes"][0]], s[s["axes"][1]]),
            progress=lambda j, n: say(f"boundary ray {j}/{n}"), refine=refine_rays, workers=workers,
            symmetry=symmetry,
        )
        mask = inside_boundary(boundary, A, B)
        n_mirror = int(np.sum(boundary.mirrored)) if boundary.mirrored is not None else 0
        notes.append(f"physical area: grid points inside the star polygon of {len(boundary.angles)} "
                     f"optimised rays ({n_rays} uniform + adaptive refinement, clipped to the slice"
                     f"{f'; {n_mirror} of them mirror images' if n_mirror else ''}), "
                     f"united with the points some controller recovers (a run is itself an admissible "
                     f"torque history)")
    else:
        k = capture_constants(params)
        zmax = abs(k.b4) * limits.q2_max / k.omega ** 2
        Xg = X.reshape(A.shape + (4,))
        z = k.M11 * Xg[..., 0] + k.M12 * Xg[..., 1] + (k.M11 * Xg[..., 2] + k.M12 * Xg[..., 3]) / k.omega
        mask = np.abs(z) < zmax
        notes.append("physical area: the linear capture band |D + h/omega| < |b4| q2_max/omega^2 "
                     "clipped to the slice")
    rows = []
    roa = {}
    polygon_mask = mask.copy()
    for name, ctrl in ctrls.items():
        lp, gp, bp = max_recoverable_lean(params, ctrl, 1.0, opts, duration, resolution=resolution, details=True)
        ln, gn, bn = max_recoverable_lean(params, ctrl, -1.0, opts, duration, resolution=resolution, details=True)
        ln = -ln
        ok = run_states(params, ctrl, X, duration, opts).success.reshape(A.shape)
        roa[name] = ok
        r = simulate(params, ctrl, [reference_lean, 0.0, 0.0, 0.0], duration, opts)
        n_ok = int(ok.sum())
        say(f"controller {name} done")
        rows.append({
            "controller": name,
            "max_lean_positive": lp,
            "max_lean_negative": ln,
            "lean_fraction_positive": (lp / lean_pos) if lean_pos else None,
            "lean_fraction_negative": (ln / lean_neg) if lean_neg else None,
            "lean_gaps": bool(gp or gn),
            "lean_bracket": max(bp, bn),
            "roa_area": n_ok * cell,
            "roa_points": n_ok,
            "outside_physical_points": int((ok & ~polygon_mask).sum()),
            "settle_time": float(r.settle_time) if r.status == "balanced" else None,
            "reference_status": r.status,
            "reference_max_abs_q2": float(r.max_abs_q2),
            "reference_max_abs_tau2": float(r.max_abs_tau2),
        })
    if physical_area == "rays":
        for ok in roa.values():
            mask = mask | ok
    phys_count = int(mask.sum())
    phys = PhysicalArea(
        max_lean_positive=lean_pos,
        max_lean_negative=lean_neg,
        capture_bound=capture_lean_bound(params, limits.q2_max),
        area=phys_count * cell,
        area_points=phys_count,
        area_method=physical_area,
        bounds=physical.bounds,
        horizon=physical.horizon,
        area_points_polygon=int(polygon_mask.sum()),
    )
    rows = [ControllerRow(**row, area_fraction=(row["roa_points"] / phys_count) if phys_count else None)
            for row in rows]
    return ComparisonResult(
        rows=rows, physical=phys, slice=s, limits=limits,
        reference_lean=float(reference_lean), duration=float(duration), grid_a=A, grid_b=B,
        roa=roa, physical_mask=mask, boundary=boundary, notes=notes, resolution=float(resolution),
        simulation_bounds={"tau_max": opts.tau_max, "q2_limit": opts.q2_limit, "q2d_limit": opts.q2d_limit,
                           "fall_bound": opts.fall_bound},
    )


def format_table(result: ComparisonResult) -> str:
    """Markdown table of a comparison (also what the terminal shows)."""

    def f(v, spec):
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "–"
        text = format(v, spec)
        return text[1:] if text.startswith("-") and float(text) == 0 else text  # never "-0.0000"

    p = result.physical
    lines = [
        "| controller | max lean + [rad] | fraction | max lean − [rad] | fraction | ROA area [rad²/s] | fraction "
        f"| settle time from q1 = {result.reference_lean:g} [s] |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    notes = []
    for r in result.rows:
        mark = ""
        if r.lean_gaps:
            notes.append(f"¹ {r.controller} fails some smaller leans than its largest recovered one (the recoverable "
                         "leans are not one interval around upright)")
            mark = " ¹"
        lines.append(
            f"| {r.controller} | {f(r.max_lean_positive, '.4f')}{mark} | {f(r.lean_fraction_positive, '.2f')} "
            f"| {f(r.max_lean_negative, '.4f')}{mark} | {f(r.lean_fraction_negative, '.2f')} "
            f"| {f(r.roa_area, '.4f')} | {f(r.area_fraction, '.2f')} "
            f"| {f(r.settle_time, '.2f') if r.settle_time is not None else r.reference_status} |"
        )
    lines.append(
        f"| **physical limit** | {f(p.max_lean_positive, '.4f')} | 1 | {f(p.max_lean_negative, '.4f')} | 1 "
        f"| {f(p.area, '.4f')} | 1 | – |"
    )
    sb = result.simulation_bounds
    rules = [f"Leans at rest by bisection to {result.resolution * 1e3:g} mrad (widest final bracket "
             f"{max([r.lean_bracket for r in result.rows] + [0.0]) * 1e3:.3g} mrad)"
             + (f"; every run bounded as the optimiser: |tau2| <= {sb['tau_max']:g} N m, |q2| <= {sb['q2_limit']:g} rad, "
                f"|q2_dot| <= {sb['q2d_limit']:g} rad/s." if sb else ".")]
    return "\n".join(lines + [""] + sorted(set(notes)) + rules)
