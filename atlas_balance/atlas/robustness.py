"""Robustness of a balance controller on the whole robot in MuJoCo (issue 10's 3D part).

The controller keeps the nominal model (the identification of the URDF: its acrobot parameters,
balanced posture theta0 and waist gravity feed-forward) while the 3D plant or its lean sensor
differs:

* **lean sensor**: the controller measures the lean as the ROS node does, from the pelvis IMU
  (``lean_source="imu"``), with a constant bias [rad] and white noise on the lean [rad] and its
  rate [rad/s], drawn once per control tick, and a measurement delay [s] (the whole
  measurement, AtlasBalance.run's ``delay``);
* **upper body**: every body above back_bkx (the subtree of its child, utorso: torso, arms,
  head) with its mass and rotational inertia scaled by ``mass_scale``, or its centre of mass
  moved so that its height above the back_bkx axis is scaled by ``com_height_scale`` (each
  body's centre of mass moves vertically by (s - 1) times its height above the axis at the
  balanced pose, so the upper body's centre of mass does the same).

A perturbed upper body also moves the whole robot's balanced pose: the robot starts where the
nominal model says it is balanced, so a perturbation is a lean error and a model error at once,
as on the real robot. :func:`atlas_robustness` finds, per case, the largest lean toward each
side that the controller recovers (bisection on the 3D run's status); ``estimator="kf"`` runs
the controller behind the state estimator (AtlasBalance.run). :func:`caught_range` does one
side's bisection and then asks whether the caught runs also come to rest (the estimation study,
scripts/estimation_study.py).

Recovered, here, means *caught*: the robot stays upright within its limits for the whole run
(status balanced or unsettled: no fall, no stance-foot tip, no waist stop; the one status rule's
``upright``), without requiring it to come to rest in the nominal settle band: a biased lean
moves the pose it rests in (a 2 mrad bias is held by sliding-pd at 33 mrad of lean with the waist
bent 0.18 rad, tests/test_atlas_robustness.py), and a noisy one keeps it moving.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from .. import rules
from ..errors import InputError
from .sim import largest_recovered

__all__ = ["RobustnessCase", "DEFAULT_CASES", "upper_body", "perturb_upper_body", "atlas_robustness",
           "AtlasRobustness", "UPPER_BODY_SCALE_RANGE", "check_upper_body_scales", "MAX_CASE_DELAY", "case_run",
           "caught_range", "SIDES"]


class AtlasRobustnessError(InputError):
    """A bad robustness case or setting."""


#: the upper-body scales a perturbation may have (mass and inertia; centre-of-mass height)
UPPER_BODY_SCALE_RANGE = (0.5, 1.5)
#: the largest measurement delay a case may have [s] (50 control ticks at 1 kHz, within the
#: loop's MAX_DELAY)
MAX_CASE_DELAY = 0.05
#: side name -> sign of its lean (docs/conventions.md: + leans the robot to its left)
SIDES = {"left": 1.0, "right": -1.0}
#: caught_range reports each run's largest |q1|, |q2| and rates over its last this many seconds
#: (what keeps a caught run out of the settle band) [s]
TAIL = 1.0


def check_upper_body_scales(mass_scale: float = 1.0, com_height_scale: float = 1.0,
                            names=("mass_scale", "com_height_scale")) -> None:
    """AtlasRobustnessError unless both scales are finite numbers in UPPER_BODY_SCALE_RANGE
    (``names``: how the message calls them, e.g. the command line's flags)."""
    lo, hi = UPPER_BODY_SCALE_RANGE
    for name, v in zip(names, (mass_scale, com_height_scale)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and lo <= v <= hi):
            raise AtlasRobustnessError(f"{name} {v!r} must be a number in [{lo}, {hi}]")


@dataclass(frozen=True)
class RobustnessCase:
    """One perturbation of the 3D run (defaults: nominal, the lean measured from the IMU)."""

    name: str
    key: str = ""  # a short identifier (docs/numbers.json keys); default: the name
    lean_bias: float = 0.0  # rad, added to the measured lean
    lean_noise: float = 0.0  # rad std, per control tick
    lean_rate_noise: float = 0.0  # rad/s std, per control tick
    mass_scale: float = 1.0  # upper-body mass and inertia
    com_height_scale: float = 1.0  # upper-body COM height above the back_bkx axis
    delay: float = 0.0  # s, of the whole measurement (AtlasBalance.run's delay)

    @property
    def noisy(self) -> bool:
        """Whether the lean measurement has noise (then each noise seed is a run of its own)."""
        return self.lean_noise > 0.0 or self.lean_rate_noise > 0.0

    def check(self) -> None:
        for k in ("lean_noise", "lean_rate_noise"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0.0):
                raise AtlasRobustnessError(f"case {self.name!r}: {k}={v!r} must be a finite std >= 0")
        if not (math.isfinite(self.lean_bias) and abs(self.lean_bias) < 0.1):
            raise AtlasRobustnessError(f"case {self.name!r}: lean_bias={self.lean_bias!r} must be within +-0.1 rad")
        for k in ("mass_scale", "com_height_scale"):
            v = getattr(self, k)
            if not (math.isfinite(v) and 0.5 <= v <= 1.5):
                raise AtlasRobustnessError(f"case {self.name!r}: {k}={v!r} must be within [0.5, 1.5]")
        d = self.delay
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not (
                math.isfinite(d) and 0.0 <= d <= MAX_CASE_DELAY):
            raise AtlasRobustnessError(f"case {self.name!r}: delay={d!r} must be a finite number of seconds in "
                                       f"[0, {MAX_CASE_DELAY}]")


#: the cases of docs/limit-aware.md: IMU noise at two levels, IMU bias both ways, and +-10 % of
#: the upper body's mass and centre-of-mass height
DEFAULT_CASES = (
    RobustnessCase("nominal (IMU lean)", "nominal"),
    RobustnessCase("IMU noise 0.5 mrad, 5 mrad/s", "noise_low", lean_noise=5e-4, lean_rate_noise=5e-3),
    RobustnessCase("IMU noise 2 mrad, 20 mrad/s", "noise_high", lean_noise=2e-3, lean_rate_noise=2e-2),
    RobustnessCase("IMU bias +2 mrad", "bias_plus", lean_bias=2e-3),
    RobustnessCase("IMU bias -2 mrad", "bias_minus", lean_bias=-2e-3),
    RobustnessCase("upper-body mass -10 %", "mass_minus", mass_scale=0.9),
    RobustnessCase("upper-body mass +10 %", "mass_plus", mass_scale=1.1),
    RobustnessCase("upper-body COM height -10 %", "com_height_minus", com_height_scale=0.9),
    RobustnessCase("upper-body COM height +10 %", "com_height_plus", com_height_scale=1.1),
)


def upper_body(ab) -> list[int]:
    """MuJoCo body ids above back_bkx: its child body (utorso) and everything it carries."""
    m = ab.am.model
    top = ab.am.ids["utorso"]
    out = []
    for b in range(m.nbody):
        a = b
        while a > 0 and a != top:
            a = int(m.body_parentid[a])
        if a == top:
            out.append(b)
    return out


def _balanced_data(ab):
    """MjData at the URDF robot's balanced pose (its identification's, whatever model the
    controller has: the perturbation is of the robot)."""
    from .model import import_mujoco, place

    mujoco = import_mujoco()
    d = ab.am.new_data()
    place(ab.am, d, ab.ankle_post + ab.ident.posture_offset, ab.waist_post)
    mujoco.mj_forward(ab.am.model, d)
    return d


@contextlib.contextmanager
def perturb_upper_body(ab, mass_scale: float = 1.0, com_height_scale: float = 1.0):
    """Within the block, ``ab``'s MuJoCo model has the perturbed upper body (module docstring;
    the centre-of-mass heights are taken at the URDF robot's balanced pose); the nominal model is
    restored on exit, also after an exception. The controller's model (``ab.params``,
    ``ab.theta0``, ``ab.waist_gravity``: the URDF identification or a params file) is not
    touched. Scales outside [0.5, 1.5] are refused (:func:`check_upper_body_scales`)."""
    check_upper_body_scales(mass_scale, com_height_scale)
    m = ab.am.model
    bodies = upper_body(ab)
    saved = (m.body_mass.copy(), m.body_inertia.copy(), m.body_ipos.copy())
    try:
        if com_height_scale != 1.0:
            d = _balanced_data(ab)
            z_axis = float(d.xanchor[ab.am.ids["waist_jnt"], 2])  # height of the back_bkx axis
            for b in bodies:
                dz = (com_height_scale - 1.0) * (float(d.xipos[b, 2]) - z_axis)
                R = d.xmat[b].reshape(3, 3)
                m.body_ipos[b] += R.T @ np.array([0.0, 0.0, dz])  # world shift in the body's frame
        if mass_scale != 1.0:
            for b in bodies:
                m.body_mass[b] *= mass_scale
                m.body_inertia[b] *= mass_scale
        yield bodies
    finally:
        m.body_mass[:], m.body_inertia[:], m.body_ipos[:] = saved


@dataclass
class AtlasRobustness:
    """Largest recovered lean [rad] toward each side (+ = left) per case, for one controller."""

    controller: str
    cases: list  # [RobustnessCase as dict, with "left" and "right" (rad) added]
    resolution: float  # rad, of the bisection
    duration: float  # s per run
    seeds: int  # noise seeds a noisy lean must pass with
    settings: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return asdict(self)

    def row(self, name: str) -> dict:
        """The case called ``name`` (its name or key)."""
        for c in self.cases:
            if name in (c["name"], c["key"]):
                return c
        raise KeyError(name)


def case_run(ab, controller, lean: float, case: RobustnessCase, seed: int = 0, duration: float = 6.0,
             gains: dict | None = None, estimator="none"):
    """One 3D run of ``case`` (its lean sensor's errors and delay; the lean from the IMU) from
    ``lean`` [rad]: the AtlasResult. The upper body is as ``ab``'s MuJoCo model has it now (inside
    :func:`perturb_upper_body` for a perturbed case)."""
    return ab.run(controller, lean=lean, duration=duration, gains=gains, lean_source="imu",
                  lean_bias=case.lean_bias, lean_noise=case.lean_noise, lean_rate_noise=case.lean_rate_noise,
                  delay=case.delay, seed=seed, estimator=estimator)


def _seeds(case: RobustnessCase, seeds: int) -> range:
    """The noise seeds a case is run with: ``seeds`` for a noisy one, one for a noise-free one
    (its run draws nothing: every seed gives the same run)."""
    return range(seeds if case.noisy else 1)


def _recovers(ab, controller, lean, case: RobustnessCase, duration, seeds, gains, estimator="none") -> bool:
    for seed in _seeds(case, seeds):
        if not case_run(ab, controller, lean, case, seed, duration, gains, estimator).upright:
            return False
    return True


def _check_search(hi, iterations, duration, seeds, estimator) -> None:
    """The bisection's settings (before any run): AtlasRobustnessError naming a bad one."""
    from ..estimation.estimator import EstimatorError, estimator_settings

    if isinstance(hi, bool) or not isinstance(hi, (int, float)) or not (math.isfinite(hi) and 0.0 < hi < 0.2):
        raise AtlasRobustnessError(f"hi={hi!r} must be in (0, 0.2) rad")
    if isinstance(iterations, bool) or not (isinstance(iterations, int) and 1 <= iterations <= 20):
        raise AtlasRobustnessError(f"iterations={iterations!r} must be an integer in [1, 20]")
    rules.DURATION(duration, "duration", AtlasRobustnessError)
    if isinstance(seeds, bool) or not (isinstance(seeds, int) and seeds >= 1):
        raise AtlasRobustnessError(f"seeds={seeds!r} must be an integer >= 1")
    try:
        estimator_settings(estimator, robot=True)
    except EstimatorError as err:
        raise AtlasRobustnessError(str(err)) from None


def _run_row(r, fraction: float | None, seed: int) -> dict:
    """One run as caught_range reports it (JSON-ready: a missing settle time is None)."""
    st = r.settle_time
    tail = np.asarray(r.t) >= float(r.t[-1]) - TAIL
    q, qd = np.abs(np.asarray(r.q)[tail]), np.abs(np.asarray(r.qd)[tail])
    return {"fraction": fraction, "lean": float(r.lean), "seed": seed, "status": r.status,
            "upright": bool(r.upright), "settled": bool(r.settled),
            "settle_time": float(st) if st is not None and math.isfinite(st) else None,
            "final_q1": float(r.final_q1), "final_q2": float(r.final_q2),
            "tail_max": {"q1": float(q[:, 0].max()), "q2": float(q[:, 1].max()), "q1_dot": float(qd[:, 0].max()),
                         "q2_dot": float(qd[:, 1].max())}}


def caught_range(ab, controller, case: RobustnessCase, side: str, hi: float = 0.024, iterations: int = 6,
                 duration: float = 6.0, seeds: int = 2, gains: dict | None = None, estimator="none",
                 fractions=(1.0, 0.9, 0.5), probe: float | None = None, progress=None) -> dict:
    """One side of one case (``ab``'s upper body as it is now: perturb it around the call):
    the largest lean toward ``side`` ("left" or "right") that ``controller`` catches (the
    bisection of :func:`atlas_robustness`: [0, hi] in ``iterations`` halvings, a noisy case
    caught with each of ``seeds`` seeds), then, at each of ``fractions`` of that lean and with
    each seed, the run's status: ``rests`` is the fraction of the caught runs (upright all run)
    that are balanced (at rest in the settle band), None when no run was caught (nothing caught
    above 0); each run also reports its final true lean and waist and its largest |q1|, |q2|,
    |q1_dot|, |q2_dot| over its last TAIL s. The runs at the caught lean itself are the
    bisection's own. ``probe`` [rad]: also
    the runs from that lean toward ``side`` (their final true lean and waist: where a biased
    lean rests). A JSON-ready dict; ``progress(text)`` after each bisection step."""
    if side not in SIDES:
        raise AtlasRobustnessError(f"side={side!r} must be one of {', '.join(SIDES)}")
    if not isinstance(case, RobustnessCase):
        raise AtlasRobustnessError(f"case {case!r} is not a RobustnessCase")
    case.check()
    _check_search(hi, iterations, duration, seeds, estimator)
    if probe is not None and not (isinstance(probe, (int, float)) and math.isfinite(probe) and 0.0 < abs(probe) < 0.2):
        raise AtlasRobustnessError(f"probe={probe!r} must be a lean in (0, 0.2) rad")
    sgn = SIDES[side]
    seen: dict = {}  # magnitude -> the bisection's runs there, one per seed (up to the first fall)
    steps = []

    def recovers(mag):
        runs = []
        for seed in _seeds(case, seeds):
            runs.append(case_run(ab, controller, sgn * mag, case, seed, duration, gains, estimator))
            if not runs[-1].upright:
                break
        seen[mag] = runs
        ok = all(r.upright for r in runs)
        steps.append({"lean": sgn * mag, "caught": ok, "statuses": [r.status for r in runs]})
        if progress is not None:
            progress(f"{case.name}, toward the {side}: {sgn * mag:+.5f} rad {'caught' if ok else 'not caught'}")
        return ok

    caught = largest_recovered(recovers, hi, iterations)
    rows = []
    if caught > 0.0:
        for frac in fractions:
            mag = frac * caught
            runs = seen.get(mag) if frac == 1.0 else None
            if runs is None:
                runs = [case_run(ab, controller, sgn * mag, case, seed, duration, gains, estimator)
                        for seed in _seeds(case, seeds)]
            rows += [_run_row(r, frac, seed) for seed, r in zip(_seeds(case, seeds), runs)]
    up = [r for r in rows if r["upright"]]
    out = {"side": side, "caught": caught, "resolution": hi / 2**iterations, "bisection": steps, "runs": rows,
           "caught_runs": len(up), "resting_runs": sum(r["status"] == "balanced" for r in up),
           "rests": (sum(r["status"] == "balanced" for r in up) / len(up)) if up else None}
    if probe is not None:
        out["probe"] = [_run_row(case_run(ab, controller, sgn * abs(probe), case, seed, duration, gains, estimator),
                                 None, seed) for seed in _seeds(case, seeds)]
    return out


def atlas_robustness(ab, controller="limit-aware", cases=DEFAULT_CASES, hi: float = 0.024, iterations: int = 6,
                     duration: float = 6.0, seeds: int = 2, gains: dict | None = None,
                     progress=None, estimator="none") -> AtlasRobustness:
    """For each case, the largest lean toward each side that ``controller`` catches in 3D
    (bisection over [0, hi] with ``iterations`` steps: resolution hi / 2^iterations; a noisy
    case must balance with each of ``seeds`` noise seeds), the controller reading the lean
    through ``estimator`` ("none": the measurement itself; "kf": the state estimator, as
    AtlasBalance.run). ``progress(text)`` after each step."""
    cases = list(cases)
    if not cases:
        raise AtlasRobustnessError("no robustness case given")
    for c in cases:
        if not isinstance(c, RobustnessCase):
            raise AtlasRobustnessError(f"case {c!r} is not a RobustnessCase")
        c.check()
    _check_search(hi, iterations, duration, seeds, estimator)
    name = controller if isinstance(controller, str) else type(controller).__name__
    rows = []
    total, done = 2 * len(cases) * iterations, 0
    for case in cases:
        row = asdict(case)
        row["key"] = case.key or case.name
        with perturb_upper_body(ab, case.mass_scale, case.com_height_scale):
            for side, sgn in (("left", 1.0), ("right", -1.0)):
                def recovers(mag, sgn=sgn, side=side):
                    nonlocal done
                    ok = _recovers(ab, controller, sgn * mag, case, duration, seeds, gains, estimator)
                    done += 1
                    if progress is not None:
                        progress(f"{done}/{total} runs: {name}, {case.name}, toward the {side}")
                    return ok

                row[side] = largest_recovered(recovers, hi, iterations)
        rows.append(row)
    return AtlasRobustness(controller=name, cases=rows, resolution=hi / 2**iterations, duration=duration,
                           seeds=seeds, settings={"hi": hi, "iterations": iterations, "lean_source": "imu",
                                     "criterion": "upright within the limits for the whole run",
                                     "estimator": estimator if isinstance(estimator, str) else repr(estimator)})
