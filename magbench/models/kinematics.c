/* The time-offset fit's residual (magbench/analysis/streams.py, stream_offset) on quaternion
   arrays, fused: the recorded attitudes shifted by tau, S_i = q_j exp(omega_j (t_i + tau - t_j)),
   and the rotation vectors of F_i^-1 Q S_i, as kinematics.py's quat_multiply, quat_from_rotvec
   and quat_to_rotvec compute them (~30 numpy calls a residual). Built and loaded as
   full_model.c (magbench/models/kernels.py). Quaternions (n, 4), scalar last; rad, s. */
#include <math.h>
#include <string.h>

/* o = p q (the rotation p after q) */
static void qmul(const double *p, const double *q, double *o)
{
    const double px = p[0], py = p[1], pz = p[2], pw = p[3], qx = q[0], qy = q[1], qz = q[2], qw = q[3];
    o[0] = (pw * qx + qw * px) + (py * qz - pz * qy);
    o[1] = (pw * qy + qw * py) + (pz * qx - px * qz);
    o[2] = (pw * qz + qw * pz) + (px * qy - py * qx);
    o[3] = pw * qw - ((px * qx + py * qy) + pz * qz);
}

/* The unit quaternion of the rotation vector phi (rad): [sin(a/2) phi / a, cos(a/2)], the series
   of sin(a/2)/a below a = 1e-3 (kinematics.quat_from_rotvec). */
static void qexp(const double *phi, double *o)
{
    const double a = sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]), a2 = a * a;
    const double k = a < 1e-3 ? 0.5 - a2 / 48 + a2 * a2 / 3840 : sin(0.5 * a) / a;
    o[0] = k * phi[0];
    o[1] = k * phi[1];
    o[2] = k * phi[2];
    o[3] = cos(0.5 * a);
}

/* S (n, 4): q[j_i] exp(omega[j_i] (tq_i - tk[j_i])), q (m, 4) the recorded attitudes at the knots
   tk (m,), omega (m - 1, 3) rad/s their intervals' body rates; and K (4, 4) = sum_i P_i P_i^T,
   P_i = F_i S_i^-1 (the matrix whose top eigenvector is the mean of the P_i, Rotation.mean). */
int kin_shifted(int n, const double *q, const double *omega, const double *tk, const long long *j,
                const double *tq, const double *F, double *S, double *K)
{
    memset(K, 0, 16 * sizeof(double));
    for (int i = 0; i < n; i++) {
        const long long jj = j[i];
        const double dt = tq[i] - tk[jj];
        const double phi[3] = {omega[3 * jj] * dt, omega[3 * jj + 1] * dt, omega[3 * jj + 2] * dt};
        double e[4], Si_inv[4], P[4];
        qexp(phi, e);
        qmul(q + 4 * jj, e, S + 4 * i);
        Si_inv[0] = -S[4 * i]; Si_inv[1] = -S[4 * i + 1]; Si_inv[2] = -S[4 * i + 2]; Si_inv[3] = S[4 * i + 3];
        qmul(F + 4 * i, Si_inv, P);
        for (int a = 0; a < 4; a++)
            for (int b = 0; b < 4; b++) K[4 * a + b] += P[a] * P[b];
    }
    return 0;
}

/* r (n, 3) rad: the rotation vectors of F_i^-1 Q S_i, angle in [0, pi], the series of
   a / sin(a/2) below a = 1e-3 (kinematics.quat_to_rotvec); zero where gap_i. */
int kin_residual(int n, const double *F, const double *Q, const double *S, const unsigned char *gap, double *r)
{
    for (int i = 0; i < n; i++) {
        double *ri = r + 3 * i;
        if (gap[i]) {
            ri[0] = ri[1] = ri[2] = 0.0;
            continue;
        }
        const double Fi[4] = {-F[4 * i], -F[4 * i + 1], -F[4 * i + 2], F[4 * i + 3]};
        double x[4], y[4];
        qmul(Fi, Q, x);
        qmul(x, S + 4 * i, y);
        const double sgn = y[3] < 0 ? -1.0 : 1.0;
        const double v0 = sgn * y[0], v1 = sgn * y[1], v2 = sgn * y[2];
        const double nv = sqrt(v0 * v0 + v1 * v1 + v2 * v2);
        const double a = 2 * atan2(nv, fabs(y[3])), a2 = a * a;
        const double k = a < 1e-3 ? 2 + a2 / 12 + 7 * a2 * a2 / 2880 : a / sin(0.5 * a);
        ri[0] = k * v0;
        ri[1] = k * v1;
        ri[2] = k * v2;
    }
    return 0;
}
