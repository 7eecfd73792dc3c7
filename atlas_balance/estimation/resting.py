"""How still can the robot rest, read through a noisy IMU? A lower bound for any linear stabiliser.

The settle band asks the waist rate to stay within ``rate_tol`` (0.05 rad/s) for ``settle_hold``
(0.5 s). Near upright the unstable lean cannot be held without the waist reacting to what the
lean measurement says, so the measurement's noise sets a floor on how much the waist must move.
This module computes that floor for the acrobot linearised about upright
(``model.state_space``'s model with the waist *acceleration* as the input: an ideal servo, so
every waist motion a real PD servo makes is allowed and the bound stays a bound):

    x = (q1, q2, q1_dot, q2_dot),  x[k+1] = Ad x[k] + Bd u[k] + w[k],  y[k] = x[k] + v[k],

the zero-order-hold discretisation over the control period, v white (one draw per tick, as the
package's simulations and its 3D loop draw: ``lean_noise`` on q1, ``lean_rate_noise`` on
q1_dot, the encoder's on q2, q2_dot), w an unmodelled lean acceleration (``accel_sd``,
rad/s^2/sqrt(Hz); 0: a perfect model, the most optimistic case).

Over all causal controllers the stationary E[q2_dot^2] is least for the LQG loop (the steady
Kalman filter behind the LQR of cost q2_dot^2, separation principle), and that least value is
approached by LQR weights ``EPS`` on the other states and on the input; the exact stationary
covariance of the loop (plant and filter error) comes from a discrete Lyapunov equation. For a
*linear* stabiliser q2_dot is Gaussian, so the probability that it is inside the band at one
instant is at most erf(rate_tol / (sqrt 2 sd_min)), and for a whole window of ``settle_hold``
less still: :func:`rest_bound` reports both, the window's by a Monte Carlo run of the
least-variance loop (the share of windows in which |q2_dot| stays inside the band).

tests/test_resting.py checks the loop's covariance against a simulation, the scaling with
the noise, and that no other LQR weights behind the same filter beat the bound.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import scipy.linalg

from ..rules import NON_NEGATIVE, POSITIVE, whole_in
from ..model.state_space import linearize_upright_acceleration

#: the LQR weight on q1, q2, q1_dot and on the input, relative to q2_dot's (the bound is their limit to 0)
EPS = 1e-6
#: the least encoder noise assumed [rad, rad/s] (a perfect encoder makes the filter's equation singular)
ENCODER_FLOOR = (1e-7, 1e-6)


@dataclass(frozen=True)
class RestBound:
    """The least waist motion at rest behind a noisy lean measurement (module docstring).

    waist_rate_sd: rad/s, the least stationary std of q2_dot over all stabilisers (the
        least-variance loop; its q1, q2 drift: it is a bound, not a controller);
    estimate_sd: (q1, q1_dot) std of the steady filter's estimate error [rad, rad/s];
    instant_share: the most the waist rate of a linear stabiliser can be inside the band at one
        instant, erf(rate_tol / (sqrt 2 waist_rate_sd)): a window of ``settle_hold`` needs every
        instant;
    window_share: the best share of stationary ``settle_hold`` windows inside the whole settle
        band (|q1| <= angle_tol, |q2| <= waist_tol, both rates <= rate_tol) found by a search over
        LQR weights behind the steady filter (Monte Carlo, ``windows`` windows, common random
        numbers), with those weights (``best_weights``: q1, q2, q1_dot, q2_dot, input).
    """

    lean_noise: float
    lean_rate_noise: float
    accel_sd: float
    control_dt: float
    band: tuple
    settle_hold: float
    waist_rate_sd: float
    estimate_sd: tuple
    instant_share: float
    window_share: float
    best_weights: tuple
    windows: int

    def to_json(self) -> dict:
        """JSON-ready (tuples as lists, NaN as null: no search run)."""
        from ..output import json_clean

        return json_clean(asdict(self))


def discrete_model(params, control_dt: float):
    """(Ad, Bd) of the acrobot linearised about upright, state (q1, q2, q1_dot, q2_dot), input the
    waist acceleration q2_ddot (model.state_space.linearize_upright_acceleration), held over
    ``control_dt`` (zero-order hold, exact)."""
    A, B = linearize_upright_acceleration(params)
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, 5))]]) * control_dt)
    return M[:4, :4], M[:4, 4:]


def noise_covariances(lean_noise, lean_rate_noise, accel_sd, control_dt, waist_noise=0.0, waist_rate_noise=0.0):
    """(W, R): the process noise per tick (accel_sd on q1_dot, a tiny floor elsewhere) and the
    measurement noise of (q1, q2, q1_dot, q2_dot), the encoder's at least ENCODER_FLOOR."""
    R = np.diag([lean_noise**2, max(waist_noise, ENCODER_FLOOR[0]) ** 2, lean_rate_noise**2,
                 max(waist_rate_noise, ENCODER_FLOOR[1]) ** 2])
    W = np.diag([0.0, 0.0, accel_sd**2 * control_dt, 0.0]) + 1e-18 * np.eye(4)
    return W, R


