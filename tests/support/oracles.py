"""Test oracles: independent numpy models that the plain-Python firmware code is checked against.

They live here, not in ``firmware_py/``, because the firmware is plain Python (no numpy):

* :func:`quintic_coeffs_matrix` solves the thesis's minimum-jerk system ``A C = B`` (eq. 4.7/4.8)
  with ``numpy.linalg.solve`` exactly as printed (unknowns ordered ``c5..c0``), the reference of
  ``firmware_py.lib.trajectory.quintic_coeffs``'s closed form.
* :func:`mix_reference` is a vectorised model of ``firmware_py.lib.mixer.Mixer.mix``: the same
  saturation priority computed differently (``numpy.linalg.solve`` of eq. 3.44, bisection for the
  roll/pitch and yaw fractions).
"""

from __future__ import annotations

import numpy as np

from firmware_py.lib.mixer import MixerConfig, geometry_factors


def quintic_coeffs_matrix(
    p0: float, v0: float, a0: float, p1: float, v1: float, a1: float, duration_s: float
) -> tuple[float, ...]:
    """Reference solution of eq. 4.7/4.8, ``C = A^-1 B``, with numpy; returns ``(c0, ..., c5)``.

    The rows of ``A`` follow the thesis: p(0), p(T), v(0), v(T), a(0), a(T); the unknowns are
    ordered ``c5..c0`` as printed.  General boundary values replace the thesis's zeros in B.
    """
    T = float(duration_s)
    if not T > 0.0:
        raise ValueError(f"quintic_coeffs_matrix: duration_s must be > 0, got {duration_s!r}")
    A = np.array(
        [
            [0, 0, 0, 0, 0, 1],
            [T**5, T**4, T**3, T**2, T, 1],
            [0, 0, 0, 0, 1, 0],
            [5 * T**4, 4 * T**3, 3 * T**2, 2 * T, 1, 0],
            [0, 0, 0, 2, 0, 0],
            [20 * T**3, 12 * T**2, 6 * T, 2, 0, 0],
        ],
        dtype=float,
    )
    B = np.array([p0, p1, v0, v1, a0, a1], dtype=float)
    c5_to_c0 = np.linalg.solve(A, B)
    return tuple(float(c) for c in c5_to_c0[::-1])


def mix_reference(config: MixerConfig, u, *, iterations: int = 80) -> dict:
    """Reference of :meth:`Mixer.mix` for an (N, 4) array of demands ``(U1, U2, U3, U4)``.

    Same priority, computed differently: ``np.linalg.solve`` of eq. 3.44 for the unsaturated
    case, bisection for the roll/pitch fraction ``r`` and the yaw fraction ``k``.  Returns a
    dict of arrays: ``omega_sq`` (N, 4), ``u_achieved`` (N, 4), ``r`` (N,), ``k`` (N,),
    ``u1`` (N,) (the thrust kept), ``ok`` (N,) (demand met without saturation).
    """
    g = np.array(geometry_factors(config.geometry), dtype=float)
    b, d, l_arm = config.b_n_s2, config.d_n_m_s2, config.arm_m
    m = np.vstack([np.full(4, b), b * l_arm * g[:, 0], b * l_arm * g[:, 1], d * g[:, 2]])
    u = np.atleast_2d(np.asarray(u, dtype=float))
    lo, hi = config.omega_min_rad_s ** 2, config.omega_max_rad_s ** 2
    eye = np.eye(4)
    cols = np.linalg.solve(m, eye)  # columns: response of w^2 to unit U1..U4
    cT = cols[:, 0]
    tt = u[:, 1:2] * cols[:, 1] + u[:, 2:3] * cols[:, 2]  # (N, 4) roll/pitch part
    yy = u[:, 3:4] * cols[:, 3]
    w_full = np.linalg.solve(m, u.T).T
    ok = np.all((w_full >= lo) & (w_full <= hi), axis=1)

    r = _bisect_roll_pitch(tt, cT, lo, hi, iterations)
    a_r, c_r = _thrust_interval(r, tt, cT, lo, hi)
    u1 = np.clip(u[:, 0], a_r, np.maximum(a_r, c_r))
    base = u1[:, None] * cT + r[:, None] * tt
    k = _bisect_yaw(base, yy, lo, hi, iterations)
    w = np.clip(base + k[:, None] * yy, lo, hi)
    w = np.where(ok[:, None], w_full, w)
    r = np.where(ok, 1.0, r)
    k = np.where(ok, 1.0, k)
    u1 = np.where(ok, u[:, 0], u1)
    return {"omega_sq": w, "u_achieved": w @ m.T, "r": r, "k": k, "u1": u1, "ok": ok}


def _thrust_interval(r, tt, cT, lo: float, hi: float):
    """Per demand, the thrust interval [N] in which every rotor fits at roll/pitch fraction r."""
    a = (lo - r[:, None] * tt) / cT
    c = (hi - r[:, None] * tt) / cT
    return a.max(axis=1), c.min(axis=1)


def _bisect_roll_pitch(tt, cT, lo: float, hi: float, iterations: int):
    """Largest roll/pitch fraction r in [0, 1] with a non-empty thrust interval, by bisection."""
    n = tt.shape[0]
    r_lo = np.zeros(n)
    r_hi = np.ones(n)
    a1, c1 = _thrust_interval(r_hi, tt, cT, lo, hi)
    full = a1 <= c1
    r_lo[full] = 1.0
    for _ in range(iterations):
        mid = 0.5 * (r_lo + r_hi)
        a_m, c_m = _thrust_interval(mid, tt, cT, lo, hi)
        feas = a_m <= c_m
        r_lo = np.where(feas & ~full, mid, r_lo)
        r_hi = np.where(feas | full, r_hi, mid)
    return r_lo


def _bisect_yaw(base, yy, lo: float, hi: float, iterations: int):
    """Largest yaw fraction k in [0, 1] for which ``base + k yy`` fits every rotor, by bisection."""
    def yaw_fits(k):
        ww = base + k[:, None] * yy
        return np.all((ww >= lo - 1e-12 * hi) & (ww <= hi * (1 + 1e-12)), axis=1)

    n = base.shape[0]
    k_lo = np.zeros(n)
    k_hi = np.ones(n)
    one = yaw_fits(k_hi)
    k_lo[one] = 1.0
    for _ in range(iterations):
        mid = 0.5 * (k_lo + k_hi)
        f = yaw_fits(mid) & ~one
        k_lo = np.where(f, mid, k_lo)
        k_hi = np.where(f | one, k_hi, mid)
    return k_lo
