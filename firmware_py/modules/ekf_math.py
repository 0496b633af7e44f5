"""The matrix work of the error-state EKF (:mod:`firmware_py.modules.ekf`), written out for its
structure in plain Python: the covariance prediction ``P <- F P F^T + Q`` with the sparse
transition ``F`` applied as row operations (never a dense 19 x 19 product) and the sequential
scalar update with a sparse measurement row ``H``. Derivation: ``docs/estimation.md``.

Error state (19): ``dtheta`` 0-2 (body-frame attitude error [rad], true = q (x) Exp(dtheta)),
``dv`` 3-5 [m/s, NED], ``dp`` 6-8 [m, NED], ``dbg`` 9-11 (gyro bias [rad/s], body),
``dba`` 12-14 (accelerometer bias [m/s^2], body), ``c`` 15 (baro offset [m]),
``e`` 16-18 (the GPS receiver's time-correlated position error [m], NED).
"""

from __future__ import annotations

import math

N_STATES = 19
TH, V, P, BG, BA, C, E = 0, 3, 6, 9, 12, 15, 16


def apply_f(m: list, a: tuple, b: tuple, c: tuple, dt: float, a_gm: float) -> list:
    """``F m`` for the rows ``m`` (a list of 19 lists), ``F`` the error-state transition over
    ``dt`` [s]: ``a`` = I - [dtheta x] (3x3, rows), ``b`` = -R [dv x], ``c`` = -R dt, ``a_gm`` the
    GPS error's decay. Rows of ``F`` that are the identity share ``m``'s row objects."""
    t0, t1, t2 = m[0], m[1], m[2]
    b0, b1, b2 = m[12], m[13], m[14]
    out = list(m)
    for i in range(3):
        a0, a1, a2 = a[i]
        out[i] = [a0 * x + a1 * y + a2 * z - dt * w for x, y, z, w in zip(t0, t1, t2, m[9 + i])]
        p0, p1, p2 = b[i]
        q0, q1, q2 = c[i]
        out[3 + i] = [v + p0 * x + p1 * y + p2 * z + q0 * u0 + q1 * u1 + q2 * u2
                      for v, x, y, z, u0, u1, u2 in zip(m[3 + i], t0, t1, t2, b0, b1, b2)]
        out[6 + i] = [p + dt * v for p, v in zip(m[6 + i], m[3 + i])]
        out[16 + i] = [a_gm * x for x in m[16 + i]]
    return out


def apply_f_vec(x: list, a: tuple, b: tuple, c: tuple, dt: float, a_gm: float) -> list:
    """``F x`` for one column vector ``x`` (19 floats), ``F`` as in :func:`apply_f`."""
    t0, t1, t2 = x[0], x[1], x[2]
    b0, b1, b2 = x[12], x[13], x[14]
    out = list(x)
    for i in range(3):
        a0, a1, a2 = a[i]
        out[i] = a0 * t0 + a1 * t1 + a2 * t2 - dt * x[9 + i]
        p0, p1, p2 = b[i]
        q0, q1, q2 = c[i]
        out[3 + i] = x[3 + i] + p0 * t0 + p1 * t1 + p2 * t2 + q0 * b0 + q1 * b1 + q2 * b2
        out[6 + i] = x[6 + i] + dt * x[3 + i]
        out[16 + i] = a_gm * x[16 + i]
    return out


def predict_cov(P: list, a: tuple, b: tuple, c: tuple, dt: float, a_gm: float, q_diag: list) -> list:
    """``F P F^T + diag(q_diag)`` as ``F (F P)^T`` (``P`` symmetric): two passes of
    :func:`apply_f` and one transpose; a new matrix (``P`` untouched)."""
    fp = apply_f(P, a, b, c, dt, a_gm)
    out = apply_f([list(r) for r in zip(*fp)], a, b, c, dt, a_gm)  # every row a new list
    for i in range(N_STATES):
        q = q_diag[i]
        if q:
            out[i][i] += q
    return out


