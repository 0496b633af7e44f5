"""Fixed-point primitives for the integer ASMC, mixer and trajectory evaluation.

Design
------
Every signal is a Python ``int`` holding a two's-complement int32 value ``v`` that stands for
``v * 2**-q``; ``q`` is the signal's Q-format (named ``Q_*`` constants below, listed with ranges
in docs/fixed-point.md). The arithmetic a 32-bit microcontroller without an FPU does:

- adds/subtracts saturate to int32 (:func:`sat32`, :func:`add`, :func:`sub`);
- products are formed in int64 (``a * b`` of two int32 values is < 2**62) and brought back to
  int32 by a *rounding* right shift (:func:`mul`: add half an LSB, arithmetic shift; error
  <= 1/2 LSB of the result) followed by saturation;
- sums of products (squared norms) are accumulated in int64, as a 64-bit multiply-accumulate
  does; they are only ever fed to :func:`rsqrt` / compared, never stored;
- the only divisions are by constants (shifts, or a multiply by a reciprocal constant computed
  at configuration time) and the two documented reciprocals :func:`recip` (Newton, 3 steps)
  and :func:`rsqrt` (table + Newton, 3 steps). Normalisation uses the bit length (CLZ).

Trigonometry (angles in Q16 rad at the interface):

- :func:`sincos`: angle -> binary angle (2**32 per turn, wrap-around is free), octant
  reduction, odd/even Taylor polynomials on [0, pi/4] in Q30. Truncation <= 1.8e-9, rounding
  in the polynomial and the octant map <= 8 LSB(Q30) = 7.5e-9, binary-angle rounding 7.3e-10:
  ``SINCOS_ERR = 1.2e-8``; the rounded turn constant adds ``|a| * SINCOS_ERR_PER_RAD`` (2**-30).
- :func:`atan2`: octant reduction, ``t = min/max`` by :func:`recip`, table ``atan(k/16)`` and
  ``atan(d) ~ d - d^3/3 + d^5/5`` for ``d = (t - k/16) / (1 + t k/16)``, ``|d| <= 1/32``
  (truncation <= 3.2e-12). Bound ``ATAN2_ERR = 2e-8`` rad before the final rounding to Q16.
- :func:`asin` via ``atan2(s, sqrt(1 - s^2))``.
- :func:`rsqrt`: relative error <= ``RSQRT_REL_ERR = 2e-8``; :func:`recip`: ``RECIP_REL_ERR = 1e-8``.

The tables are computed once at import with ``math`` (they stand for ROM constants generated
offline); the hot-path functions contain no float literal and no true division (checked by
tests/firmware_py/test_fixed_point.py).
"""

from __future__ import annotations

import math

INT32_MAX = (1 << 31) - 1
INT32_MIN = -(1 << 31)

# Named Q-formats (fractional bits). See docs/fixed-point.md for ranges.
Q_KIN = 16  # positions m, velocities m/s, accelerations m/s^2, angles rad, rates rad/s, sigma, w
Q_FORCE = 16  # forces and thrust [N]
Q_GAIN = 24  # surface / reaching gains, 1/phi, eps, adaptation rates
Q_INT = 28  # integral of the error [m s] or [rad s]
Q_EST = 24  # disturbance estimates [N] / [N m], torques [N m], inertia scale, spool thrust [N]
Q_MASS = 27  # mass estimate [kg]
Q_INERTIA = 30  # inertias [kg m^2]
Q_DT = 31  # loop period [s]
Q_RATE = 20  # adaptation rates d(estimate)/dt [N/s, N m/s, kg/s, 1/s] (range +-2048)
Q_UNIT = 30  # dimensionless in [-2, 2): unit vectors, sin/cos, fractions, filter constants
Q_ANG = 29  # angles inside trig routines [rad]
Q_RECIP = 29  # mantissa of reciprocal / rsqrt results, in (1, 2]

SINCOS_ERR = 1.2e-8
SINCOS_ERR_PER_RAD = 2.0 ** -30
ATAN2_ERR = 2e-8
RSQRT_REL_ERR = 2e-8
RECIP_REL_ERR = 1e-8


