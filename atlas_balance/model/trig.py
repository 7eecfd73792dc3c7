"""sin and cos together in plain floating-point arithmetic, for the compiled plant.

Why not ``math.sin``/``math.cos``: a call into libm cannot be vectorised, so the batch
simulator could only integrate one state at a time, and the trigonometry was most of the cost
of an RK4 step (four calls per stage). :func:`sincos` is branch-free arithmetic (a select picks
the quadrant), so LLVM vectorises a loop of RK4 steps across states ("lanes", see
:mod:`atlas_balance.simulation.kernels`), and the scalar and the vectorised loops do the same
IEEE operations in the same order: they agree bit for bit.

Method: Cody-Waite reduction x = n pi/2 + r with pi/2 split into three parts (the first two
carry 33 significant bits, so n * part is exact for |n| < 2^20, i.e. |x| < 1.6e6 rad), then the
Taylor series of sin and cos on |r| <= pi/4 up to r^15 and r^16 (the first omitted terms are
below 1e-16 relative there). ``tests/test_trig.py`` pins it to libm within 2 ulp over
|x| <= 1e6 and to exact special values; non-finite input gives nan.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# pi/2 = PIO2_1 + PIO2_2 + PIO2_3 (+ 1e-37), split from a 110-digit value of pi
PIO2_1 = float.fromhex("0x1.921fb54400000p+0")
PIO2_2 = float.fromhex("0x1.0b4611a600000p-34")
PIO2_3 = float.fromhex("0x1.3198a2e037073p-69")
INV_PIO2 = float.fromhex("0x1.45f306dc9c883p-1")  # 2/pi rounded

# Taylor coefficients (-1)^k / (2k+1)! and (-1)^k / (2k)!
_S = [(-1) ** k / math.factorial(2 * k + 1) for k in range(1, 8)]
_C = [(-1) ** k / math.factorial(2 * k) for k in range(1, 9)]
S3, S5, S7, S9, S11, S13, S15 = _S
C2, C4, C6, C8, C10, C12, C14, C16 = _C


@njit(cache=True, error_model="numpy")
def sincos(x):
    """(sin x, cos x) within 2 ulp of libm for |x| <= 1e6; nan for non-finite x."""
    n = np.floor(x * INV_PIO2 + 0.5)  # nearest multiple of pi/2 (float: no int conversion)
    r = ((x - n * PIO2_1) - n * PIO2_2) - n * PIO2_3
    z = r * r
    s = r + r * z * (S3 + z * (S5 + z * (S7 + z * (S9 + z * (S11 + z * (S13 + z * S15))))))
    c = 1.0 + z * (C2 + z * (C4 + z * (C6 + z * (C8 + z * (C10 + z * (C12 + z * (C14 + z * C16)))))))
    quadrant = n - 4.0 * np.floor(0.25 * n)  # n mod 4 in {0, 1, 2, 3}
    odd = quadrant == 1.0 or quadrant == 3.0
    sin_x = c if odd else s
    cos_x = s if odd else c
    if quadrant >= 2.0:
        sin_x = -sin_x
    if quadrant == 1.0 or quadrant == 2.0:
        cos_x = -cos_x
    return sin_x, cos_x