def scalar_update(P: list, idx: tuple, coef: tuple, r: float):
    """Innovation variance and gain of the scalar measurement ``H dx`` (``H`` nonzero at ``idx``
    with ``coef``), variance ``r``: returns ``(S, K, PH)``."""
    if len(idx) > 3:
        ph = [0.0] * N_STATES
        for i, cf in zip(idx, coef):
            if cf:
                ph = [x + cf * y for x, y in zip(ph, P[i])]
    elif len(idx) == 1:
        ph = list(P[idx[0]]) if coef[0] == 1.0 else [coef[0] * x for x in P[idx[0]]]
    elif len(idx) == 2:
        c0, c1 = coef
        ph = [c0 * x + c1 * y for x, y in zip(P[idx[0]], P[idx[1]])]
    else:
        c0, c1, c2 = coef
        ph = [c0 * x + c1 * y + c2 * z for x, y, z in zip(P[idx[0]], P[idx[1]], P[idx[2]])]
    s = r
    for i, cf in zip(idx, coef):
        s += cf * ph[i]
    inv = 1.0 / s
    return s, [x * inv for x in ph], ph


def apply_gain(P: list, k: list, ph: list) -> None:
    """``P <- P - K (P H^T)^T`` (symmetric: K = P H^T / S); changed rows replaced."""
    for i in range(N_STATES):
        ki = k[i]
        if ki:
            P[i] = [x - ki * y for x, y in zip(P[i], ph)]


def clear_state(P: list, i: int, var: float) -> None:
    """Row and column ``i`` of ``P`` to zero, the diagonal to ``var`` (a state reset). Rows are
    replaced, never changed in place: the history shares row objects with ``P``."""
    for k in range(N_STATES):
        r = P[k][:]
        r[i] = 0.0
        P[k] = r
    P[i] = [0.0] * N_STATES
    P[i][i] = var


def set_cov(P: list, i: int, j: int, value: float) -> None:
    """``P[i][j] = P[j][i] = value`` with new rows (see :func:`clear_state`)."""
    for a, b in ((i, j), (j, i)):
        r = P[a][:]
        r[b] = value
        P[a] = r


def rot_matrix(q) -> tuple:
    """``R(q)`` (body FRD -> NED) as three row tuples."""
    w, x, y, z = q
    return ((1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
            (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
            (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)))


def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def q_exp(rx: float, ry: float, rz: float):
    """The unit quaternion of the rotation vector (rx, ry, rz) [rad]."""
    ang = math.sqrt(rx * rx + ry * ry + rz * rz)
    if ang < 1e-9:
        return (1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
    s = math.sin(0.5 * ang) / ang
    return (math.cos(0.5 * ang), s * rx, s * ry, s * rz)


def q_boxplus(q, rx: float, ry: float, rz: float):
    """``q (x) Exp(r)`` renormalised: a body-frame rotation ``r`` applied to ``q``."""
    w, x, y, z = qmul(q, q_exp(rx, ry, rz))
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    return (w * n, x * n, y * n, z * n)


def q_error(q_est, q_meas):
    """The body-frame rotation vector ``Log(q_est^-1 (x) q_meas)`` (first order) [rad]."""
    e = qmul((q_est[0], -q_est[1], -q_est[2], -q_est[3]), q_meas)
    s = 2.0 if e[0] >= 0.0 else -2.0
    return s * e[1], s * e[2], s * e[3]


# ---------------------------------------------------------------------- the fix-anchored split
# ``D``: per NED axis None or [u, v] (19 floats each): the error covariance of the estimate is
# P + sum(u v^T + v u^T), P the covariance the gains come from (``docs/estimation.md``, "GPS
# position: the split"). Both see the same gains, so the difference evolves linearly:
# u <- F u on a prediction, u <- u - K (H u) on an update, and a reset clears its rows.

def lr_predict(D: list, a: tuple, b: tuple, c: tuple, dt: float, a_gm: float) -> None:
    for pair in D:
        if pair is not None:
            pair[0] = apply_f_vec(pair[0], a, b, c, dt, a_gm)
            pair[1] = apply_f_vec(pair[1], a, b, c, dt, a_gm)


def lr_update(D: list, idx: tuple, coef: tuple, k: list) -> None:
    for pair in D:
        if pair is not None:
            for n in (0, 1):
                x = pair[n]
                hx = sum(cf * x[i] for i, cf in zip(idx, coef))
                if hx:
                    pair[n] = [xi - ki * hx for xi, ki in zip(x, k)]


def lr_clear(D: list, i: int) -> None:
    for pair in D:
        if pair is not None:
            pair[0][i] = 0.0
            pair[1][i] = 0.0


def lr_cov(D: list, i: int, j: int) -> float:
    return sum(u[i] * v[j] + v[i] * u[j] for u, v in (pair for pair in D if pair is not None))