def filter_gain(Ad, W, R):
    """(L, P): the steady Kalman gain of the filtered estimate x[k|k] = x[k|k-1] + L (y - x[k|k-1])
    and the predicted error covariance P (y = x + v)."""
    P = scipy.linalg.solve_discrete_are(Ad.T, np.eye(4), W, R)
    return P @ np.linalg.inv(P + R), P


def lqr_gain(Ad, Bd, weights, r):
    """K of u = -K x minimising sum x'diag(weights)x + r u^2 (discrete)."""
    S = scipy.linalg.solve_discrete_are(Ad, Bd, np.diag(weights), r * np.eye(1))
    return np.linalg.solve(r + Bd.T @ S @ Bd, Bd.T @ S @ Ad)


def loop_matrices(Ad, Bd, K, L):
    """(F, G) of the loop on z = (x, e), e = x - x[k|k-1], driven by (w, v):
    z[k+1] = F z[k] + G (w, v)[k] with u = -K x[k|k]."""
    I = np.eye(4)
    F = np.block([[Ad - Bd @ K, Bd @ K @ (I - L)], [np.zeros((4, 4)), Ad @ (I - L)]])
    G = np.block([[I, -Bd @ K @ L], [I, -Ad @ L]])
    return F, G


def loop_covariance(Ad, Bd, K, L, W, R) -> np.ndarray:
    """The stationary covariance of z = (x, e) (a discrete Lyapunov equation); ValueError when
    the loop is not stable."""
    F, G = loop_matrices(Ad, Bd, K, L)
    if np.max(np.abs(np.linalg.eigvals(F))) >= 1.0:
        raise ValueError("the loop is not stable")
    N = scipy.linalg.block_diag(W, R)
    return scipy.linalg.solve_discrete_lyapunov(F, G @ N @ G.T)


def rest_bound(params, lean_noise: float, lean_rate_noise: float, control_dt: float = 1e-3, accel_sd: float = 0.0,
               waist_noise: float = 0.0, waist_rate_noise: float = 0.0, angle_tol: float = 0.01,
               waist_tol: float = 0.05, rate_tol: float = 0.05, settle_hold: float = 0.5, windows: int = 2000,
               seed: int = 0, search: bool = True) -> RestBound:
    """The least waist motion at rest behind the lean measurement's noise, and the best share of
    settle windows a search over LQR stabilisers finds (module docstring; ``search=False``: no
    search, window_share NaN). The lean's noise must be > 0 (a perfect lean sensor needs no
    waist motion: no bound); the defaults are the 3D loop's settle band and control period."""
    lean_noise = POSITIVE(lean_noise, "lean_noise")
    for name, v in (("lean_rate_noise", lean_rate_noise), ("accel_sd", accel_sd), ("waist_noise", waist_noise),
                    ("waist_rate_noise", waist_rate_noise)):
        NON_NEGATIVE(v, name)
    for name, v in (("control_dt", control_dt), ("angle_tol", angle_tol), ("waist_tol", waist_tol),
                    ("rate_tol", rate_tol), ("settle_hold", settle_hold)):
        POSITIVE(v, name)
    windows = whole_in(1)(windows, "windows")
    Ad, Bd = discrete_model(params, control_dt)
    W, R = noise_covariances(lean_noise, max(lean_rate_noise, 1e-9), accel_sd, control_dt, waist_noise,
                             waist_rate_noise)
    L, P = filter_gain(Ad, W, R)
    Z = loop_covariance(Ad, Bd, lqr_gain(Ad, Bd, (EPS, EPS, EPS, 1.0), EPS), L, W, R)
    sd = math.sqrt(Z[3, 3])
    Pf = (np.eye(4) - L) @ P  # the filtered estimate's error covariance
    band = (angle_tol, waist_tol, rate_tol, rate_tol)
    share, weights = (best_window_share(Ad, Bd, L, W, R, band, settle_hold, control_dt, windows, seed) if search
                      else (math.nan, (math.nan,) * 5))
    return RestBound(lean_noise=float(lean_noise), lean_rate_noise=float(lean_rate_noise), accel_sd=float(accel_sd),
                     control_dt=float(control_dt), band=band, settle_hold=float(settle_hold), waist_rate_sd=sd,
                     estimate_sd=(float(np.sqrt(Pf[0, 0])), float(np.sqrt(Pf[2, 2]))),
                     instant_share=float(math.erf(rate_tol / (math.sqrt(2.0) * sd))), window_share=share,
                     best_weights=weights, windows=windows)


