"""Integer evaluation of minimum-jerk (quintic) segments for the fixed-point controller.

Design
------
Planning stays in floats (:func:`firmware_py.lib.trajectory.quintic_coeffs` runs once per segment,
not per step). At planning time a segment of duration ``T`` is converted to the
*normalised-time* form ``p(tau) = c0 + sum_k a_k tau^k`` with ``tau = t/T in [0, 1]`` and
``a_k = c_k T^k`` [m]:

- ``c0`` (the start position) in Q16 m;
- ``a_1..a_5`` and the derivative coefficients ``k a_k``, ``k (k-1) a_k`` in a per-axis block
  format ``Q_a`` chosen so the largest fits 30 bits (e.g. Q24 for a 4 m segment) — the
  polynomial part has its own precision, the absolute start position its range;
- ``tau`` in Q30 from the microsecond clock: ``tau = (t_us - t0_us) * K >> s_K`` with
  ``K 2**-s_K = 2**30 / (T 1e6)`` (a reciprocal constant of the segment);
- ``1/T`` and ``1/T^2`` as mantissa/shift pairs (constants of the segment).

Evaluation (the hot path, :meth:`FixedQuintic.eval_q`) is Horner's rule on ints: each step
``acc = a_k + (tau * acc >> 30)``, one rounding (<= 1/2 LSB) per step; since ``|tau| <= 1``
the errors do not grow. Worst case per output (derived in docs/fixed-point.md): position
<= 6 LSB(Q_a) + 1/2 LSB(Q16), velocity <= (5.5 LSB(Q_a) + ...) / T, acceleration
<= (4.5 LSB(Q_a)) / T^2, plus 1/2 LSB(Q16) of the final rounding, plus the time rounding
(1 us) times the derivative.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from firmware_py.lib.control.fixed import Q_KIN, rshift, sat32, to_q_checked
from firmware_py.lib.trajectory import MinJerkTrajectory, quintic_coeffs

Q_TAU = 30


def _block(values: Sequence[float]) -> tuple[tuple[int, ...], int]:
    m = max(abs(v) for v in values)
    q = 30
    while q > 0 and m * 2.0 ** q >= 2 ** 30:
        q -= 1
    return tuple(int(round(v * 2.0 ** q)) for v in values), q


def _mant(x: float) -> tuple[int, int]:
    """x > 0 -> (m, s) with x ~= m 2**-s, m in [2**29, 2**30)."""
    s = 0
    while x * 2.0 ** s < 2 ** 29:
        s += 1
    while x * 2.0 ** s >= 2 ** 30:
        s -= 1
    return int(round(x * 2.0 ** s)), s


@dataclass(frozen=True, slots=True)
class FixedQuintic:
    """One axis of one segment in integer form (see the module docstring)."""

    c0: int  # Q16
    a: tuple[int, ...]  # a1..a5 in Q_a
    da: tuple[int, ...]  # k a_k, k = 1..5
    dda: tuple[int, ...]  # k (k-1) a_k, k = 2..5
    q_a: int
    inv_t: tuple[int, int]  # mantissa, shift
    inv_t2: tuple[int, int]

    @classmethod
    def from_coeffs(cls, coeffs: Sequence[float], duration_s: float) -> FixedQuintic:
        """Planning-time conversion of float coefficients ``(c0..c5)`` on ``[0, T]``."""
        if not duration_s > 0.0:
            raise ValueError(f"FixedQuintic: duration_s must be > 0, got {duration_s!r}")
        T = float(duration_s)
        c = [float(v) for v in coeffs]
        a = [c[k] * T ** k for k in range(1, 6)]
        da = [k * a[k - 1] for k in range(1, 6)]
        dda = [k * (k - 1) * a[k - 1] for k in range(2, 6)]
        ints, q = _block(a + da + dda + [1e-9])
        return cls(c0=to_q_checked("quintic c0", c[0], Q_KIN), a=ints[0:5], da=ints[5:10],
                   dda=ints[10:14], q_a=q, inv_t=_mant(1.0 / T), inv_t2=_mant(1.0 / (T * T)))

    def eval_q(self, tau: int) -> tuple[int, int, int]:
        """(p, v, a) in Q16 (m, m/s, m/s^2) at normalised time ``tau`` (Q30, clamped to [0, 1])."""
        one = 1 << Q_TAU
        if tau < 0:
            tau = 0
        elif tau > one:
            tau = one
        a1, a2, a3, a4, a5 = self.a
        h = Q_TAU - 1
        p = a4 + ((tau * a5 + (1 << h)) >> Q_TAU)
        p = a3 + ((tau * p + (1 << h)) >> Q_TAU)
        p = a2 + ((tau * p + (1 << h)) >> Q_TAU)
        p = a1 + ((tau * p + (1 << h)) >> Q_TAU)
        p = (tau * p + (1 << h)) >> Q_TAU
        d1, d2, d3, d4, d5 = self.da
        v = d4 + ((tau * d5 + (1 << h)) >> Q_TAU)
        v = d3 + ((tau * v + (1 << h)) >> Q_TAU)
        v = d2 + ((tau * v + (1 << h)) >> Q_TAU)
        v = d1 + ((tau * v + (1 << h)) >> Q_TAU)
        e2, e3, e4, e5 = self.dda
        ac = e4 + ((tau * e5 + (1 << h)) >> Q_TAU)
        ac = e3 + ((tau * ac + (1 << h)) >> Q_TAU)
        ac = e2 + ((tau * ac + (1 << h)) >> Q_TAU)
        sh = self.q_a - Q_KIN
        mt, st = self.inv_t
        mt2, st2 = self.inv_t2
        return (sat32(self.c0 + rshift(p, sh)), sat32(rshift(v * mt, st + sh)),
                sat32(rshift(ac * mt2, st2 + sh)))


@dataclass(frozen=True, slots=True)
class FixedSegment:
    """x, y, z (and yaw) quintics of one segment plus its time constants."""

    t0_us: int
    dur_us: int
    tau_k: tuple[int, int]  # tau (Q30) = dt_us * m >> s
    axes: tuple[FixedQuintic, FixedQuintic, FixedQuintic, FixedQuintic]

    def tau_q(self, t_us: int) -> int:
        d = t_us - self.t0_us
        m, s = self.tau_k
        return rshift(d * m, s)


class FixedTrajectory:
    """Integer sampler of a :class:`MinJerkTrajectory` (same frame, same hold behaviour).

    Built at planning time from the float trajectory's boundary states (public API: ``sample``
    at the segment times), so each segment's quintic is reproduced exactly before conversion.
    """

    def __init__(self, traj: MinJerkTrajectory) -> None:
        times = traj.segment_times_s
        segs = []
        for i, T in enumerate(traj.segment_durations_s):
            s0 = traj.sample(times[i])
            s1 = traj.sample(times[i + 1]) if i + 1 < len(times) - 1 else traj.end_sample
            axes = []
            for k in range(3):
                c = quintic_coeffs(s0.pos_m[k], s0.vel_m_s[k], s0.acc_m_s2[k], s1.pos_m[k],
                                   s1.vel_m_s[k], s1.acc_m_s2[k], T)
                axes.append(FixedQuintic.from_coeffs(c, T))
            cy = quintic_coeffs(s0.yaw_rad, s0.yaw_rate_rad_s, 0.0, s1.yaw_rad, s1.yaw_rate_rad_s, 0.0, T)
            axes.append(FixedQuintic.from_coeffs(cy, T))
            segs.append(FixedSegment(t0_us=int(round(times[i] * 1e6)), dur_us=int(round(T * 1e6)),
                                     tau_k=_mant((1 << 30) / (T * 1e6)), axes=tuple(axes)))
        self.segments = tuple(segs)
        self._cursor = 0

    def sample_q(self, t_us: int) -> tuple[tuple[int, int, int], tuple[int, int, int],
                                           tuple[int, int, int], int, int]:
        """(pos, vel, acc) Q16 vectors, yaw and yaw rate Q16, at ``t_us`` (integer us clock)."""
        segs = self.segments
        i = self._cursor
        while i + 1 < len(segs) and t_us >= segs[i + 1].t0_us:
            i += 1
        while i > 0 and t_us < segs[i].t0_us:
            i -= 1
        self._cursor = i
        sg = segs[i]
        tau = sg.tau_q(t_us)
        x, y, z, w = (ax.eval_q(tau) for ax in sg.axes)  # tau clamped: boundary state held
        return (x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]), w[0], w[1]

    def sample(self, t_s: float):
        """Float boundary: ``(pos_m, vel_m_s, acc_m_s2, yaw_rad, yaw_rate_rad_s)`` at ``t_s``."""
        p, v, a, yw, yr = self.sample_q(int(round(t_s * 1e6)))
        f = 1.0 / (1 << Q_KIN)
        return (tuple(c * f for c in p), tuple(c * f for c in v), tuple(c * f for c in a),
                yw * f, yr * f)

