/* The rigid plant's RK4 step (sitl/plant.py, Plant._rk4_rigid) in C, for speed.

   The same arithmetic as the Python hot path, term by term and in the same order, on IEEE
   doubles: compiled without floating-point contraction (no fused multiply-add) or fast-math,
   every result is bit-identical to the Python one (tests/sitl/test_plant.py compares them).
   Change the two together. Built and loaded by sitl/_native.py; the plant falls back to the
   Python step where no C compiler is found.

   x[17]: n e d, vn ve vd, qw qx qy qz, p q r, w1..w4 (updated in place)
   k[31]: the constants tuple Plant._k (order as unpacked in Plant._rk4_rigid)
   ext[3]: external force [N] NED; cmd[4]: rotor speed commands [rad/s]; accel[3]: out, NED
   Runs up to n steps of h seconds; stops after the first step that ends with x[2] >= 0 (ground
   contact, handled by the caller). Returns the number of steps done. */
#include <math.h>

int rk4_rigid_steps(double *x, const double *k, const double *ext, const double *cmd, double h,
                    int n, double *accel)
{
    const double b0 = k[0], b1 = k[1], b2 = k[2], b3 = k[3];
    const double rk0 = k[4], rk1 = k[5], rk2 = k[6], rk3 = k[7];
    const double pk0 = k[8], pk1 = k[9], pk2 = k[10], pk3 = k[11];
    const double yk0 = k[12], yk1 = k[13], yk2 = k[14], yk3 = k[15];
    const double gs0 = k[16], gs1 = k[17], gs2 = k[18], gs3 = k[19];
    const double ir = k[20], iyy_izz = k[21], izz_ixx = k[22], ixx_iyy = k[23];
    const double inv_ixx = k[24], inv_iyy = k[25], inv_izz = k[26], im = k[27], dr = k[28];
    const double g = k[29], it = k[30];
    const double fx = ext[0], fy = ext[1], fz = ext[2];
    const double c0 = cmd[0], c1 = cmd[1], c2 = cmd[2], c3 = cmd[3];
    const double hh = 0.5 * h, h6 = h / 6.0;
    int done = 0;
    while (done < n) {
        const double pn = x[0], pe = x[1], pd = x[2], vn = x[3], ve = x[4], vd = x[5];
        double qw = x[6], qx = x[7], qy = x[8], qz = x[9];
        const double pr = x[10], qr = x[11], rr = x[12];
        const double w1 = x[13], w2 = x[14], w3 = x[15], w4 = x[16];
        double s1, s2, s3, s4, thrust, om, r13, r23, r33;
        /* stage 1 */
        s1 = w1 * w1; s2 = w2 * w2; s3 = w3 * w3; s4 = w4 * w4;
        thrust = b0 * s1 + b1 * s2 + b2 * s3 + b3 * s4;
        om = gs0 * w1 + gs1 * w2 + gs2 * w3 + gs3 * w4;
        r13 = 2.0 * (qx * qz + qw * qy);
        r23 = 2.0 * (qy * qz - qw * qx);
        r33 = 1.0 - 2.0 * (qx * qx + qy * qy);
        const double an1 = (-thrust * r13 + fx - dr * vn) * im;
        const double ae1 = (-thrust * r23 + fy - dr * ve) * im;
        const double ad1 = (-thrust * r33 + fz - dr * vd) * im + g;
        const double dw1 = 0.5 * (-qx * pr - qy * qr - qz * rr);
        const double dx1 = 0.5 * (qw * pr + qy * rr - qz * qr);
        const double dy1 = 0.5 * (qw * qr + qz * pr - qx * rr);
        const double dz1 = 0.5 * (qw * rr + qx * qr - qy * pr);
        const double dp1 = (iyy_izz * qr * rr + (rk0 * s1 + rk1 * s2 + rk2 * s3 + rk3 * s4) - ir * qr * om) * inv_ixx;
        const double dq1 = (izz_ixx * pr * rr + (pk0 * s1 + pk1 * s2 + pk2 * s3 + pk3 * s4) + ir * pr * om) * inv_iyy;
        const double dr1 = (ixx_iyy * pr * qr + (yk0 * s1 + yk1 * s2 + yk2 * s3 + yk3 * s4)) * inv_izz;
        const double m11 = (c0 - w1) * it, m21 = (c1 - w2) * it;
        const double m31 = (c2 - w3) * it, m41 = (c3 - w4) * it;
        /* stage 2 */
        const double vn2 = vn + hh * an1, ve2 = ve + hh * ae1, vd2 = vd + hh * ad1;
        const double qw2 = qw + hh * dw1, qx2 = qx + hh * dx1;
        const double qy2 = qy + hh * dy1, qz2 = qz + hh * dz1;
        const double pr2 = pr + hh * dp1, qr2 = qr + hh * dq1, rr2 = rr + hh * dr1;
        const double w12 = w1 + hh * m11, w22 = w2 + hh * m21;
        const double w32 = w3 + hh * m31, w42 = w4 + hh * m41;
        s1 = w12 * w12; s2 = w22 * w22; s3 = w32 * w32; s4 = w42 * w42;
        thrust = b0 * s1 + b1 * s2 + b2 * s3 + b3 * s4;
        om = gs0 * w12 + gs1 * w22 + gs2 * w32 + gs3 * w42;
        r13 = 2.0 * (qx2 * qz2 + qw2 * qy2);
        r23 = 2.0 * (qy2 * qz2 - qw2 * qx2);
        r33 = 1.0 - 2.0 * (qx2 * qx2 + qy2 * qy2);
        const double an2 = (-thrust * r13 + fx - dr * vn2) * im;
        const double ae2 = (-thrust * r23 + fy - dr * ve2) * im;
        const double ad2 = (-thrust * r33 + fz - dr * vd2) * im + g;
        const double dw2 = 0.5 * (-qx2 * pr2 - qy2 * qr2 - qz2 * rr2);
        const double dx2 = 0.5 * (qw2 * pr2 + qy2 * rr2 - qz2 * qr2);
        const double dy2 = 0.5 * (qw2 * qr2 + qz2 * pr2 - qx2 * rr2);
        const double dz2 = 0.5 * (qw2 * rr2 + qx2 * qr2 - qy2 * pr2);
        const double dp2 = (iyy_izz * qr2 * rr2 + (rk0 * s1 + rk1 * s2 + rk2 * s3 + rk3 * s4) - ir * qr2 * om) * inv_ixx;
        const double dq2 = (izz_ixx * pr2 * rr2 + (pk0 * s1 + pk1 * s2 + pk2 * s3 + pk3 * s4) + ir * pr2 * om) * inv_iyy;
        const double dr2 = (ixx_iyy * pr2 * qr2 + (yk0 * s1 + yk1 * s2 + yk2 * s3 + yk3 * s4)) * inv_izz;
        const double m12 = (c0 - w12) * it, m22 = (c1 - w22) * it;
        const double m32 = (c2 - w32) * it, m42 = (c3 - w42) * it;
        /* stage 3 */
        const double vn3 = vn + hh * an2, ve3 = ve + hh * ae2, vd3 = vd + hh * ad2;
        const double qw3 = qw + hh * dw2, qx3 = qx + hh * dx2;
        const double qy3 = qy + hh * dy2, qz3 = qz + hh * dz2;
        const double pr3 = pr + hh * dp2, qr3 = qr + hh * dq2, rr3 = rr + hh * dr2;
        const double w13 = w1 + hh * m12, w23 = w2 + hh * m22;
        const double w33 = w3 + hh * m32, w43 = w4 + hh * m42;
        s1 = w13 * w13; s2 = w23 * w23; s3 = w33 * w33; s4 = w43 * w43;
        thrust = b0 * s1 + b1 * s2 + b2 * s3 + b3 * s4;
        om = gs0 * w13 + gs1 * w23 + gs2 * w33 + gs3 * w43;
        r13 = 2.0 * (qx3 * qz3 + qw3 * qy3);
        r23 = 2.0 * (qy3 * qz3 - qw3 * qx3);
        r33 = 1.0 - 2.0 * (qx3 * qx3 + qy3 * qy3);
        const double an3 = (-thrust * r13 + fx - dr * vn3) * im;
        const double ae3 = (-thrust * r23 + fy - dr * ve3) * im;
        const double ad3 = (-thrust * r33 + fz - dr * vd3) * im + g;
        const double dw3 = 0.5 * (-qx3 * pr3 - qy3 * qr3 - qz3 * rr3);
        const double dx3 = 0.5 * (qw3 * pr3 + qy3 * rr3 - qz3 * qr3);
        const double dy3 = 0.5 * (qw3 * qr3 + qz3 * pr3 - qx3 * rr3);
        const double dz3 = 0.5 * (qw3 * rr3 + qx3 * qr3 - qy3 * pr3);
        const double dp3 = (iyy_izz * qr3 * rr3 + (rk0 * s1 + rk1 * s2 + rk2 * s3 + rk3 * s4) - ir * qr3 * om) * inv_ixx;
        const double dq3 = (izz_ixx * pr3 * rr3 + (pk0 * s1 + pk1 * s2 + pk2 * s3 + pk3 * s4) + ir * pr3 * om) * inv_iyy;
        const double dr3 = (ixx_iyy * pr3 * qr3 + (yk0 * s1 + yk1 * s2 + yk2 * s3 + yk3 * s4)) * inv_izz;
        const double m13 = (c0 - w13) * it, m23 = (c1 - w23) * it;
        const double m33 = (c2 - w33) * it, m43 = (c3 - w43) * it;
        /* stage 4 */
        const double vn4 = vn + h * an3, ve4 = ve + h * ae3, vd4 = vd + h * ad3;
        const double qw4 = qw + h * dw3, qx4 = qx + h * dx3;
        const double qy4 = qy + h * dy3, qz4 = qz + h * dz3;
        const double pr4 = pr + h * dp3, qr4 = qr + h * dq3, rr4 = rr + h * dr3;
        const double w14 = w1 + h * m13, w24 = w2 + h * m23;
        const double w34 = w3 + h * m33, w44 = w4 + h * m43;
        s1 = w14 * w14; s2 = w24 * w24; s3 = w34 * w34; s4 = w44 * w44;
        thrust = b0 * s1 + b1 * s2 + b2 * s3 + b3 * s4;
        om = gs0 * w14 + gs1 * w24 + gs2 * w34 + gs3 * w44;
        r13 = 2.0 * (qx4 * qz4 + qw4 * qy4);
        r23 = 2.0 * (qy4 * qz4 - qw4 * qx4);
        r33 = 1.0 - 2.0 * (qx4 * qx4 + qy4 * qy4);
        const double an4 = (-thrust * r13 + fx - dr * vn4) * im;
        const double ae4 = (-thrust * r23 + fy - dr * ve4) * im;
        const double ad4 = (-thrust * r33 + fz - dr * vd4) * im + g;
        const double dw4 = 0.5 * (-qx4 * pr4 - qy4 * qr4 - qz4 * rr4);
        const double dx4 = 0.5 * (qw4 * pr4 + qy4 * rr4 - qz4 * qr4);
        const double dy4 = 0.5 * (qw4 * qr4 + qz4 * pr4 - qx4 * rr4);
        const double dz4 = 0.5 * (qw4 * rr4 + qx4 * qr4 - qy4 * pr4);
        const double dp4 = (iyy_izz * qr4 * rr4 + (rk0 * s1 + rk1 * s2 + rk2 * s3 + rk3 * s4) - ir * qr4 * om) * inv_ixx;
        const double dq4 = (izz_ixx * pr4 * rr4 + (pk0 * s1 + pk1 * s2 + pk2 * s3 + pk3 * s4) + ir * pr4 * om) * inv_iyy;
        const double dr4 = (ixx_iyy * pr4 * qr4 + (yk0 * s1 + yk1 * s2 + yk2 * s3 + yk3 * s4)) * inv_izz;
        const double m14 = (c0 - w14) * it, m24 = (c1 - w24) * it;
        const double m34 = (c2 - w34) * it, m44 = (c3 - w44) * it;
        qw = qw + h6 * (dw1 + 2.0 * (dw2 + dw3) + dw4);
        qx = qx + h6 * (dx1 + 2.0 * (dx2 + dx3) + dx4);
        qy = qy + h6 * (dy1 + 2.0 * (dy2 + dy3) + dy4);
        qz = qz + h6 * (dz1 + 2.0 * (dz2 + dz3) + dz4);
        const double nq = 1.0 / sqrt(qw * qw + qx * qx + qy * qy + qz * qz);
        x[0] = pn + h6 * (vn + 2.0 * (vn2 + vn3) + vn4);
        x[1] = pe + h6 * (ve + 2.0 * (ve2 + ve3) + ve4);
        x[2] = pd + h6 * (vd + 2.0 * (vd2 + vd3) + vd4);
        x[3] = vn + h6 * (an1 + 2.0 * (an2 + an3) + an4);
        x[4] = ve + h6 * (ae1 + 2.0 * (ae2 + ae3) + ae4);
        x[5] = vd + h6 * (ad1 + 2.0 * (ad2 + ad3) + ad4);
        x[6] = qw * nq; x[7] = qx * nq; x[8] = qy * nq; x[9] = qz * nq;
        x[10] = pr + h6 * (dp1 + 2.0 * (dp2 + dp3) + dp4);
        x[11] = qr + h6 * (dq1 + 2.0 * (dq2 + dq3) + dq4);
        x[12] = rr + h6 * (dr1 + 2.0 * (dr2 + dr3) + dr4);
        x[13] = w1 + h6 * (m11 + 2.0 * (m12 + m13) + m14);
        x[14] = w2 + h6 * (m21 + 2.0 * (m22 + m23) + m24);
        x[15] = w3 + h6 * (m31 + 2.0 * (m32 + m33) + m34);
        x[16] = w4 + h6 * (m41 + 2.0 * (m42 + m43) + m44);
        accel[0] = an1; accel[1] = ae1; accel[2] = ad1;
        done++;
        if (x[2] >= 0.0)
            break;
    }
    return done;
}
