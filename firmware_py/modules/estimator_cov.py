"""The error covariance of :class:`~firmware_py.modules.estimator.FusionEstimator`'s translation
filters when their gains come from a different GPS error model (``FusionParams.gps_gain_gm_fraction``).

Each axis's filter (x = [p, v, b_acc, c_baro, e_gps]) computes its gains K from ``P``, in which
the GPS receiver's correlated error has the standard deviation ``sig_gm = f_gain * eph``. A
smaller ``f_gain`` makes the filter *follow* the fixes' correlated drift (it is then in the
position, not in ``e``). The estimate's actual error covariance ``Pt`` is that of the same
estimator (the same gains) under the receiver model the reported accuracy is split by,
``sig_t = f * eph`` (``gps_gm_fraction``), white part ``eph^2 - sig_t^2``: for any gain,
the linear estimator's error ``d`` obeys

    prediction:  d' = F d + w           ->  Pt <- F Pt F^T + Qt
    update:      d' = (I - K H) d + K n  ->  Pt <- (I - K H) Pt (I - K H)^T + K Rt K^T

(the Joseph form, exact for any K, not only the optimal one), with ``Qt``, ``Rt`` the true process
and measurement noise. ``Qt`` differs from the gains' ``Q`` only in the GPS error's Gauss-Markov
term ``sig_t^2 (1 - a^2)``; ``Rt`` only for the GPS position, ``eph^2 - sig_t^2``. The first fix
sets ``p = z``: its error is the fix's correlated error, cov(p, e) = -sig_t^2. ``Pt`` is what
NEES, EKF_STATUS_REPORT and LOCAL_POSITION's covariance report (``_Axis.cov``); the gate and the
gains use ``P``. Plain lists, 5 x 5; ``docs/sensors.md``, "Following the fixes".
"""

from __future__ import annotations


def predict(P, dt: float, qa: float, qb: float, qc: float, a_gm: float, q_gm: float):
    """F P F^T + Q for F = [[1, dt, -dt^2/2, 0, 0], [0, 1, -dt, 0, 0], I, I, [.., a_gm]]; Q the
    diagonal (0, qa dt, qb dt, qc dt, q_gm). Returns a new matrix."""
    h = 0.5 * dt * dt
    r0 = [P[0][j] + dt * P[1][j] - h * P[2][j] for j in range(5)]
    r1 = [P[1][j] - dt * P[2][j] for j in range(5)]
    r4 = [a_gm * v for v in P[4]]
    rows = (r0, r1, P[2], P[3], r4)
    n = [[0.0] * 5 for _ in range(5)]
    for i in range(5):
        r = rows[i]
        n[i][0] = r[0] + dt * r[1] - h * r[2]
        n[i][1] = r[1] - dt * r[2]
        n[i][2] = r[2]
        n[i][3] = r[3]
        n[i][4] = a_gm * r[4]
    n[1][1] += qa * dt
    n[2][2] += qb * dt
    n[3][3] += qc * dt
    n[4][4] += q_gm
    return n


def joseph(P, K, H, R: float) -> None:
    """P <- (I - K H) P (I - K H)^T + K R K^T in place (scalar measurement, row H, gain K)."""
    hp = [H[0] * P[0][j] + H[1] * P[1][j] + H[2] * P[2][j] + H[3] * P[3][j] + H[4] * P[4][j]
          for j in range(5)]
    M = [[P[i][j] - K[i] * hp[j] for j in range(5)] for i in range(5)]  # (I - K H) P
    for i in range(5):
        m = M[i]
        mh = H[0] * m[0] + H[1] * m[1] + H[2] * m[2] + H[3] * m[3] + H[4] * m[4]
        row = P[i]
        ki = K[i]
        for j in range(5):
            row[j] = m[j] - mh * K[j] + R * ki * K[j]
    for i in range(5):  # symmetric by construction; rounding kept from growing
        for j in range(i + 1, 5):
            s = 0.5 * (P[i][j] + P[j][i])
            P[i][j] = P[j][i] = s
