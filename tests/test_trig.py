"""The arithmetic sin/cos of the plant (model/trig.py) against libm, and the plant kernels that
use it against the direct formula with math.sin(q1 + q2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from atlas_balance.model import kernels as MK
from atlas_balance.model.trig import PIO2_1, PIO2_2, PIO2_3, sincos


@njit(cache=False)
def _sincos_array(x):
    s = np.empty_like(x)
    c = np.empty_like(x)
    for i in range(x.shape[0]):
        s[i], c[i] = sincos(x[i])
    return s, c


def _ulp_error(got, ref):
    return np.abs(got - ref) / np.spacing(np.maximum(np.abs(ref), 1e-300))


def test_pi_over_two_split():
    """The three parts add up to pi/2 (to double rounding) and the first two are short enough
    that n * part is exact for |n| < 2^20."""
    assert PIO2_1 + PIO2_2 + PIO2_3 == math.pi / 2
    for part in (PIO2_1, PIO2_2):
        mantissa = float.hex(part).split(".")[1].split("p")[0]
        assert int(mantissa, 16) % (1 << 20) == 0, part


@pytest.mark.parametrize("half_width, max_ulp", [(1.0, 1.0), (4.0, 1.0), (100.0, 1.0), (1e6, 2.0)])
def test_within_ulps_of_libm(half_width, max_ulp):
    x = np.random.default_rng(0).uniform(-half_width, half_width, 400_000)
    s, c = _sincos_array(x)
    assert _ulp_error(s, np.sin(x)).max() <= max_ulp
    assert _ulp_error(c, np.cos(x)).max() <= max_ulp


def test_near_multiples_of_pi_over_two():
    """Relative accuracy where the result is small: the reduction is exact enough."""
    k = np.arange(-2000, 2001)
    x = k * (math.pi / 2)
    x = np.concatenate([x, np.nextafter(x, np.inf), np.nextafter(x, -np.inf)])
    s, c = _sincos_array(x)
    assert _ulp_error(s, np.sin(x)).max() <= 2.0
    assert _ulp_error(c, np.cos(x)).max() <= 2.0


def test_special_values():
    s, c = _sincos_array(np.array([0.0, 1e-300, math.inf, -math.inf, math.nan]))
    assert s[0] == 0.0 and c[0] == 1.0
    assert s[1] == 1e-300 and c[1] == 1.0
    assert np.all(np.isnan(s[2:])) and np.all(np.isnan(c[2:]))


def test_sin_cos_identities():
    x = np.random.default_rng(1).uniform(-10, 10, 10_000)
    s, c = _sincos_array(x)
    np.testing.assert_allclose(s * s + c * c, 1.0, rtol=0, atol=4e-16)
    s_neg, c_neg = _sincos_array(-x)
    np.testing.assert_array_equal(s_neg, -s)  # odd and even exactly: the reduction is symmetric
    np.testing.assert_array_equal(c_neg, c)


def test_accel_angle_sum_matches_direct_formula(seed_params):
    """accel takes sin(q1 + q2) from the angle sum; the direct libm formula agrees to rounding."""
    plant = MK.plant_vector(seed_params)
    a, b, c, d, e = seed_params.constants
    rng = np.random.default_rng(2)
    for _ in range(200):
        q1, q2, w1, w2, tau = rng.uniform(-3, 3, 5)
        m11 = a + b + 2 * c * math.cos(q2)
        m12 = b + c * math.cos(q2)
        det = m11 * b - m12 * m12
        r1 = c * math.sin(q2) * (2 * w1 * w2 + w2 * w2) - (d * math.sin(q1) + e * math.sin(q1 + q2))
        r2 = tau - c * math.sin(q2) * w1 * w1 - e * math.sin(q1 + q2)
        ref = ((b * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det)
        got = MK.accel(plant, q1, q2, w1, w2, tau)
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13)
