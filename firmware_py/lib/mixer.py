"""Motor mixer: collective thrust and body torques <-> squared rotor speeds (thesis eq. 3.44/3.45).

Model
-----
Rotor ``i`` at speed ``w_i`` [rad/s] makes thrust ``F_i = b w_i^2`` [N] along body -z and a drag
(reaction) torque ``d w_i^2`` [N m] about body z (eq. 3.16).  In FRD body axes (x forward, y
right, z down) a rotor at ``(x_i, y_i)`` gives roll moment ``-y_i F_i`` and pitch moment
``+x_i F_i``.  The forward map (eq. 3.44) is linear in ``w^2``::

    U1 = b   * sum(w_i^2)                      thrust [N]
    U2 = b l * sum(roll_i  * w_i^2)            roll torque about body x [N m]
    U3 = b l * sum(pitch_i * w_i^2)            pitch torque about body y [N m]
    U4 = d   * sum(yaw_i   * w_i^2)            yaw torque about body z (down) [N m]

A geometry is declared as one ``(roll_factor, pitch_factor, yaw_factor)`` triple per rotor,
multipliers of ``(b l, b l, d)``; the rotor sits at ``x_i = pitch_factor * l``,
``y_i = -roll_factor * l``.  ``yaw_factor = -1`` means the rotor spins about body +z (clockwise
seen from above), so its reaction torque is about -z; ``+1`` means counter-clockwise.

Named geometries (all keep the thesis's numbering and spin pattern: 1 and 3 clockwise seen
from above, 2 and 4 counter-clockwise)
-------------------------------------------------------------------------------------------
``"thesis"`` -- exactly eq. 3.44: 1 front-left (+1, +1, -1), 2 front-right (-1, +1, +1),
    3 back-right (-1, -1, -1), 4 back-left (+1, -1, +1).  This is an X layout written with the
    moment arm ``l`` per axis (rotor at ``(+-l, +-l)``, i.e. ``l*sqrt(2)`` from the centre).
    The thesis calls it "plus"; with its own sign pattern every rotor acts on both tilt axes,
    so it is an X.  The inverse is eq. 3.45 (eq. 4.94 prints a stray x0.5 in one entry; not
    used here).
``"plus"`` -- true plus, arm ``l``: 1 front (0, +1, -1), 2 right (-1, 0, +1), 3 back (0, -1, -1),
    4 left (+1, 0, +1); each rotor acts on one tilt axis only.
``"x"`` -- true X, arm ``l`` at 45 deg (moment arm ``l/sqrt(2)``): 1 front-left, 2 front-right,
    3 back-right, 4 back-left, factors ``+-1/sqrt(2)`` in the thesis sign pattern.
A custom geometry may be given as a 4-tuple of triples.

Gyroscopic sum: ``Omega = sum_i s_i w_i`` with ``s_i = -sign(yaw_factor_i)`` (+1 for rotors
spinning about body +z), i.e. ``Omega = w1 - w2 + w3 - w4`` for every named geometry (eq. 3.22);
it enters ``phi'' = ... - (Ir/Ix) theta' Omega``, ``theta'' = ... + (Ir/Iy) phi' Omega``.

Saturation (priority: roll/pitch > thrust > yaw)
------------------------------------------------
1. ``w^2 = M^-1 U``; if every rotor is inside ``[w_min^2, w_max^2]`` the demand is met.
2. Otherwise the yaw torque is dropped first: with yaw removed, if roll/pitch and thrust fit,
   ``|U4|`` is reduced only as far as needed (possibly to zero), sign kept.
3. If roll/pitch at the demanded thrust do not fit even without yaw, the roll/pitch torques are
   kept and the collective thrust ``U1`` is moved by the least amount that fits (thrust boost
   at the lower limit, thrust cut at the upper limit, as ArduPilot does).  Roll/pitch win over
   thrust because attitude authority is what keeps a multirotor controllable: a thrust
   shortfall is a bounded altitude error the altitude loop recovers, whereas lost attitude
   control diverges (and the thrust direction itself depends on attitude).
4. If roll/pitch cannot fit at any thrust (their spread exceeds the speed range), they are
   scaled down together (direction kept) to the largest fraction that fits, and the thrust is
   then moved as little as possible.
After 3-4, as much of the yaw demand as fits at the new operating point is given back.

Flags (the controllers freeze adaptation/integration on them): ``sat_thrust_upper`` thrust was
cut below the demand; ``sat_thrust_lower`` thrust was raised above the demand; ``sat_roll_pitch``
roll/pitch were scaled; ``sat_yaw`` yaw was reduced; ``saturated`` any of them.  Speeds are
``sqrt`` of the clipped ``w^2``, so no rotor is ever outside ``[w_min, w_max]``; ``u_achieved``
is the forward map of what is actually commanded.

Everything on the flight path (construction included: a changed parameter rebuilds the mixer in
flight) uses plain floats. The tests compare it with an independent vectorised numpy model (bisection),
``tests/support/oracles.py`` ``mix_reference``, kept out of ``firmware_py/`` (no numpy here).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = [
    "GEOMETRIES",
    "Mixer",
    "MixerConfig",
    "MixerOutput",
    "geometry_factors",
    "rotor_gyro_sum_rad_s",
    "saturation_bits",
]

from firmware_py.lib.airframe import GEOMETRIES, THESIS_AIRFRAME, Geometry


def geometry_factors(geometry: str | Sequence[Sequence[float]]) -> Geometry:
    """Resolve a geometry name or a custom 4 x (roll, pitch, yaw) table; ValueError if malformed."""
    if isinstance(geometry, str):
        try:
            return GEOMETRIES[geometry]
        except KeyError:
            raise ValueError(
                f"mixer geometry: unknown name {geometry!r}, expected one of {sorted(GEOMETRIES)}"
            ) from None
    rows = tuple(tuple(float(v) for v in row) for row in geometry)
    if len(rows) != 4 or any(len(r) != 3 for r in rows):
        raise ValueError("mixer geometry: custom geometry must be 4 rotors x (roll, pitch, yaw) factors")
    if not all(math.isfinite(v) for r in rows for v in r):
        raise ValueError(f"mixer geometry: non-finite factor in {rows!r}")
    return rows  # type: ignore[return-value]


def rotor_gyro_sum_rad_s(
    omegas_rad_s: Sequence[float], geometry: str | Sequence[Sequence[float]] = "thesis"
) -> float:
    """Gyroscopic rotor sum ``Omega`` [rad/s]: net rotor spin about body +z (down).

    ``Omega = sum(-sign(yaw_factor_i) * w_i)``; ``w1 - w2 + w3 - w4`` for the named geometries.
    """
    g = geometry_factors(geometry)
    if len(omegas_rad_s) != 4:
        raise ValueError(f"rotor_gyro_sum_rad_s: expected 4 rotor speeds, got {len(omegas_rad_s)}")
    total = 0.0
    for (_, _, yf), w in zip(g, omegas_rad_s, strict=True):
        if yf < 0.0:
            total += w
        elif yf > 0.0:
            total -= w
    return total


@dataclass(frozen=True)
class MixerConfig:
    """Mixer parameters (defaults: thesis Table 5.1; speed limits are ours, the thesis has none).

    b_n_s2: lift coefficient b [N s^2]; d_n_m_s2: drag coefficient d [N m s^2]; arm_m: arm l [m];
    geometry: a name in GEOMETRIES or a 4 x (roll, pitch, yaw) factor table;
    omega_min_rad_s / omega_max_rad_s: rotor speed limits [rad/s].
    """

    b_n_s2: float = THESIS_AIRFRAME.b_n_s2
    d_n_m_s2: float = THESIS_AIRFRAME.d_n_m_s2
    arm_m: float = THESIS_AIRFRAME.arm_m
    geometry: str | tuple[tuple[float, float, float], ...] = THESIS_AIRFRAME.geometry
    omega_min_rad_s: float = THESIS_AIRFRAME.omega_min_rad_s
    omega_max_rad_s: float = THESIS_AIRFRAME.omega_max_rad_s

    def __post_init__(self) -> None:
        for name in ("b_n_s2", "d_n_m_s2", "arm_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"MixerConfig: {name} must be finite and > 0, got {v!r}")
        lo, hi = self.omega_min_rad_s, self.omega_max_rad_s
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
            raise ValueError(f"MixerConfig: need 0 <= omega_min_rad_s < omega_max_rad_s, got {lo!r}, {hi!r}")
        geometry_factors(self.geometry)


@dataclass(frozen=True, slots=True)
class MixerOutput:
    """Result of :meth:`Mixer.mix`.

    omega_rad_s: rotor speeds [rad/s]; omega_sq: squared speeds [rad^2/s^2], clipped to limits;
    u_achieved: (U1 [N], U2 [N m], U3 [N m], U4 [N m]) produced by omega_sq (forward eq. 3.44);
    sat_thrust_upper: thrust cut below demand; sat_thrust_lower: thrust raised above demand;
    sat_roll_pitch: roll/pitch scaled down; sat_yaw: yaw reduced; saturated: any flag.
    """

    omega_rad_s: tuple[float, float, float, float]
    omega_sq: tuple[float, float, float, float]
    u_achieved: tuple[float, float, float, float]
    sat_thrust_upper: bool
    sat_thrust_lower: bool
    sat_roll_pitch: bool
    sat_yaw: bool
    saturated: bool


def saturation_bits(mo: MixerOutput) -> int:
    """The flags of ``mo`` as bits: 1 thrust upper, 2 thrust lower, 4 roll/pitch, 8 yaw."""
    return (1 * mo.sat_thrust_upper) | (2 * mo.sat_thrust_lower) | (4 * mo.sat_roll_pitch) | (8 * mo.sat_yaw)


def invert_4x4(m: Sequence[Sequence[float]]) -> list[list[float]] | None:
    """Inverse of a 4x4 matrix by Gauss-Jordan elimination with partial pivoting on each column,
    scaled by its rows' magnitudes (the mixing matrix mixes N/rad^2 and N m/rad^2 rows); None when
    a pivot is below 1e-12 of its row scale (singular or ill-conditioned geometry)."""
    n = 4
    scale = [max(abs(v) for v in row) or 1.0 for row in m]
    a = [[m[i][j] / scale[i] for j in range(n)] + [1.0 / scale[i] if j == i else 0.0 for j in range(n)]
         for i in range(n)]
    for col in range(n):
        piv = max(range(col, n), key=lambda r: abs(a[r][col]))
        if abs(a[piv][col]) < 1e-12:
            return None
        a[col], a[piv] = a[piv], a[col]
        pv = a[col][col]
        a[col] = [v / pv for v in a[col]]
        for r in range(n):
            if r != col and a[r][col] != 0.0:
                f = a[r][col]
                a[r] = [vr - f * vc for vr, vc in zip(a[r], a[col])]
    return [row[n:] for row in a]


class Mixer:
    """Mixer for one :class:`MixerConfig`; the inverse is computed once at construction."""

    __slots__ = ("config", "factors", "matrix", "inverse", "_fwd", "_cT", "_cR", "_cP", "_cY",
                 "_lo", "_hi", "_gyro_signs")

    def __init__(self, config: MixerConfig | None = None) -> None:
        cfg = config if config is not None else MixerConfig()
        self.config = cfg
        g = geometry_factors(cfg.geometry)
        self.factors = g
        bl = cfg.b_n_s2 * cfg.arm_m
        m = [
            [cfg.b_n_s2] * 4,
            [bl * r[0] for r in g],
            [bl * r[1] for r in g],
            [cfg.d_n_m_s2 * r[2] for r in g],
        ]
        inv = invert_4x4(m)  # plain floats: a changed MOT_* parameter rebuilds the mixer in flight
        if inv is None:
            raise ValueError(f"Mixer: geometry {cfg.geometry!r} gives a singular mixing matrix")
        #: forward matrix rows (U1..U4) and inverse, as tuples of tuples of floats
        self.matrix = tuple(tuple(float(v) for v in row) for row in m)
        self.inverse = tuple(tuple(float(v) for v in row) for row in inv)
        self._fwd = self.matrix
        self._cT = tuple(row[0] for row in self.inverse)
        self._cR = tuple(row[1] for row in self.inverse)
        self._cP = tuple(row[2] for row in self.inverse)
        self._cY = tuple(row[3] for row in self.inverse)
        if min(self._cT) <= 0.0:
            raise ValueError(f"Mixer: geometry {cfg.geometry!r}: collective thrust must raise every rotor")
        self._lo = cfg.omega_min_rad_s ** 2
        self._hi = cfg.omega_max_rad_s ** 2
        self._gyro_signs = tuple(-1.0 if r[2] > 0 else (1.0 if r[2] < 0 else 0.0) for r in g)

    # ---------------------------------------------------------------- forward / gyro
    def unmix(self, omega_sq: Sequence[float]) -> tuple[float, float, float, float]:
        """Forward eq. 3.44: squared speeds [rad^2/s^2] -> (U1 [N], U2, U3, U4 [N m])."""
        w1, w2, w3, w4 = omega_sq
        r0, r1, r2, r3 = self._fwd
        return (
            r0[0] * w1 + r0[1] * w2 + r0[2] * w3 + r0[3] * w4,
            r1[0] * w1 + r1[1] * w2 + r1[2] * w3 + r1[3] * w4,
            r2[0] * w1 + r2[1] * w2 + r2[2] * w3 + r2[3] * w4,
            r3[0] * w1 + r3[1] * w2 + r3[2] * w3 + r3[3] * w4,
        )

    def gyro_sum_rad_s(self, omegas_rad_s: Sequence[float]) -> float:
        """Gyroscopic sum Omega [rad/s] for this geometry (see :func:`rotor_gyro_sum_rad_s`)."""
        s0, s1, s2, s3 = self._gyro_signs
        w1, w2, w3, w4 = omegas_rad_s
        return s0 * w1 + s1 * w2 + s2 * w3 + s3 * w4

    # ---------------------------------------------------------------- mix
    def mix_speeds(self, u1_n: float, u2_nm: float, u3_nm: float,
                   u4_nm: float) -> tuple[tuple[float, float, float, float], int]:
        """:meth:`mix` for the control loop: (rotor speeds [rad/s], saturation bits: 1 thrust
        upper, 2 thrust lower, 4 roll/pitch, 8 yaw). The same arithmetic, so the same speeds;
        an unsaturated demand (the usual case) builds no :class:`MixerOutput`."""
        cT0, cT1, cT2, cT3 = self._cT
        cR0, cR1, cR2, cR3 = self._cR
        cP0, cP1, cP2, cP3 = self._cP
        cY0, cY1, cY2, cY3 = self._cY
        lo, hi = self._lo, self._hi
        w0 = cT0 * u1_n + (cR0 * u2_nm + cP0 * u3_nm) + cY0 * u4_nm
        w1 = cT1 * u1_n + (cR1 * u2_nm + cP1 * u3_nm) + cY1 * u4_nm
        w2 = cT2 * u1_n + (cR2 * u2_nm + cP2 * u3_nm) + cY2 * u4_nm
        w3 = cT3 * u1_n + (cR3 * u2_nm + cP3 * u3_nm) + cY3 * u4_nm
        if lo <= w0 <= hi and lo <= w1 <= hi and lo <= w2 <= hi and lo <= w3 <= hi:
            sqrt = math.sqrt
            return (sqrt(w0), sqrt(w1), sqrt(w2), sqrt(w3)), 0
        mo = self.mix(u1_n, u2_nm, u3_nm, u4_nm)
        return mo.omega_rad_s, saturation_bits(mo)

    def mix(self, u1_n: float, u2_nm: float, u3_nm: float, u4_nm: float) -> MixerOutput:
        """Demanded thrust [N] and roll/pitch/yaw torques [N m] -> rotor speeds, with saturation.

        See the module docstring for the priority (roll/pitch > thrust > yaw) and the flags.
        """
        cT, cR, cP, cY = self._cT, self._cR, self._cP, self._cY
        lo, hi = self._lo, self._hi
        t = (cR[0] * u2_nm + cP[0] * u3_nm, cR[1] * u2_nm + cP[1] * u3_nm,
             cR[2] * u2_nm + cP[2] * u3_nm, cR[3] * u2_nm + cP[3] * u3_nm)
        y = (cY[0] * u4_nm, cY[1] * u4_nm, cY[2] * u4_nm, cY[3] * u4_nm)
        w0 = cT[0] * u1_n + t[0] + y[0]
        w1 = cT[1] * u1_n + t[1] + y[1]
        w2 = cT[2] * u1_n + t[2] + y[2]
        w3 = cT[3] * u1_n + t[3] + y[3]
        if lo <= w0 <= hi and lo <= w1 <= hi and lo <= w2 <= hi and lo <= w3 <= hi:
            return MixerOutput(
                omega_rad_s=(math.sqrt(w0), math.sqrt(w1), math.sqrt(w2), math.sqrt(w3)),
                omega_sq=(w0, w1, w2, w3),
                u_achieved=(u1_n, u2_nm, u3_nm, u4_nm),
                sat_thrust_upper=False,
                sat_thrust_lower=False,
                sat_roll_pitch=False,
                sat_yaw=False,
                saturated=False,
            )

        r = self._roll_pitch_fraction(t)
        u1 = self._thrust_kept(u1_n, t, r)
        base = [cT[i] * u1 + r * t[i] for i in range(4)]
        k = self._yaw_fraction(base, y)
        w = [base[i] + k * y[i] for i in range(4)]
        return self._output(
            w,
            u1 < u1_n,
            u1 > u1_n,
            r < 1.0 and (u2_nm != 0.0 or u3_nm != 0.0),
            k < 1.0 and u4_nm != 0.0,
        )

    def _roll_pitch_fraction(self, t: tuple[float, float, float, float]) -> float:
        """Largest roll/pitch fraction r in [0, 1] for which some thrust fits every rotor:
        for all i, j: lo/c_i - r g_i <= hi/c_j - r g_j, with g_i = t_i / c_i."""
        cT, lo, hi = self._cT, self._lo, self._hi
        g = [t[i] / cT[i] for i in range(4)]
        r = 1.0
        for i in range(4):
            li = lo / cT[i]
            for j in range(4):
                dg = g[j] - g[i]
                if dg > 0.0:
                    lim = (hi / cT[j] - li) / dg
                    if lim < r:
                        r = lim
        return 0.0 if r < 0.0 else r

    def _thrust_kept(self, u1_n: float, t: tuple[float, float, float, float], r: float) -> float:
        """The thrust [N] nearest the demand ``u1_n`` inside the interval that fits at fraction r."""
        cT, lo, hi = self._cT, self._lo, self._hi
        u_lo = max((lo - r * t[i]) / cT[i] for i in range(4))
        u_hi = min((hi - r * t[i]) / cT[i] for i in range(4))
        if u_lo > u_hi:  # only from rounding at the optimum (or a degenerate custom geometry)
            u_lo = u_hi = 0.5 * (u_lo + u_hi)
        return u_lo if u1_n < u_lo else (u_hi if u1_n > u_hi else u1_n)

    def _yaw_fraction(self, base: list[float], y: tuple[float, float, float, float]) -> float:
        """Largest yaw fraction k in [0, 1] that still fits on top of ``base`` (squared speeds)."""
        lo, hi = self._lo, self._hi
        k = 1.0
        for i in range(4):
            yi = y[i]
            if yi > 0.0:
                lim = (hi - base[i]) / yi
            elif yi < 0.0:
                lim = (lo - base[i]) / yi
            else:
                continue
            if lim < k:
                k = lim
        return 0.0 if k < 0.0 else k

    def _output(self, w, s_up: bool, s_lo: bool, s_rp: bool, s_yaw: bool) -> MixerOutput:
        lo, hi = self._lo, self._hi
        wc = tuple(lo if v < lo else (hi if v > hi else v) for v in w)
        u = self.unmix(wc)
        return MixerOutput(
            omega_rad_s=(math.sqrt(wc[0]), math.sqrt(wc[1]), math.sqrt(wc[2]), math.sqrt(wc[3])),
            omega_sq=wc,  # type: ignore[arg-type]
            u_achieved=u,
            sat_thrust_upper=s_up,
            sat_thrust_lower=s_lo,
            sat_roll_pitch=s_rp,
            sat_yaw=s_yaw,
            saturated=s_up or s_lo or s_rp or s_yaw,
        )