# --------------------------------------------------------------------------- boundary (float)
def to_q(x: float, q: int) -> int:
    """Boundary conversion float -> saturated int32 in Q``q`` (sensor driver side)."""
    if x != x:  # NaN
        raise ValueError(f"fixed.to_q: NaN cannot be converted to Q{q}")
    v = x * (1 << q) if q >= 0 else x / (1 << -q)
    if v >= INT32_MAX:
        return INT32_MAX
    if v <= INT32_MIN:
        return INT32_MIN
    return int(round(v))


def to_q_checked(name: str, x: float, q: int) -> int:
    """Configuration conversion: ValueError if ``x`` does not fit int32 in Q``q``."""
    v = x * (1 << q)
    if not (math.isfinite(v) and INT32_MIN <= v <= INT32_MAX):
        raise ValueError(f"fixed-point config: {name}={x!r} does not fit Q{q} (|x| < {2.0 ** (31 - q)})")
    return int(round(v))


def from_q(v: int, q: int) -> float:
    """Boundary conversion int in Q``q`` -> float (motor driver side)."""
    return v / (1 << q)


# --------------------------------------------------------------------------- arithmetic (hot path)
def sat32(x: int) -> int:
    """Saturate to int32."""
    if x > INT32_MAX:
        return INT32_MAX
    if x < INT32_MIN:
        return INT32_MIN
    return x


def rshift(x: int, s: int) -> int:
    """Rounding arithmetic shift right by ``s`` (left if ``s < 0``): error <= 1/2 LSB."""
    if s > 0:
        return (x + (1 << (s - 1))) >> s
    return x << -s


def add(a: int, b: int) -> int:
    return sat32(a + b)


def sub(a: int, b: int) -> int:
    return sat32(a - b)


def mul(a: int, b: int, s: int) -> int:
    """int32 x int32 -> int64 product, rounding shift by ``s``, saturate to int32."""
    p = a * b
    if s > 0:
        p = (p + (1 << (s - 1))) >> s
    r = p
    if r > INT32_MAX:
        return INT32_MAX
    if r < INT32_MIN:
        return INT32_MIN
    return r


def clamp(x: int, lo: int, hi: int) -> int:
    return lo if x < lo else (hi if x > hi else x)


# --------------------------------------------------------------------------- reciprocal / rsqrt
_ONE_Q29 = 1 << 29
_R48_17 = (48 << 29) // 17  # 48/17 in Q29 (integer construction: exact to 1 LSB)
_R32_17 = (32 << 29) // 17  # 32/17 in Q29


def recip(x: int) -> tuple[int, int]:
    """Reciprocal of a positive integer ``x``: returns ``(y, s)`` with ``1/x ~= y * 2**-s``.

    ``x`` is normalised to ``m in [2**30, 2**31)`` (``m/2**31 in [0.5, 1)``) by its bit length;
    ``y0 = 48/17 - 32/17 m`` (error <= 1/17), three Newton steps ``y <- y (2 - m y)`` give
    relative error <= (1/17)**8 + rounding < 1e-8 (``RECIP_REL_ERR``). ``y`` is in Q29, (1, 2].
    """
    if x <= 0:
        raise ValueError(f"fixed.recip: argument must be > 0, got {x}")
    sh = x.bit_length() - 31
    m = x >> sh if sh >= 0 else x << -sh  # truncation: relative error < 2**-30
    y = _R48_17 - ((_R32_17 * m) >> 31)
    for _ in range(3):
        e = (m * y + (1 << 30)) >> 31  # m y in Q29 (~1)
        y = (y * ((2 << 29) - e) + (1 << 28)) >> 29
    # 1/x = 1/(m 2**sh) = (1/(m 2**-31)) 2**-(31+sh) = y 2**-(29+31+sh)
    return y, 60 + sh


def _rsqrt_table() -> tuple[int, ...]:
    # 48 entries over mf in [0.25, 1): 1/sqrt at each interval midpoint, Q29 (ROM table).
    out = []
    for i in range(48):
        mid = 0.25 + (i + 0.5) / 64.0
        out.append(int(round((1 << 29) / math.sqrt(mid))))
    return tuple(out)


_RSQRT_TAB = _rsqrt_table()


