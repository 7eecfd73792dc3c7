"""Gravity-load analysis (note Figs 2, 4, 5 and eq. 4).

Two sign conventions meet here (errata 2):

* the note's eq. 4 / Fig 5 fit the joint-1 gravity term itself, ``g(1) ~ k1 q1 + k2 q2``
  (about -20 and -4.8 for the note's example);
* from eq. 12 on, the control state is ``g := -g(1)`` and its linear model is
  ``g ~ Kg1 q1 + Kg2 q2`` with ``Kg1, Kg2 > 0`` for an upright robot.

This package stores the second pair: :class:`GravityModel` holds ``Kg1, Kg2`` of ``g = -g(1)``,
and ``GravityFit.g1_coefficients`` gives the note's Fig 5 numbers ``(-Kg1, -Kg2)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .dynamics import gravity_load
from .params import AcrobotParams


@dataclass(frozen=True)
class GravityModel:
    """Linear model of the control state g = -g(1) ~ Kg1 q1 + Kg2 q2 (eqs. 4, 12, 14).

    Kg1: N m/rad, Kg2: N m/rad. Positive for an upright, top-heavy acrobot.
    """

    Kg1: float
    Kg2: float

    def __post_init__(self) -> None:
        for name in ("Kg1", "Kg2"):
            v = float(getattr(self, name))
            if not np.isfinite(v):
                raise InputError(f"gravity model {name}={v!r} is not finite")
            object.__setattr__(self, name, v)
        if self.Kg1 <= 0:
            raise InputError(f"gravity model Kg1={self.Kg1!r} must be > 0 (upright must be unstable)")

    def load(self, q) -> np.ndarray:
        """Linear g = Kg1 q1 + Kg2 q2 [N m]."""
        q = np.asarray(q, dtype=float)
        return self.Kg1 * q[..., 0] + self.Kg2 * q[..., 1]

    def rate(self, qd) -> np.ndarray:
        """g_dot = Kg1 qd1 + Kg2 qd2 [N m/s]."""
        qd = np.asarray(qd, dtype=float)
        return self.Kg1 * qd[..., 0] + self.Kg2 * qd[..., 1]


def linearized_gravity_model(params: AcrobotParams) -> GravityModel:
    """Tangent model at upright: Kg1 = -(d + e), Kg2 = -e."""
    return GravityModel(Kg1=-(params.d + params.e), Kg2=-params.e)


#: Default fit box (rad) for the gravity model: small leans and the waist's +-0.6 rad range of
#: motion (the note's "expected range of motion", eq. 4). For the note's example this gives
#: g(1) ~ -19.3 q1 - 4.72 q2, the note's "-20 q1 - 4.8 q2".
DEFAULT_FIT_Q1 = (-0.1, 0.1)
DEFAULT_FIT_Q2 = (-0.6, 0.6)


@dataclass(frozen=True)
class GravityFit:
    """Least-squares fit of g(1) over a box, with its errors (Fig 5)."""

    model: GravityModel
    q1_range: tuple[float, float]
    q2_range: tuple[float, float]
    rms_error: float  # N m, over the whole box
    max_error: float  # N m, over the whole box
    band: float  # N m: the |g(1)| band examined
    band_fraction: float  # fraction of the box where |g(1)| <= band
    band_max_error: float  # N m, largest fit error where |g(1)| <= band
    band_q1_extent: tuple[float, float]  # q1 range covered by the band at q2 = 0

    @property
    def g1_coefficients(self) -> tuple[float, float]:
        """The note's eq. 4 / Fig 5 numbers: g(1) ~ k1 q1 + k2 q2 with (k1, k2) = (-Kg1, -Kg2)."""
        return (-self.model.Kg1, -self.model.Kg2)

    def to_dict(self) -> dict:
        return {
            "Kg1": self.model.Kg1,
            "Kg2": self.model.Kg2,
            "g1_coefficients": list(self.g1_coefficients),
            "q1_range": list(self.q1_range),
            "q2_range": list(self.q2_range),
            "rms_error": self.rms_error,
            "max_error": self.max_error,
            "band": self.band,
            "band_fraction": self.band_fraction,
            "band_max_error": self.band_max_error,
            "band_q1_extent": list(self.band_q1_extent),
        }


def fit_gravity_model(
    params: AcrobotParams,
    q1_range: tuple[float, float] = DEFAULT_FIT_Q1,
    q2_range: tuple[float, float] = DEFAULT_FIT_Q2,
    n: int = 121,
    band: float = 5.0,
) -> GravityFit:
    """Least-squares g(1) ~ k1 q1 + k2 q2 (no intercept) on an n x n grid of the box."""
    for name, rng in (("q1_range", q1_range), ("q2_range", q2_range)):
        lo, hi = float(rng[0]), float(rng[1])
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise InputError(f"{name}={rng!r} must be a finite (low, high) with low < high")
    if n < 3:
        raise InputError(f"n={n!r} must be at least 3")
    q1 = np.linspace(q1_range[0], q1_range[1], n)
    q2 = np.linspace(q2_range[0], q2_range[1], n)
    Q1, Q2 = np.meshgrid(q1, q2, indexing="ij")
    G1 = gravity_load(params, np.stack([Q1, Q2], axis=-1))
    A = np.stack([Q1.ravel(), Q2.ravel()], axis=1)
    (k1, k2), *_ = np.linalg.lstsq(A, G1.ravel(), rcond=None)
    err = G1 - (k1 * Q1 + k2 * Q2)
    inband = np.abs(G1) <= band
    band_err = float(np.max(np.abs(err[inband]))) if inband.any() else float("nan")
    # extent of the band along q1 at q2 = 0 (upright waist)
    q1_fine = np.linspace(q1_range[0], q1_range[1], 2001)
    g_fine = gravity_load(params, np.stack([q1_fine, np.zeros_like(q1_fine)], axis=-1))
    ok = q1_fine[np.abs(g_fine) <= band]
    extent = (float(ok.min()), float(ok.max())) if ok.size else (float("nan"), float("nan"))
    return GravityFit(
        model=GravityModel(Kg1=-k1, Kg2=-k2),
        q1_range=(float(q1_range[0]), float(q1_range[1])),
        q2_range=(float(q2_range[0]), float(q2_range[1])),
        rms_error=float(np.sqrt(np.mean(err**2))),
        max_error=float(np.max(np.abs(err))),
        band=float(band),
        band_fraction=float(np.mean(inband)),
        band_max_error=band_err,
        band_q1_extent=extent,
    )


def equilibrium_q1(params: AcrobotParams, q2) -> np.ndarray:
    """The q1 at which g(1) = 0 for a frozen waist angle q2 (Fig 2, the black line of Fig 8).

    From d sin q1 + e sin(q1 + q2) = 0:  tan q1 = -e sin q2 / (d + e cos q2).
    """
    q2 = np.asarray(q2, dtype=float)
    num = -params.e * np.sin(q2)
    den = params.d + params.e * np.cos(q2)
    # arctan(num/den) on the branch |q1| <= pi/2, defined also where den = 0.
    return np.arctan2(num * np.sign(den + (den == 0)), np.abs(den))


def gravity_load_grid(params: AcrobotParams, q1_range, q2_range, n: int = 201):
    """(q1, q2, G1) arrays on a grid, for contour plots of constant g(1) (Fig 5)."""
    q1 = np.linspace(q1_range[0], q1_range[1], n)
    q2 = np.linspace(q2_range[0], q2_range[1], n)
    Q1, Q2 = np.meshgrid(q1, q2, indexing="ij")
    return Q1, Q2, gravity_load(params, np.stack([Q1, Q2], axis=-1))
