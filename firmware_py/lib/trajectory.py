"""Minimum-jerk trajectory generator (thesis §4.1, eq. 4.5-4.8).

Design
------
Each axis of each segment is a quintic ``p(t) = c0 + c1 t + ... + c5 t^5`` on ``t in [0, T]``.
Minimising the integral of squared jerk gives ``p^(6) = 0`` (eq. 4.4), hence a quintic whose
six coefficients are fixed by position, velocity and acceleration at both ends (eq. 4.6).

* :func:`quintic_coeffs` is the closed-form solution of the thesis system ``A C = B``
  (eq. 4.7/4.8) for *general* boundary conditions, in plain Python floats (no numpy): it runs
  in the firmware mission executor.  It divides only by ``T`` once (``1/T``) and builds the
  higher inverse powers by multiplication.
* The tests' reference solves the same system with ``numpy.linalg.solve`` exactly as printed in
  eq. 4.7 (``tests/support/oracles.py`` ``quintic_coeffs_matrix``; no numpy in ``firmware_py/``).
* :func:`eval_quintic` evaluates position, velocity, acceleration and jerk by Horner's rule.
* :class:`MinJerkTrajectory` chains segments through waypoints (rest-to-rest by default, as
  in the thesis) and samples them fast: coefficients of all derivatives are precomputed per
  segment, and a cursor remembers the last segment so monotonic time costs O(1).

Frame
-----
The generator is frame-agnostic: it interpolates whatever three coordinates it is given.
The helpers :func:`thesis_trajectory` and :func:`square_trajectory` return ``z`` as
*altitude, positive up* (as the thesis plots it); a NED caller must negate ``z``
(position, velocity, acceleration and jerk) itself.

Time
----
Times are seconds on whatever clock the caller uses (``t0_s`` shifts the start).  Outside
``[t0_s, t0_s + duration_s]`` the trajectory holds its boundary state (see
:meth:`MinJerkTrajectory.sample`).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass, replace

__all__ = [
    "PEAK_ACC_FACTOR",
    "PEAK_VEL_FACTOR",
    "MinJerkTrajectory",
    "TrajectorySample",
    "eval_quintic",
    "min_duration_s",
    "quintic_coeffs",
    "square_trajectory",
    "thesis_trajectory",
]

#: Peak of ds/dtau for s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (at tau = 1/2): 15/8 = 1.875.
PEAK_VEL_FACTOR = 15.0 / 8.0
#: Peak of |d2s/dtau2| (at tau = 1/2 -+ sqrt(3)/6): 10/sqrt(3) = 5.7735...
PEAK_ACC_FACTOR = 10.0 / math.sqrt(3.0)

Coeffs = tuple[float, float, float, float, float, float]
Vec3 = tuple[float, float, float]


# --------------------------------------------------------------------------------------------
# Single quintic
# --------------------------------------------------------------------------------------------
def _check_duration(where: str, duration_s: float) -> float:
    t = float(duration_s)
    if not (math.isfinite(t) and t > 0.0):
        raise ValueError(f"{where}: duration_s must be finite and > 0, got {duration_s!r}")
    return t


def quintic_coeffs(
    p0: float, v0: float, a0: float, p1: float, v1: float, a1: float, duration_s: float
) -> Coeffs:
    """Closed-form quintic coefficients ``(c0, ..., c5)`` for ``t in [0, T]``.

    Boundary conditions: ``p(0)=p0, v(0)=v0, a(0)=a0, p(T)=p1, v(T)=v1, a(T)=a1`` (units of
    the axis: m, m/s, m/s^2, or rad, rad/s, rad/s^2).  With ``h = p1 - p0``::

        c0 = p0, c1 = v0, c2 = a0/2
        c3 = ( 20 h - (8 v1 + 12 v0) T - (3 a0 -   a1) T^2) / (2 T^3)
        c4 = (-30 h + (14 v1 + 16 v0) T + (3 a0 - 2 a1) T^2) / (2 T^4)
        c5 = ( 12 h -  6 (v1 + v0)   T + (  a1 -   a0) T^2) / (2 T^5)

    Rest-to-rest (all v, a zero) reduces to ``p0 + h (10 s^3 - 15 s^4 + 6 s^5)``, ``s = t/T``.
    """
    t = _check_duration("quintic_coeffs", duration_s)
    i1 = 1.0 / t
    i2 = i1 * i1
    i3 = i2 * i1
    i4 = i2 * i2
    i5 = i4 * i1
    h = p1 - p0
    c3 = 10.0 * h * i3 - (4.0 * v1 + 6.0 * v0) * i2 - (1.5 * a0 - 0.5 * a1) * i1
    c4 = -15.0 * h * i4 + (7.0 * v1 + 8.0 * v0) * i3 + (1.5 * a0 - a1) * i2
    c5 = 6.0 * h * i5 - 3.0 * (v1 + v0) * i4 + 0.5 * (a1 - a0) * i3
    return (float(p0), float(v0), 0.5 * a0, c3, c4, c5)


def eval_quintic(coeffs: Sequence[float], t_s: float, duration_s: float | None = None):
    """Evaluate ``(p, v, a, j)`` of a quintic by Horner's rule.

    ``t_s`` is clamped to ``[0, duration_s]`` when ``duration_s`` is given (and to ``t >= 0``
    always): before the start the start state is returned, after ``T`` the *end state* is held,
    i.e. position, velocity, acceleration and jerk evaluated at ``t = T`` (the end boundary
    values ``p1, v1, a1``, and the quintic's end jerk, which is generally non-zero:
    ``60 h / T^3`` for rest-to-rest).  :meth:`MinJerkTrajectory.sample` instead reports zero
    jerk while holding.
    """
    c0, c1, c2, c3, c4, c5 = coeffs
    t = t_s if t_s > 0.0 else 0.0
    if duration_s is not None and t > duration_s:
        t = duration_s
    p = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
    v = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
    a = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
    j = 6.0 * c3 + t * (24.0 * c4 + t * 60.0 * c5)
    return p, v, a, j


# --------------------------------------------------------------------------------------------
# Minimal duration under speed / acceleration limits
# --------------------------------------------------------------------------------------------
def real_roots_cubic(a: float, b: float, c: float, d: float) -> list[float]:
    """Real roots of ``a t^3 + b t^2 + c t + d`` in plain floats (Cardano / trigonometric form,
    each root polished by two Newton steps); degenerates to the quadratic / linear case when the
    leading coefficients vanish. The navigator plans segments with it in flight (no numpy)."""
    scale = max(abs(a), abs(b), abs(c), abs(d))
    if scale == 0.0:
        return []
    if abs(a) <= 1e-12 * scale:
        if abs(b) <= 1e-12 * scale:
            return [] if abs(c) <= 1e-12 * scale else [-d / c]
        disc = c * c - 4.0 * b * d
        if disc < 0.0:
            return []
        sq = math.sqrt(disc)
        return [(-c + sq) / (2.0 * b), (-c - sq) / (2.0 * b)]
    p, q, r = b / a, c / a, d / a
    pp = q - p * p / 3.0  # depressed cubic x^3 + pp x + qq, t = x - p/3
    qq = 2.0 * p * p * p / 27.0 - p * q / 3.0 + r
    disc = (qq / 2.0) ** 2 + (pp / 3.0) ** 3
    if disc > 0.0:
        sq = math.sqrt(disc)
        u, w = -qq / 2.0 + sq, -qq / 2.0 - sq
        xs = [math.copysign(abs(u) ** (1.0 / 3.0), u) + math.copysign(abs(w) ** (1.0 / 3.0), w)]
    elif pp == 0.0:
        xs = [0.0]
    else:
        m = 2.0 * math.sqrt(-pp / 3.0)
        arg = max(-1.0, min(1.0, 3.0 * qq / (pp * m)))
        th = math.acos(arg) / 3.0
        xs = [m * math.cos(th - 2.0 * math.pi * k / 3.0) for k in range(3)]
    roots = []
    for x in xs:
        t = x - p / 3.0
        for _ in range(2):
            f = ((a * t + b) * t + c) * t + d
            df = (3.0 * a * t + 2.0 * b) * t + c
            if df == 0.0:
                break
            t -= f / df
        roots.append(t)
    return roots


def _peaks_abs_va(c: Coeffs, T: float) -> tuple[float, float]:
    """Exact peak |v| and |a| of a quintic on [0, T] (endpoints + stationary points)."""
    _, c1, c2, c3, c4, c5 = c
    cand_a = [0.0, T]
    # jerk j = 6c3 + 24c4 t + 60c5 t^2 -> stationary points of a
    qa, qb, qc = 60.0 * c5, 24.0 * c4, 6.0 * c3
    if abs(qa) > 1e-300:
        disc = qb * qb - 4.0 * qa * qc
        if disc >= 0.0:
            sq = math.sqrt(disc)
            cand_a += [(-qb + sq) / (2.0 * qa), (-qb - sq) / (2.0 * qa)]
    elif abs(qb) > 1e-300:
        cand_a.append(-qc / qb)
    cand_v = [0.0, T]
    cand_v += real_roots_cubic(20.0 * c5, 12.0 * c4, 6.0 * c3, 2.0 * c2)  # a(t) = 0
    pv = pa = 0.0
    for t in cand_v:
        tc = min(max(t, 0.0), T)
        pv = max(pv, abs(eval_quintic(c, tc)[1]))
    for t in cand_a:
        tc = min(max(t, 0.0), T)
        pa = max(pa, abs(eval_quintic(c, tc)[2]))
    return pv, pa


def min_duration_s(
    distance_m: float,
    v_max_m_s: float,
    a_max_m_s2: float,
    *,
    v0: float = 0.0,
    v1: float = 0.0,
    a0: float = 0.0,
    a1: float = 0.0,
    t_min_s: float = 0.1,
) -> float:
    """Shortest quintic duration ``T`` [s] with peak ``|v| <= v_max`` and ``|a| <= a_max``.

    Rest-to-rest (``v0 = v1 = a0 = a1 = 0``), closed form with ``D = |distance_m|``::

        peak speed = 1.875 D / T          -> T_v = 1.875 D / v_max
        peak accel = 5.7735 D / T^2       -> T_a = sqrt(5.7735 D / a_max)
        T = max(T_v, T_a, t_min_s)

    (1.875 = 15/8 at mid-segment, 5.7735 = 10/sqrt(3) at s = 1/2 -+ sqrt(3)/6.)
    ``t_min_s`` is a floor for every segment, so a zero distance gives ``t_min_s``.

    General boundary values (signed ``distance_m`` and ``v0, v1, a0, a1`` along it): the exact
    peaks of a candidate quintic are computed from its stationary points; ``T`` is scanned
    geometrically (5 % steps) upward from the lower bound ``max(t_min_s, D/v_max,
    |v1-v0|/a_max)`` to the first feasible value and refined by bisection, returning the
    feasible end.  Raises ``ValueError`` if a boundary value itself violates a limit or no
    ``T`` up to 1e4 times the lower bound is feasible.  Plain floats (the navigator plans with it
    in flight); a few hundred quintic evaluations in the general case.
    """
    _check_limits(distance_m, v_max_m_s, a_max_m_s2, t_min_s)
    if v0 == 0.0 and v1 == 0.0 and a0 == 0.0 and a1 == 0.0:
        d = abs(distance_m)
        t_v = PEAK_VEL_FACTOR * d / v_max_m_s
        t_a = math.sqrt(PEAK_ACC_FACTOR * d / a_max_m_s2)
        return max(t_v, t_a, t_min_s)

    if max(abs(v0), abs(v1)) > v_max_m_s:
        raise ValueError(f"min_duration_s: boundary speed {max(abs(v0), abs(v1))} exceeds v_max {v_max_m_s}")
    if max(abs(a0), abs(a1)) > a_max_m_s2:
        raise ValueError(f"min_duration_s: boundary accel {max(abs(a0), abs(a1))} exceeds a_max {a_max_m_s2}")

    def feasible(T: float) -> bool:
        pv, pa = _peaks_abs_va(quintic_coeffs(0.0, v0, a0, distance_m, v1, a1, T), T)
        return pv <= v_max_m_s and pa <= a_max_m_s2

    t_lo = max(t_min_s, abs(distance_m) / v_max_m_s, abs(v1 - v0) / a_max_m_s2)
    if feasible(t_lo):
        return t_lo
    bracket = _first_feasible_bracket(feasible, t_lo)
    if bracket is None:
        raise ValueError(
            f"min_duration_s: no feasible duration for distance {distance_m}, v0={v0}, v1={v1}, "
            f"a0={a0}, a1={a1} within v_max={v_max_m_s}, a_max={a_max_m_s2}"
        )
    return _bisect_feasible_end(feasible, *bracket)


def _check_limits(distance_m: float, v_max_m_s: float, a_max_m_s2: float, t_min_s: float) -> None:
    """The argument checks of :func:`min_duration_s` (``ValueError`` naming the bad one)."""
    if not v_max_m_s > 0.0:
        raise ValueError(f"min_duration_s: v_max_m_s must be > 0 (inf = unlimited), got {v_max_m_s!r}")
    if not a_max_m_s2 > 0.0:
        raise ValueError(f"min_duration_s: a_max_m_s2 must be > 0 (inf = unlimited), got {a_max_m_s2!r}")
    if not (t_min_s > 0.0 and math.isfinite(t_min_s)):
        raise ValueError(f"min_duration_s: t_min_s must be finite and > 0, got {t_min_s!r}")
    if not math.isfinite(distance_m):
        raise ValueError(f"min_duration_s: distance_m must be finite, got {distance_m!r}")


def _first_feasible_bracket(feasible, t_lo_s: float) -> tuple[float, float] | None:
    """Scan ``T`` upward from the infeasible ``t_lo_s`` in 5 % steps: ``(last infeasible, first
    feasible)``, or ``None`` when nothing up to 1e4 times ``t_lo_s`` is feasible."""
    bad, t = t_lo_s, t_lo_s
    while t < 1e4 * t_lo_s:
        t *= 1.05
        if feasible(t):
            return bad, t
        bad = t
    return None


def _bisect_feasible_end(feasible, bad_s: float, good_s: float) -> float:
    """Bisect ``[bad_s, good_s]`` to relative 1e-12 (at most 60 halvings); the feasible end."""
    bad, good = bad_s, good_s
    for _ in range(60):
        mid = 0.5 * (bad + good)
        if feasible(mid):
            good = mid
        else:
            bad = mid
        if good - bad <= 1e-12 * good:
            break
    return good


# --------------------------------------------------------------------------------------------
# Multi-segment trajectory
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class TrajectorySample:
    """One reference sample.  Vectors are (x, y, z) in the caller's frame (frame-agnostic).

    t_s: sample time [s]; pos_m [m]; vel_m_s [m/s]; acc_m_s2 [m/s^2]; jerk_m_s3 [m/s^3];
    yaw_rad [rad] (continuous, not wrapped to +-pi); yaw_rate_rad_s [rad/s].
    """

    t_s: float
    pos_m: Vec3
    vel_m_s: Vec3
    acc_m_s2: Vec3
    jerk_m_s3: Vec3
    yaw_rad: float
    yaw_rate_rad_s: float


def _expand(c: Coeffs) -> tuple[float, ...]:
    """(c0..c5, 2c2, 3c3, 4c4, 5c5, 6c3, 12c4, 20c5, 24c4, 60c5) for Horner of p, v, a, j."""
    c0, c1, c2, c3, c4, c5 = c
    return (c0, c1, c2, c3, c4, c5, 2 * c2, 3 * c3, 4 * c4, 5 * c5, 6 * c3, 12 * c4, 20 * c5,
            24 * c4, 60 * c5)


def _vec3(where: str, item: object) -> Vec3:
    try:
        vals = tuple(float(v) for v in item)  # type: ignore[union-attr]
    except TypeError:
        raise ValueError(f"{where}: expected 3 numbers (x, y, z), got {item!r}") from None
    if len(vals) != 3:
        raise ValueError(f"{where}: expected 3 numbers (x, y, z), got {len(vals)}")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{where}: non-finite value in {vals!r}")
    return vals  # type: ignore[return-value]


def _per_waypoint(where: str, name: str, seq: Sequence[Sequence[float]] | None, n_wp: int) -> list[Vec3]:
    """One (x, y, z) per waypoint from ``seq`` (zeros when ``None``), checked."""
    if seq is None:
        return [(0.0, 0.0, 0.0)] * n_wp
    if len(seq) != n_wp:
        raise ValueError(f"{where}: {name} has {len(seq)} entries, expected {n_wp} (per waypoint)")
    return [_vec3(f"{where}: {name}[{i}]", v) for i, v in enumerate(seq)]


def _waypoint_yaws(where: str, yaw_rad: Sequence[float] | None, n_wp: int, shortest: bool) -> list[float]:
    """Yaw per waypoint [rad] (zeros when ``None``); with ``shortest`` each is unwrapped to lie
    within pi of the previous one."""
    if yaw_rad is None:
        return [0.0] * n_wp
    if len(yaw_rad) != n_wp:
        raise ValueError(f"{where}: yaw_rad has {len(yaw_rad)} entries, expected {n_wp}")
    yaws = [float(y) for y in yaw_rad]
    if not all(math.isfinite(y) for y in yaws):
        raise ValueError(f"{where}: non-finite yaw in {yaws!r}")
    if shortest:
        for i in range(1, n_wp):
            d = math.remainder(yaws[i] - yaws[i - 1], 2.0 * math.pi)
            yaws[i] = yaws[i - 1] + d
    return yaws


def _derived_duration_s(
    ends_m: Sequence[Vec3],
    vels_m_s: Sequence[Vec3],
    accs_m_s2: Sequence[Vec3],
    yaws_rad: Sequence[float],
    v_max_m_s: float,
    a_max_m_s2: float,
    yaw_limits: tuple[float | None, float | None],
    t_min_s: float,
) -> float:
    """Shortest duration [s] of one segment (start and end of each argument) within the limits:
    on the 3D distance for rest-to-rest, else the maximum over the axes; then the yaw limits
    ``(rate rad/s, acceleration rad/s^2)`` when any is given (see :class:`MinJerkTrajectory`)."""
    (p0, p1), (v0, v1), (a0, a1) = ends_m, vels_m_s, accs_m_s2
    if all(c == 0.0 for c in v0 + v1 + a0 + a1):
        t = min_duration_s(math.dist(p0, p1), v_max_m_s, a_max_m_s2, t_min_s=t_min_s)
    else:
        t = max(
            min_duration_s(p1[k] - p0[k], v_max_m_s, a_max_m_s2, v0=v0[k], v1=v1[k],
                           a0=a0[k], a1=a1[k], t_min_s=t_min_s)
            for k in range(3)
        )
    yaw_rate_max, yaw_acc_max = yaw_limits
    if yaw_rate_max is not None or yaw_acc_max is not None:
        t = max(t, min_duration_s(
            yaws_rad[1] - yaws_rad[0],
            yaw_rate_max if yaw_rate_max is not None else math.inf,
            yaw_acc_max if yaw_acc_max is not None else math.inf,
            t_min_s=t_min_s))
    return t


def _build_segments(wps, vels, accs, yaws, durs, t0_s: float) -> tuple[list, list[float], float]:
    """Expanded quintics per segment ``(T, x, y, z, yaw)``, the segment start times [s] and the
    end time [s]."""
    segs = []
    starts = []
    t = t0_s
    for i, T in enumerate(durs):
        axes = tuple(
            _expand(quintic_coeffs(wps[i][k], vels[i][k], accs[i][k],
                                   wps[i + 1][k], vels[i + 1][k], accs[i + 1][k], T))
            for k in range(3)
        )
        yaw_c = _expand(quintic_coeffs(yaws[i], 0.0, 0.0, yaws[i + 1], 0.0, 0.0, T))
        segs.append((T, axes[0], axes[1], axes[2], yaw_c))
        starts.append(t)
        t += T
    return segs, starts, t


class MinJerkTrajectory:
    """Piecewise quintic (minimum-jerk) trajectory through waypoints, per axis x, y, z and yaw.

    Parameters
    ----------
    waypoints_m:
        ``[(x, y, z), ...]``, at least two, in any frame [m].
    durations_s:
        Explicit per-segment durations [s] (``len(waypoints) - 1`` values), or ``None`` to
        derive them from the limits.
    v_max_m_s, a_max_m_s2:
        Speed / acceleration limits used when ``durations_s`` is ``None``.  Choice: for a
        rest-to-rest segment (the default, as in the thesis) the segment is a straight line
        whose velocity and acceleration vectors are the *3D* displacement times a common
        scalar profile, so ``min_duration_s`` is applied to the 3D (Euclidean) distance and
        the limits bound the *norm* of velocity and acceleration exactly.  When a segment has
        non-zero boundary velocity/acceleration the path is curved; then ``T`` is the maximum
        over axes of ``min_duration_s`` on each axis (the limits bound each component, the norm
        may exceed them by up to sqrt(3)).
    yaw_rad:
        Optional yaw per waypoint [rad] (default all zero).  Yaw is another rest-to-rest
        quintic axis (zero yaw rate and acceleration at every waypoint).  With
        ``yaw_shortest=True`` (default) each waypoint yaw is unwrapped to lie within pi of the
        previous one, so the turn takes the short way; the sampled yaw is continuous (not
        wrapped), so the consumer wraps its yaw error.
    yaw_rate_max_rad_s, yaw_acc_max_rad_s2:
        Optional yaw limits, also taken into account when durations are derived.
    velocities_m_s, accelerations_m_s2:
        Optional ``[(vx, vy, vz), ...]`` per waypoint (default zero: rest-to-rest).
    t0_s:
        Start time [s] of the first segment.
    t_min_s:
        Floor on each derived segment duration [s] (a zero-length segment gets this).
    """

    __slots__ = ("_t0", "_starts", "_durs", "_segs", "_n", "_cursor", "_t_end", "_waypoints",
                 "_yaws", "_end_sample")

    def __init__(
        self,
        waypoints_m: Sequence[Sequence[float]],
        *,
        durations_s: Sequence[float] | None = None,
        v_max_m_s: float | None = None,
        a_max_m_s2: float | None = None,
        yaw_rad: Sequence[float] | None = None,
        yaw_shortest: bool = True,
        yaw_rate_max_rad_s: float | None = None,
        yaw_acc_max_rad_s2: float | None = None,
        velocities_m_s: Sequence[Sequence[float]] | None = None,
        accelerations_m_s2: Sequence[Sequence[float]] | None = None,
        t0_s: float = 0.0,
        t_min_s: float = 0.1,
    ) -> None:
        where = "MinJerkTrajectory"
        wps = [_vec3(f"{where}: waypoint {i}", w) for i, w in enumerate(waypoints_m)]
        n_wp = len(wps)
        if n_wp < 2:
            raise ValueError(f"{where}: need at least 2 waypoints, got {n_wp}")
        if not math.isfinite(t0_s):
            raise ValueError(f"{where}: t0_s must be finite, got {t0_s!r}")
        vels = _per_waypoint(where, "velocities_m_s", velocities_m_s, n_wp)
        accs = _per_waypoint(where, "accelerations_m_s2", accelerations_m_s2, n_wp)
        yaws = _waypoint_yaws(where, yaw_rad, n_wp, yaw_shortest)
        if durations_s is not None:
            if len(durations_s) != n_wp - 1:
                raise ValueError(f"{where}: durations_s has {len(durations_s)} entries, expected {n_wp - 1}")
            durs = [_check_duration(f"{where}: durations_s[{i}]", d) for i, d in enumerate(durations_s)]
        else:
            if v_max_m_s is None or a_max_m_s2 is None:
                raise ValueError(f"{where}: give durations_s or both v_max_m_s and a_max_m_s2")
            yaw_limits = (yaw_rate_max_rad_s, yaw_acc_max_rad_s2)
            durs = [
                _derived_duration_s(wps[i : i + 2], vels[i : i + 2], accs[i : i + 2], yaws[i : i + 2],
                                    v_max_m_s, a_max_m_s2, yaw_limits, t_min_s)
                for i in range(n_wp - 1)
            ]
        segs, starts, t = _build_segments(wps, vels, accs, yaws, durs, float(t0_s))
        n_seg = n_wp - 1
        self._t0 = float(t0_s)
        self._starts = tuple(starts)
        self._durs = tuple(durs)
        self._segs = tuple(segs)
        self._n = n_seg
        self._cursor = 0
        self._t_end = t
        self._waypoints = tuple(wps)
        self._yaws = tuple(yaws)
        end = self.sample(t)
        self._end_sample = replace(end, jerk_m_s3=(0.0, 0.0, 0.0))

    @classmethod
    def from_segments(
        cls,
        starts_m: Sequence[Sequence[float]],
        ends_m: Sequence[Sequence[float]],
        durations_s: Sequence[float],
        *,
        yaw_starts_rad: Sequence[float] | None = None,
        yaw_ends_rad: Sequence[float] | None = None,
        t0_s: float = 0.0,
        tol_m: float = 1e-9,
    ) -> MinJerkTrajectory:
        """Build from the thesis's ``a`` (segment starts) / ``b`` (segment ends) lists.

        ``starts_m[i]`` and ``ends_m[i]`` are (x, y, z) of segment ``i``; consecutive segments
        must join (``ends_m[i] == starts_m[i+1]`` within ``tol_m``), since the reference is
        continuous.  Yaw lists are optional (default zero) and must join likewise.  Rest-to-rest
        segments, yaw as given (no shortest-turn unwrapping).
        """
        where = "MinJerkTrajectory.from_segments"
        n = len(starts_m)
        if n < 1 or len(ends_m) != n or len(durations_s) != n:
            raise ValueError(
                f"{where}: starts_m, ends_m, durations_s must have the same non-zero length, got "
                f"{len(starts_m)}, {len(ends_m)}, {len(durations_s)}")
        a = [_vec3(f"{where}: starts_m[{i}]", s) for i, s in enumerate(starts_m)]
        b = [_vec3(f"{where}: ends_m[{i}]", e) for i, e in enumerate(ends_m)]
        for i in range(n - 1):
            if math.dist(b[i], a[i + 1]) > tol_m:
                raise ValueError(
                    f"{where}: segment {i} ends at {b[i]} but segment {i + 1} starts at {a[i + 1]}")
        yaw = None
        if yaw_starts_rad is not None or yaw_ends_rad is not None:
            ys = [0.0] * n if yaw_starts_rad is None else [float(y) for y in yaw_starts_rad]
            ye = [0.0] * n if yaw_ends_rad is None else [float(y) for y in yaw_ends_rad]
            if len(ys) != n or len(ye) != n:
                raise ValueError(f"{where}: yaw lists must have {n} entries")
            for i in range(n - 1):
                if abs(ye[i] - ys[i + 1]) > 1e-9:
                    raise ValueError(
                        f"{where}: yaw of segment {i} ends at {ye[i]}, segment {i + 1} starts at {ys[i + 1]}")
            yaw = [ys[0]] + ye
        return cls([a[0]] + b, durations_s=durations_s, yaw_rad=yaw, yaw_shortest=False, t0_s=t0_s)

    # ---------------------------------------------------------------- properties
    @property
    def t0_s(self) -> float:
        """Start time [s]."""
        return self._t0

    @property
    def t_end_s(self) -> float:
        """End time [s] = t0_s + duration_s."""
        return self._t_end

    @property
    def duration_s(self) -> float:
        """Total duration [s]."""
        return self._t_end - self._t0

    @property
    def segment_times_s(self) -> tuple[float, ...]:
        """Absolute segment boundary times [s]: ``(t0, t1, ..., t_end)``, one more than segments."""
        return self._starts + (self._t_end,)

    @property
    def segment_durations_s(self) -> tuple[float, ...]:
        """Per-segment durations [s]."""
        return self._durs

    @property
    def waypoints_m(self) -> tuple[Vec3, ...]:
        """The waypoints as given (x, y, z) [m]."""
        return self._waypoints

    @property
    def end_sample(self) -> TrajectorySample:
        """Sample at ``t_end_s`` (the final waypoint state, jerk zero)."""
        return self._end_sample

    def segment_index(self, t_s: float) -> int:
        """Index of the segment active at ``t_s`` (0 before the start, last after the end)."""
        i = bisect_right(self._starts, t_s) - 1
        return 0 if i < 0 else i

    # ---------------------------------------------------------------- sampling
    def sample(self, t_s: float) -> TrajectorySample:
        """Reference at time ``t_s`` [s].

        Inside ``[t0_s, t_end_s]`` the active segment's quintics are evaluated.  Before
        ``t0_s`` the first waypoint state is held, after ``t_end_s`` the last: position, the
        boundary velocity/acceleration given for that waypoint (zero by default), and zero jerk
        (the quintic's boundary jerk is not held since the reference is stationary).
        The segment is found from a cursor (O(1) for monotonic time; bisection otherwise), so
        arbitrary time order is correct too.
        """
        starts = self._starts
        i = self._locate(t_s)
        T, kx, ky, kz, kw = self._segs[i]
        t = t_s - starts[i]
        hold = False
        if t < 0.0:
            t = 0.0
            hold = True
        elif t > T:
            t = T
            hold = True
        px, vx, ax, jx = _pvaj(kx, t)
        py, vy, ay, jy = _pvaj(ky, t)
        pz, vz, az, jz = _pvaj(kz, t)
        c0, c1, c2, c3, c4, c5, d2, d3, d4, d5 = kw[:10]
        yaw = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        yaw_rate = c1 + t * (d2 + t * (d3 + t * (d4 + t * d5)))
        if hold:
            jx = jy = jz = 0.0
        return TrajectorySample(
            t_s=t_s,
            pos_m=(px, py, pz),
            vel_m_s=(vx, vy, vz),
            acc_m_s2=(ax, ay, az),
            jerk_m_s3=(jx, jy, jz),
            yaw_rad=yaw,
            yaw_rate_rad_s=yaw_rate,
        )

    def _locate(self, t_s: float) -> int:
        """Index of the segment of ``t_s`` from the cursor (O(1) for monotonic time)."""
        starts = self._starts
        i = self._cursor
        n = self._n
        if t_s < starts[i]:
            i = bisect_right(starts, t_s) - 1
            if i < 0:
                i = 0
        elif i + 1 < n and t_s >= starts[i + 1]:
            i += 1
            if i + 1 < n and t_s >= starts[i + 1]:
                i = bisect_right(starts, t_s) - 1
        self._cursor = i
        return i

    def position(self, t_s: float) -> Vec3:
        """``sample(t_s).pos_m`` alone (the same arithmetic, so the same bits), for a caller
        that needs only the position at a high rate (the study measures against it every step)."""
        i = self._locate(t_s)
        T, kx, ky, kz, _ = self._segs[i]
        t = t_s - self._starts[i]
        if t < 0.0:
            t = 0.0
        elif t > T:
            t = T
        c0, c1, c2, c3, c4, c5 = kx[:6]
        px = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        c0, c1, c2, c3, c4, c5 = ky[:6]
        py = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        c0, c1, c2, c3, c4, c5 = kz[:6]
        return px, py, c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))


def _pvaj(k: tuple[float, ...], t: float) -> tuple[float, float, float, float]:
    c0, c1, c2, c3, c4, c5, d2, d3, d4, d5, e3, e4, e5, f4, f5 = k
    return (
        c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5)))),
        c1 + t * (d2 + t * (d3 + t * (d4 + t * d5))),
        d2 + t * (e3 + t * (e4 + t * e5)),
        e3 + t * (f4 + t * f5),
    )


# --------------------------------------------------------------------------------------------
# Reference trajectories
# --------------------------------------------------------------------------------------------
def thesis_trajectory(segment_s: float = 40.0, *, t0_s: float = 0.0) -> MinJerkTrajectory:
    """The chapter-5 reference: three rest-to-rest segments of ``segment_s`` each (120 s).

    ``x: 0 -> 4 -> 2 -> -2``, ``y: 0 -> 1 -> -3 -> 0``, ``z: 0 -> 1 -> 2 -> 4`` [m], yaw zero.
    ``z`` is ALTITUDE (positive up), as the thesis plots it; an NED consumer negates z.
    """
    return MinJerkTrajectory.from_segments(
        starts_m=[(0.0, 0.0, 0.0), (4.0, 1.0, 1.0), (2.0, -3.0, 2.0)],
        ends_m=[(4.0, 1.0, 1.0), (2.0, -3.0, 2.0), (-2.0, 0.0, 4.0)],
        durations_s=[segment_s] * 3,
        t0_s=t0_s,
    )


def square_trajectory(
    segment_s: float = 10.0,
    *,
    side_m: float = 2.0,
    altitude_m: float = 2.0,
    open_side: bool = False,
    t0_s: float = 0.0,
) -> MinJerkTrajectory:
    """3D square of thesis fig. 5.12 (our choice of numbers; the thesis gives none).

    Climb from the ground, fly a square at constant altitude, rest at every corner::

        (0,0,0) -> (0,0,h) -> (s,0,h) -> (s,s,h) -> (0,s,h) -> (0,0,h)

    with ``s = side_m``, ``h = altitude_m``; ``open_side=True`` omits the last leg (the
    "one side open square").  ``z`` is ALTITUDE (positive up).  Each segment lasts
    ``segment_s`` [s] (5 segments, or 4 when open).
    """
    s, h = float(side_m), float(altitude_m)
    wps = [(0.0, 0.0, 0.0), (0.0, 0.0, h), (s, 0.0, h), (s, s, h), (0.0, s, h), (0.0, 0.0, h)]
    if open_side:
        wps = wps[:-1]
    return MinJerkTrajectory(wps, durations_s=[segment_s] * (len(wps) - 1), t0_s=t0_s)