#: the search's starting LQR weights (log10 of q1, q2, q1_dot and the input, q2_dot's weight 1)
SEARCH_STARTS = ((0.0, 0.0, 0.0, -2.0), (2.0, 0.0, 0.0, -2.0), (-3.0, -3.0, -3.0, -4.0), (0.0, 2.0, 1.0, -1.0),
                 (-1.0, -2.0, -1.0, -3.0))


def best_window_share(Ad, Bd, L, W, R, band, settle_hold, control_dt, windows, seed):
    """(share, weights): the largest share of stationary settle windows inside ``band`` over LQR
    weights behind the filter L (Nelder-Mead on the log weights from each of SEARCH_STARTS, the
    same random numbers for every candidate)."""
    import scipy.optimize

    def share(logw):
        w = 10.0 ** np.clip(logw, -8.0, 8.0)
        try:
            K = lqr_gain(Ad, Bd, (w[0], w[1], w[2], 1.0), w[3])
            Z = loop_covariance(Ad, Bd, K, L, W, R)
        except (ValueError, np.linalg.LinAlgError):
            return 0.0
        return window_share(Ad, Bd, K, L, W, R, band, settle_hold, control_dt, windows, seed, Z)

    best, best_w = -1.0, None
    for x0 in SEARCH_STARTS:
        res = scipy.optimize.minimize(lambda x: -share(x), np.array(x0), method="Nelder-Mead",
                                      options={"xatol": 0.05, "fatol": 0.5 / windows, "maxfev": 80,
                                               "initial_simplex": np.array(x0) + np.vstack([np.zeros(4), np.eye(4)])})
        if -res.fun > best:
            best, best_w = -res.fun, res.x
    w = 10.0 ** np.clip(best_w, -8.0, 8.0)
    return float(best), (float(w[0]), float(w[1]), float(w[2]), 1.0, float(w[3]))


def simulate_loop(Ad, Bd, K, L, W, R, steps: int, runs: int, seed: int = 0, z0=None) -> np.ndarray:
    """The state x = (q1, q2, q1_dot, q2_dot) of ``runs`` independent runs of the loop over
    ``steps`` ticks, shape (runs, steps, 4), each started from a draw of ``z0`` (the loop's
    covariance; None: at zero)."""
    F, G = loop_matrices(Ad, Bd, K, L)
    rng = np.random.default_rng(seed)
    N = scipy.linalg.block_diag(W, R)
    Nh = np.linalg.cholesky(N + 1e-30 * np.eye(8))
    z = np.zeros((runs, 8))
    if z0 is not None:
        z = rng.standard_normal((runs, 8)) @ np.linalg.cholesky(z0 + 1e-30 * np.eye(8)).T
    out = np.empty((runs, steps, 4))
    FT, GN = F.T, (G @ Nh).T
    for k in range(steps):
        out[:, k] = z[:, :4]
        z = z @ FT + rng.standard_normal((runs, 8)) @ GN
    return out


def in_band(x, band) -> np.ndarray:
    """Per run of ``x`` (runs, steps, 4): inside the settle band (|q1|, |q2|, |q1_dot|, |q2_dot| <=
    band's four entries) at every tick."""
    return np.all(np.abs(x) <= np.asarray(band, dtype=float), axis=(1, 2))


def window_share(Ad, Bd, K, L, W, R, band, settle_hold, control_dt, windows, seed, Z) -> float:
    """The share of independent stationary windows of ``settle_hold`` s inside the settle band
    ``band`` throughout (each window started from a draw of the stationary covariance Z)."""
    steps = max(1, int(round(settle_hold / control_dt)))
    return float(np.mean(in_band(simulate_loop(Ad, Bd, K, L, W, R, steps, windows, seed, Z), band)))