def _rsqrt_parts(x: int) -> tuple[int, int, int]:
    sh = x.bit_length() - 30
    if sh & 1:
        sh += 1
    m = x >> sh if sh >= 0 else x << -sh  # in [2**28, 2**30)
    y = _RSQRT_TAB[(m >> 24) - 16]  # top bits: (mf - 0.25) * 64
    for _ in range(3):
        y2 = (y * y + (1 << 28)) >> 29  # Q29
        t = (m * y2 + (1 << 29)) >> 30  # mf y^2 in Q29
        y = (y * ((3 << 29) - t) + (1 << 29)) >> 30  # y (3 - t)/2 in Q29
    return m, y, sh


def rsqrt(x: int) -> tuple[int, int]:
    """Inverse square root of a positive integer ``x`` (may be int64): ``1/sqrt(x) ~= y * 2**-s``.

    ``x`` is normalised by an even shift to ``m in [2**28, 2**30)`` (``mf = m/2**30 in [0.25,
    1)``; the truncation costs < 2**-28 relative, 2**-29 after the square root); a 48-entry
    table of midpoints (relative error <= 0.016) seeds three Newton steps
    ``y <- y (3 - mf y^2) / 2``: 0.016 -> 3.8e-4 -> 2.2e-7 -> 7e-14, plus a few LSB(Q29) of
    rounding: ``RSQRT_REL_ERR = 2e-8``. ``y`` is in Q29, (1, 2].
    """
    if x <= 0:
        raise ValueError(f"fixed.rsqrt: argument must be > 0, got {x}")
    _, y, sh = _rsqrt_parts(x)
    # x = mf 2**(30+sh); 1/sqrt(x) = y 2**-29 2**-(15 + sh/2)
    return y, 44 + (sh >> 1)


def sqrt_q(x: int, q_in: int, q_out: int) -> int:
    """sqrt of a non-negative integer ``x`` in Q``q_in`` (``q_in`` even; int64 allowed), in Q``q_out``.

    ``sqrt(mf) = mf * rsqrt(mf)`` on the normalised mantissa (product < 2**60); relative error
    <= RSQRT_REL_ERR, plus 1/2 LSB of the result.
    """
    if x <= 0:
        return 0
    m, y, sh = _rsqrt_parts(x)
    # sqrt(x 2**-q_in) 2**q_out = m y 2**-(44 - sh/2 + q_in/2 - q_out)
    return sat32(rshift(m * y, 44 - (sh >> 1) + (q_in >> 1) - q_out))


# --------------------------------------------------------------------------- trigonometry
_TWO_PI_Q16 = int(round(2.0 * math.pi * (1 << 16)))
_PI_Q16 = int(round(math.pi * (1 << 16)))
_BAM_PER_Q16 = int(round((1 << 32) / (2.0 * math.pi)))  # Q16 multiplier: rad Q16 -> 2**32/turn
_HALF_PI_Q30 = int(round(math.pi / 2.0 * (1 << 30)))
_S3 = int(round((1 << 30) / 6.0))
_S5 = int(round((1 << 30) / 120.0))
_S7 = int(round((1 << 30) / 5040.0))
_S9 = int(round((1 << 30) / 362880.0))
_C2 = int(round((1 << 30) / 2.0))
_C4 = int(round((1 << 30) / 24.0))
_C6 = int(round((1 << 30) / 720.0))
_C8 = int(round((1 << 30) / 40320.0))
_C10 = int(round((1 << 30) / 3628800.0))
_ONE_Q30 = 1 << 30


def wrap_pi_q16(a: int) -> int:
    """Wrap a Q16 angle to [-pi, pi] (by the rounded constant 2 pi: +-1/2 LSB per wrap)."""
    while a > _PI_Q16:
        a -= _TWO_PI_Q16
    while a < -_PI_Q16:
        a += _TWO_PI_Q16
    return a


