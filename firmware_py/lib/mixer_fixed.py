"""Integer motor mixer: same map, saturation priority and flags as :mod:`firmware_py.lib.mixer`.

Design
------
Inputs: thrust ``U1`` in Q16 N, torques ``U2..U4`` in Q24 N m (the controller's output formats);
squared rotor speeds in ``Q_W2 = 6`` (range +-3.3e7 rad^2/s^2, i.e. speeds up to 5700 rad/s,
above the MOT_OMEGA_MAX limit); rotor speeds in Q16 rad/s.

The mixing matrix and its inverse are computed by the float :class:`~firmware_py.lib.mixer.Mixer`
at construction and converted to integers with a per-row/column *block exponent* chosen at
configuration time so that each coefficient has 30 significant bits (``|c| 2**f in [2**29,
2**30)``); every product is int32 x int32 -> int64, a sum of four such products is an int64
multiply-accumulate, then one rounding shift.

Saturation (priority roll/pitch > thrust > yaw, read the float module's docstring): the float
mixer finds the largest roll/pitch fraction ``r`` and yaw fraction ``k`` in closed form, which
needs divisions by data-dependent differences. Here both are found by 16-step successive
approximation (bisection on the Q16 fraction: try setting each bit from the top, keep it if the
result still fits), which needs only multiplies and compares; the result is the largest Q16
fraction that fits, i.e. within ``2**-16`` below the exact one. Division by the collective
coefficients ``cT_i`` is a multiply by their reciprocals (constants). Speeds are
``fixed.sqrt_q`` of the clipped squares.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_py.lib.control import fixed as fx
from firmware_py.lib.control.fixed import Q_EST, Q_FORCE, rshift, sat32
from firmware_py.lib.mixer import Mixer, MixerConfig, MixerOutput

Q_W2 = 6  # squared rotor speed [rad^2/s^2]
Q_OMEGA = 16  # rotor speed [rad/s]
Q_FRAC = 16  # r, k fractions
_Q_U = (Q_FORCE, Q_EST, Q_EST, Q_EST)  # formats of U1..U4


def _block(values) -> tuple[tuple[int, ...], int]:
    """Integers with a common exponent f: round(v 2**f), max |.| in [2**29, 2**30)."""
    m = max(abs(v) for v in values)
    if m == 0.0:
        return tuple(0 for _ in values), 0
    f = 0
    while m * 2.0 ** f >= 2 ** 30:
        f -= 1
    while m * 2.0 ** (f + 1) < 2 ** 30:
        f += 1
    return tuple(int(round(v * 2.0 ** f)) for v in values), f


@dataclass(frozen=True, slots=True)
class MixerOutputQ:
    """Integer mixer result: omega Q16 rad/s, omega_sq Q6, u_achieved (U1 Q16 N, U2..U4 Q24 N m)."""

    omega: tuple[int, int, int, int]
    omega_sq: tuple[int, int, int, int]
    u_achieved: tuple[int, int, int, int]
    sat_thrust_upper: bool
    sat_thrust_lower: bool
    sat_roll_pitch: bool
    sat_yaw: bool
    saturated: bool


class FixedMixer:
    """Integer mixer for one :class:`MixerConfig` (constants derived from the float Mixer)."""

    def __init__(self, config: MixerConfig | None = None) -> None:
        ref = Mixer(config)
        self.config = ref.config
        inv = ref.inverse  # rows: rotors, columns: U1..U4
        cols = []
        for j in range(4):
            ints, f = _block([inv[i][j] for i in range(4)])
            # w2 (Q6) = c (Qf) * U (Qq) >> (f + q - 6)
            cols.append((ints, f + _Q_U[j] - Q_W2))
        (self._cT, self._sT), (self._cR, self._sR), (self._cP, self._sP), (self._cY, self._sY) = cols
        if self._sR != self._sP:  # common shift for the roll/pitch sum
            raise ValueError("FixedMixer: roll and pitch columns need a common exponent")
        # 1/cT_i: U1 (Q16) = (w2 (Q6) * rT_i) >> sh
        rts, fr = _block([1.0 / inv[i][0] for i in range(4)])
        self._rT, self._sRT = rts, fr + Q_W2 - Q_FORCE
        fwd = []
        for j in range(4):
            ints, f = _block(ref.matrix[j])
            fwd.append((ints, f + Q_W2 - _Q_U[j]))
        self._fwd = tuple(fwd)
        self._lo = fx.to_q_checked("omega_min_rad_s^2", self.config.omega_min_rad_s ** 2, Q_W2)
        self._hi = fx.to_q_checked("omega_max_rad_s^2", self.config.omega_max_rad_s ** 2, Q_W2)

    # ------------------------------------------------------------ helpers (integer)
    def _thrust_interval(self, r: int, t: tuple[int, int, int, int]) -> tuple[int, int]:
        lo, hi, rT, s = self._lo, self._hi, self._rT, self._sRT
        u_lo = -(1 << 31)
        u_hi = (1 << 31) - 1
        for i in range(4):
            rt = rshift(r * t[i], Q_FRAC)
            a = rshift((lo - rt) * rT[i], s)
            b = rshift((hi - rt) * rT[i], s)
            if a > u_lo:
                u_lo = a
            if b < u_hi:
                u_hi = b
        return u_lo, u_hi

    def mix_q(self, u1: int, u2: int, u3: int, u4: int) -> MixerOutputQ:
        """U1 Q16 N, U2..U4 Q24 N m -> integer rotor commands with saturation flags."""
        cT, cR, cP, cY = self._cT, self._cR, self._cP, self._cY
        sT, sRP, sY = self._sT, self._sR, self._sY
        lo, hi = self._lo, self._hi
        t = tuple(sat32(rshift(cR[i] * u2 + cP[i] * u3, sRP)) for i in range(4))
        y = tuple(sat32(rshift(cY[i] * u4, sY)) for i in range(4))
        ct = tuple(sat32(rshift(cT[i] * u1, sT)) for i in range(4))
        w = tuple(ct[i] + t[i] + y[i] for i in range(4))
        if lo <= w[0] <= hi and lo <= w[1] <= hi and lo <= w[2] <= hi and lo <= w[3] <= hi:
            return self._output(w, False, False, False, False, exact=(u1, u2, u3, u4))
        one = 1 << Q_FRAC
        # largest roll/pitch fraction r (Q16) with a feasible thrust interval
        a, b = self._thrust_interval(one, t)
        if a <= b:
            r = one
        else:
            r = 0
            for bit in range(Q_FRAC - 1, -1, -1):
                c = r | (1 << bit)
                a, b = self._thrust_interval(c, t)
                if a <= b:
                    r = c
        u_lo, u_hi = self._thrust_interval(r, t)
        if u_lo > u_hi:  # r = 0 and still infeasible only for degenerate limits
            u_lo = u_hi = (u_lo + u_hi) >> 1
        u1k = u_lo if u1 < u_lo else (u_hi if u1 > u_hi else u1)
        base = tuple(sat32(rshift(cT[i] * u1k, sT)) + rshift(r * t[i], Q_FRAC) for i in range(4))

        def yaw_fits(k: int) -> bool:
            for i in range(4):
                v = base[i] + rshift(k * y[i], Q_FRAC)
                if v < lo or v > hi:
                    return False
            return True

        if yaw_fits(one):
            k = one
        else:
            k = 0
            for bit in range(Q_FRAC - 1, -1, -1):
                c = k | (1 << bit)
                if yaw_fits(c):
                    k = c
        w = tuple(base[i] + rshift(k * y[i], Q_FRAC) for i in range(4))
        return self._output(w, u1k < u1, u1k > u1, r < one and (u2 != 0 or u3 != 0),
                            k < one and u4 != 0)

    def _output(self, w, s_up: bool, s_lo: bool, s_rp: bool, s_yaw: bool,
                exact: tuple[int, int, int, int] | None = None) -> MixerOutputQ:
        lo, hi = self._lo, self._hi
        wc = tuple(lo if v < lo else (hi if v > hi else v) for v in w)
        om = tuple(fx.sqrt_q(v, Q_W2, Q_OMEGA) for v in wc)
        if exact is not None:
            u = exact
        else:
            u = tuple(sat32(rshift(c[0] * wc[0] + c[1] * wc[1] + c[2] * wc[2] + c[3] * wc[3], s))
                      for c, s in self._fwd)
        return MixerOutputQ(omega=om, omega_sq=wc, u_achieved=u, sat_thrust_upper=s_up,
                            sat_thrust_lower=s_lo, sat_roll_pitch=s_rp, sat_yaw=s_yaw,
                            saturated=s_up or s_lo or s_rp or s_yaw)

    # ------------------------------------------------------------ float boundary
    def mix(self, u1_n: float, u2_nm: float, u3_nm: float, u4_nm: float) -> MixerOutput:
        """Float in/out wrapper (same result type as :meth:`Mixer.mix`); integer inside."""
        o = self.mix_q(fx.to_q(u1_n, Q_FORCE), fx.to_q(u2_nm, Q_EST), fx.to_q(u3_nm, Q_EST),
                       fx.to_q(u4_nm, Q_EST))
        return MixerOutput(
            omega_rad_s=tuple(fx.from_q(v, Q_OMEGA) for v in o.omega),  # type: ignore[arg-type]
            omega_sq=tuple(fx.from_q(v, Q_W2) for v in o.omega_sq),  # type: ignore[arg-type]
            u_achieved=tuple(fx.from_q(v, q) for v, q in zip(o.u_achieved, _Q_U)),  # type: ignore[arg-type]
            sat_thrust_upper=o.sat_thrust_upper, sat_thrust_lower=o.sat_thrust_lower,
            sat_roll_pitch=o.sat_roll_pitch, sat_yaw=o.sat_yaw, saturated=o.saturated)