def _sc_poly(x: int) -> tuple[int, int]:
    """sin, cos of x in Q30, 0 <= x <= pi/4 (Taylor to x^9 / x^10, Horner)."""
    x2 = (x * x + (1 << 29)) >> 30
    s = _S7 - ((x2 * _S9 + (1 << 29)) >> 30)
    s = _S5 - ((x2 * s + (1 << 29)) >> 30)
    s = _S3 - ((x2 * s + (1 << 29)) >> 30)
    s = _ONE_Q30 - ((x2 * s + (1 << 29)) >> 30)
    s = (x * s + (1 << 29)) >> 30
    c = _C8 - ((x2 * _C10 + (1 << 29)) >> 30)
    c = _C6 - ((x2 * c + (1 << 29)) >> 30)
    c = _C4 - ((x2 * c + (1 << 29)) >> 30)
    c = _C2 - ((x2 * c + (1 << 29)) >> 30)
    c = _ONE_Q30 - ((x2 * c + (1 << 29)) >> 30)
    return s, c


def sincos(a_q16: int) -> tuple[int, int]:
    """(sin a, cos a) in Q30 for an angle in Q16 rad; error <= SINCOS_ERR + |a| SINCOS_ERR_PER_RAD."""
    bam = ((a_q16 * _BAM_PER_Q16 + (1 << 15)) >> 16) & 0xFFFFFFFF  # 2**32 per turn
    quad = bam >> 30
    f = bam & 0x3FFFFFFF  # Q30 fraction of a quarter turn
    if f >= (1 << 29):  # second octant of the quadrant: sin(pi/2 - x) = cos x
        x = ((((1 << 30) - f) * _HALF_PI_Q30) + (1 << 29)) >> 30
        c, s = _sc_poly(x)
    else:
        x = (f * _HALF_PI_Q30 + (1 << 29)) >> 30
        s, c = _sc_poly(x)
    if quad == 0:
        return s, c
    if quad == 1:
        return c, -s
    if quad == 2:
        return -s, -c
    return -c, s


def _atan_table() -> tuple[int, ...]:
    return tuple(int(round(math.atan(k / 16.0) * (1 << 29))) for k in range(17))


_ATAN_TAB = _atan_table()  # atan(k/16) in Q29 (ROM table)
_PI_Q29 = int(round(math.pi * (1 << 29)))
_HALF_PI_Q29 = int(round(math.pi / 2.0 * (1 << 29)))
_THIRD_Q30 = int(round((1 << 30) / 3.0))
_FIFTH_Q30 = int(round((1 << 30) / 5.0))


def atan2_q29(y: int, x: int) -> int:
    """atan2(y, x) in Q29 rad for integers in any common format (error <= ATAN2_ERR)."""
    if x == 0 and y == 0:
        return 0
    ax = x if x >= 0 else -x
    ay = y if y >= 0 else -y
    swap = ay > ax
    if swap:
        ax, ay = ay, ax
    r, s = recip(ax)
    t = rshift(ay * r, s - 30)  # ay/ax in Q30, [0, 1]
    k = (t + (1 << 25)) >> 26  # nearest k/16
    ck = k << 26  # k/16 in Q30
    den = _ONE_Q30 + ((t * ck + (1 << 29)) >> 30)  # 1 + t c_k in [1, 2], Q30
    rd, sd = recip(den)
    d = rshift((t - ck) * rd, sd - 30)  # Q30, |d| <= 1/32
    d2 = (d * d + (1 << 29)) >> 30
    p = _THIRD_Q30 - ((d2 * _FIFTH_Q30 + (1 << 29)) >> 30)
    p = _ONE_Q30 - ((d2 * p + (1 << 29)) >> 30)
    a = _ATAN_TAB[k] + ((d * p + (1 << 30)) >> 31)  # Q30 * Q30 -> Q29
    if swap:
        a = _HALF_PI_Q29 - a
    if x < 0:
        a = _PI_Q29 - a
    if y < 0:
        a = -a
    return a


def asin_q29(s_q30: int) -> int:
    """asin of a Q30 value in [-1, 1] (clamped), Q29 rad: atan2(s, sqrt(1 - s^2))."""
    s = clamp(s_q30, -_ONE_Q30, _ONE_Q30)
    c2 = (_ONE_Q30 << 30) - s * s  # 1 - s^2 in Q60 (int64)
    c = sqrt_q(c2, 60, 30) if c2 > 0 else 0
    return atan2_q29(s, c)


def build_constants() -> dict[str, int]:
    """The named trig constants (for the docs and tests)."""
    return {"TWO_PI_Q16": _TWO_PI_Q16, "PI_Q16": _PI_Q16, "BAM_PER_Q16": _BAM_PER_Q16}
