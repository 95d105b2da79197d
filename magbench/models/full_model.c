/* The full measurement model's per-sample pieces (magbench/models/full_model.py), fused: one pass
   over blocks of S samples computes what evaluate_pieces and the attitude part of normal_equations
   compute with ~150 numpy calls a chunk. Built at first use by magbench/models/kernels.py with the
   system's C compiler and called through ctypes; without a compiler magbench uses the numpy code.
   Arrays are C-contiguous float64 (nT, m, rad as in full_model.py); components are stored
   component-first over the block ([component][S]) so that the compiler vectorises across samples.

   Monomials of the sensor's world offset x = R_i p_k: M[0] = 1, M[j] = M[parent[j]] x[axis[j]]
   (full_model._monomials, all degrees in one list of nm). The world field B = sum_m M[m] Bc[m]
   (Bc[0] = b0). The field columns of the world design: Dw[w][c] = sum_m M[m] Dd[m][w][c], nonzero
   for c in c0[m] .. c1[m] - 1 (Dd[0] holds b0's tangent columns). The world gradient at the sensor:
   grad[w][v] = sum_{m < nmg} M[m] Gc[m][3 w + v]. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define S 32 /* samples per block: the block's work arrays stay in the L1/L2 cache */

/* The sensors' world offsets R_i p_k and their monomials, for the block's ns samples. */
static void monomials(int ns, int nm, const int *parent, const int *axis, const double *Rs,
                      const double *p, double *M)
{
    double r[3][S];
    for (int w = 0; w < 3; w++)
        for (int s = 0; s < ns; s++)
            r[w][s] = Rs[(3 * w) * S + s] * p[0] + Rs[(3 * w + 1) * S + s] * p[1] + Rs[(3 * w + 2) * S + s] * p[2];
    for (int s = 0; s < ns; s++) M[s] = 1.0;
    for (int j = 1; j < nm; j++) {
        const double *mp = M + parent[j] * S, *ra = r[axis[j]];
        double *mj = M + j * S;
        for (int s = 0; s < ns; s++) mj[s] = mp[s] * ra[s];
    }
}

/* u = R^T B, B = sum_m M_m Bc[m] (world field at the sensor, nT). */
static void body_field(int ns, int nm, const double *M, const double *Bc, const double *Rs, double *u)
{
    double B[3][S];
    for (int w = 0; w < 3; w++) {
        for (int s = 0; s < ns; s++) B[w][s] = 0.0;
        for (int m = 0; m < nm; m++) {
            const double c = Bc[3 * m + w], *mm = M + m * S;
            for (int s = 0; s < ns; s++) B[w][s] += c * mm[s];
        }
    }
    for (int b = 0; b < 3; b++)
        for (int s = 0; s < ns; s++)
            u[b * S + s] = B[0][s] * Rs[b * S + s] + B[1][s] * Rs[(3 + b) * S + s] + B[2][s] * Rs[(6 + b) * S + s];
}

static void gather_R(int i0, int ns, const double *R, double *Rs)
{
    for (int s = 0; s < ns; s++)
        for (int j = 0; j < 9; j++) Rs[j * S + s] = R[9 * (i0 + s) + j];
}

/* Readings m (n, K, 3) nT of the model: A_k R_i^T B(R_i p_k) + o_k; u (n, K, 3) if not NULL.
   Returns 0, or 1 when out of memory (as fm_linearise). */
int fm_model(int n, int K, int nm, const int *parent, const int *axis, const double *Bc, const double *A,
              const double *o, const double *R, const double *P, double *m_out, double *u_out)
{
    double Rs[9 * S], u[3 * S];
    double *M = malloc(sizeof(double) * nm * S);
    if (!M) return 1;
    for (int i0 = 0; i0 < n; i0 += S) {
        const int ns = n - i0 < S ? n - i0 : S;
        gather_R(i0, ns, R, Rs);
        for (int k = 0; k < K; k++) {
            monomials(ns, nm, parent, axis, Rs, P + 3 * k, M);
            body_field(ns, nm, M, Bc, Rs, u);
            const double *Ak = A + 9 * k;
            for (int s = 0; s < ns; s++) {
                double *mo = m_out + 3 * ((size_t)(i0 + s) * K + k);
                for (int a = 0; a < 3; a++)
                    mo[a] = Ak[3 * a] * u[s] + Ak[3 * a + 1] * u[S + s] + Ak[3 * a + 2] * u[2 * S + s] + o[3 * k + a];
                if (u_out)
                    for (int b = 0; b < 3; b++) u_out[3 * ((size_t)(i0 + s) * K + k) + b] = u[b * S + s];
            }
        }
    }
    free(M);
    return 0;
}

/* The linearisation's per-sample pieces (full_model.evaluate_pieces and the attitude part of
   normal_equations): u (n, K, 3), F (n, K, 3, nF), L (n, K, 3, 3), Hll (n, 3, 3), Hlg (n, 3, ng),
   gl (n, 3). Dd (nm, 3, nF): the design per monomial, nonzero in columns c0[m] .. c1[m]; Gc (nmg, 9):
   the world gradient per monomial of degree < order. hold_first: sample 0's L is zero. */
int fm_linearise(int n, int K, int nm, const int *parent, const int *axis, const double *Bc, int nF,
                  const double *Dd, const int *c0, const int *c1, int nmg, const double *Gc, const double *A,
                  const double *R, const double *P, const double *r, int hold_first, double *u_out,
                  double *F_out, double *L_out, double *Hll_out, double *Hlg_out, double *gl_out)
{
    const int io0 = 9 * K, f0 = 12 * K, ng = f0 + nF;
    double Rs[9 * S], u[3 * S], AR[9][S], G[9][S], T[9][S], Gb[9][S], X[9][S], L[9][S];
    double Hll[6][S], gl[3][S], rr[3][S];
    double *M = malloc(sizeof(double) * (nm * S + 3 * nF * S + 3 * nF * S + 3 * nF * S));
    if (!M) return 1;
    double *Dw = M + nm * S, *F = Dw + 3 * nF * S, *HF = F + 3 * nF * S;
    for (int i0 = 0; i0 < n; i0 += S) {
        const int ns = n - i0 < S ? n - i0 : S;
        gather_R(i0, ns, R, Rs);
        memset(Hll, 0, sizeof Hll);
        memset(gl, 0, sizeof gl);
        memset(HF, 0, sizeof(double) * 3 * nF * S);
        for (int k = 0; k < K; k++) {
            const double *p = P + 3 * k, *Ak = A + 9 * k;
            monomials(ns, nm, parent, axis, Rs, p, M);
            body_field(ns, nm, M, Bc, Rs, u);
            /* world design Dw[w][c] = sum_m M_m Dd[m][w][c] */
            memset(Dw, 0, sizeof(double) * 3 * nF * S);
            for (int m = 0; m < nm; m++) {
                const double *mm = M + m * S;
                for (int w = 0; w < 3; w++)
                    for (int c = c0[m]; c < c1[m]; c++) {
                        const double d = Dd[(m * 3 + w) * nF + c];
                        double *dw = Dw + (w * nF + c) * S;
                        for (int s = 0; s < ns; s++) dw[s] += d * mm[s];
                    }
            }
            /* AR = A_k R_i^T, F = AR Dw */
            for (int a = 0; a < 3; a++)
                for (int w = 0; w < 3; w++)
                    for (int s = 0; s < ns; s++)
                        AR[3 * a + w][s] = Ak[3 * a] * Rs[3 * w * S + s] + Ak[3 * a + 1] * Rs[(3 * w + 1) * S + s]
                                           + Ak[3 * a + 2] * Rs[(3 * w + 2) * S + s];
            for (int a = 0; a < 3; a++)
                for (int c = 0; c < nF; c++) {
                    double *f = F + (a * nF + c) * S;
                    const double *d0 = Dw + c * S, *d1 = Dw + (nF + c) * S, *d2 = Dw + (2 * nF + c) * S;
                    for (int s = 0; s < ns; s++) f[s] = AR[3 * a][s] * d0[s] + AR[3 * a + 1][s] * d1[s] + AR[3 * a + 2][s] * d2[s];
                }
            /* world gradient at the sensor, then R^T grad R */
            for (int j = 0; j < 9; j++) {
                for (int s = 0; s < ns; s++) G[j][s] = 0.0;
                for (int m = 0; m < nmg; m++) {
                    const double c = Gc[9 * m + j], *mm = M + m * S;
                    for (int s = 0; s < ns; s++) G[j][s] += c * mm[s];
                }
            }
            for (int w = 0; w < 3; w++)
                for (int b = 0; b < 3; b++)
                    for (int s = 0; s < ns; s++)
                        T[3 * w + b][s] = G[3 * w][s] * Rs[b * S + s] + G[3 * w + 1][s] * Rs[(3 + b) * S + s]
                                          + G[3 * w + 2][s] * Rs[(6 + b) * S + s];
            for (int a = 0; a < 3; a++)
                for (int b = 0; b < 3; b++)
                    for (int s = 0; s < ns; s++)
                        Gb[3 * a + b][s] = Rs[a * S + s] * T[b][s] + Rs[(3 + a) * S + s] * T[3 + b][s]
                                           + Rs[(6 + a) * S + s] * T[6 + b][s];
            /* X = [u]x - Gb [p]x (row a: -(Gb[a] x p)), L = A_k X */
            for (int a = 0; a < 3; a++)
                for (int s = 0; s < ns; s++) {
                    X[3 * a][s] = -(Gb[3 * a + 1][s] * p[2] - Gb[3 * a + 2][s] * p[1]);
                    X[3 * a + 1][s] = -(Gb[3 * a + 2][s] * p[0] - Gb[3 * a][s] * p[2]);
                    X[3 * a + 2][s] = -(Gb[3 * a][s] * p[1] - Gb[3 * a + 1][s] * p[0]);
                }
            for (int s = 0; s < ns; s++) {
                X[1][s] -= u[2 * S + s]; X[2][s] += u[S + s];
                X[3][s] += u[2 * S + s]; X[5][s] -= u[s];
                X[6][s] -= u[S + s]; X[7][s] += u[s];
            }
            for (int a = 0; a < 3; a++)
                for (int l = 0; l < 3; l++)
                    for (int s = 0; s < ns; s++)
                        L[3 * a + l][s] = Ak[3 * a] * X[l][s] + Ak[3 * a + 1] * X[3 + l][s] + Ak[3 * a + 2] * X[6 + l][s];
            if (hold_first && i0 == 0)
                for (int j = 0; j < 9; j++) L[j][0] = 0.0;
            /* the attitude blocks: Hll = sum L^T L, gl = sum L^T r, Hlg's field columns sum L^T F */
            for (int a = 0; a < 3; a++)
                for (int s = 0; s < ns; s++) rr[a][s] = r[3 * ((size_t)(i0 + s) * K + k) + a];
            for (int a = 0; a < 3; a++) {
                for (int s = 0; s < ns; s++) {
                    const double l0 = L[3 * a][s], l1 = L[3 * a + 1][s], l2 = L[3 * a + 2][s];
                    Hll[0][s] += l0 * l0; Hll[1][s] += l0 * l1; Hll[2][s] += l0 * l2;
                    Hll[3][s] += l1 * l1; Hll[4][s] += l1 * l2; Hll[5][s] += l2 * l2;
                    gl[0][s] += l0 * rr[a][s]; gl[1][s] += l1 * rr[a][s]; gl[2][s] += l2 * rr[a][s];
                }
                for (int l = 0; l < 3; l++)
                    for (int c = 0; c < nF; c++) {
                        double *h = HF + (l * nF + c) * S;
                        const double *f = F + (a * nF + c) * S, *la = L[3 * a + l];
                        for (int s = 0; s < ns; s++) h[s] += la[s] * f[s];
                    }
            }
            /* per-sample outputs of sensor k */
            for (int s = 0; s < ns; s++) {
                const size_t ik = (size_t)(i0 + s) * K + k;
                for (int b = 0; b < 3; b++) u_out[3 * ik + b] = u[b * S + s];
                for (int j = 0; j < 9; j++) L_out[9 * ik + j] = L[j][s];
                double *fo = F_out + 3 * nF * ik;
                for (int j = 0; j < 3 * nF; j++) fo[j] = F[j * S + s];
                double *hg = Hlg_out + (size_t)(i0 + s) * 3 * ng;
                for (int l = 0; l < 3; l++) {
                    double *row = hg + l * ng;
                    for (int a = 0; a < 3; a++) {
                        const double la = L[3 * a + l][s];
                        for (int b = 0; b < 3; b++) row[9 * k + 3 * a + b] = la * u[b * S + s];
                        row[io0 + 3 * k + a] = la;
                    }
                }
            }
        }
        for (int s = 0; s < ns; s++) {
            const size_t i = (size_t)(i0 + s);
            double *h = Hll_out + 9 * i;
            h[0] = Hll[0][s]; h[1] = h[3] = Hll[1][s]; h[2] = h[6] = Hll[2][s];
            h[4] = Hll[3][s]; h[5] = h[7] = Hll[4][s]; h[8] = Hll[5][s];
            for (int l = 0; l < 3; l++) gl_out[3 * i + l] = gl[l][s];
            double *hg = Hlg_out + i * 3 * ng;
            for (int l = 0; l < 3; l++)
                for (int c = 0; c < nF; c++) hg[l * ng + f0 + c] = HF[(l * nF + c) * S + s];
        }
    }
    free(M);
    return 0;
}

/* Jg^T w of readings-shaped w (n, K, 3) nT without the Jacobian (full_model.transpose_readings):
   gA (K, 3, 3) = sum_i w_ik u_ik^T (A_k's columns, row-major), go (K, 3) = sum_i w_ik, and
   MV (nm, 3) = sum_ik M_ik (R_i A_k^T w_ik) (the world pull-back on the monomials, from which the
   field columns follow as D^T MV). u (n, K, 3) nT, the body-frame fields. Returns 0, or 1 when out
   of memory. */
int fm_transpose(int n, int K, int nm, const int *parent, const int *axis, const double *A, const double *R,
                 const double *P, const double *u, const double *w, double *gA, double *go, double *MV)
{
    double Rs[9 * S], ws[3][S], us[3][S], v[3][S], bw[3][S];
    double *M = malloc(sizeof(double) * nm * S);
    if (!M) return 1;
    memset(gA, 0, sizeof(double) * 9 * K);
    memset(go, 0, sizeof(double) * 3 * K);
    memset(MV, 0, sizeof(double) * 3 * nm);
    for (int i0 = 0; i0 < n; i0 += S) {
        const int ns = n - i0 < S ? n - i0 : S;
        gather_R(i0, ns, R, Rs);
        for (int k = 0; k < K; k++) {
            const double *Ak = A + 9 * k;
            monomials(ns, nm, parent, axis, Rs, P + 3 * k, M);
            for (int s = 0; s < ns; s++) {
                const size_t ik = (size_t)(i0 + s) * K + k;
                for (int a = 0; a < 3; a++) {
                    ws[a][s] = w[3 * ik + a];
                    us[a][s] = u[3 * ik + a];
                }
            }
            for (int a = 0; a < 3; a++) {
                double sw = 0.0;
                for (int s = 0; s < ns; s++) sw += ws[a][s];
                go[3 * k + a] += sw;
                for (int b = 0; b < 3; b++) {
                    double acc = 0.0;
                    for (int s = 0; s < ns; s++) acc += ws[a][s] * us[b][s];
                    gA[9 * k + 3 * a + b] += acc;
                }
            }
            for (int b = 0; b < 3; b++) /* A_k^T w: body frame */
                for (int s = 0; s < ns; s++)
                    bw[b][s] = Ak[b] * ws[0][s] + Ak[3 + b] * ws[1][s] + Ak[6 + b] * ws[2][s];
            for (int c = 0; c < 3; c++) /* R_i (A_k^T w): world */
                for (int s = 0; s < ns; s++)
                    v[c][s] = Rs[3 * c * S + s] * bw[0][s] + Rs[(3 * c + 1) * S + s] * bw[1][s]
                              + Rs[(3 * c + 2) * S + s] * bw[2][s];
            for (int m = 0; m < nm; m++) {
                const double *mm = M + m * S;
                for (int c = 0; c < 3; c++) {
                    double acc = 0.0;
                    for (int s = 0; s < ns; s++) acc += mm[s] * v[c][s];
                    MV[3 * m + c] += acc;
                }
            }
        }
    }
    free(M);
    return 0;
}

/* out_i = R_i exp([phi_i]x) (n, 3, 3): each attitude turned by its body-side rotation vector phi_i
   (rad), through the unit quaternion [sin(a/2) phi/a, cos(a/2)] (the series of sin(a/2)/a below
   a = 1e-3, as kinematics.quat_from_rotvec) and its matrix (as scipy's Rotation.as_matrix). */
int fm_turn(int n, const double *R, const double *phi, double *out)
{
    for (int i = 0; i < n; i++) {
        const double *p = phi + 3 * i, *Ri = R + 9 * i;
        const double a = sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]), a2 = a * a;
        const double k = a < 1e-3 ? 0.5 - a2 / 48 + a2 * a2 / 3840 : sin(0.5 * a) / a;
        const double x = k * p[0], y = k * p[1], z = k * p[2], w = cos(0.5 * a);
        const double T[9] = {x * x - y * y - z * z + w * w, 2 * (x * y - z * w), 2 * (x * z + y * w),
                             2 * (x * y + z * w), -x * x + y * y - z * z + w * w, 2 * (y * z - x * w),
                             2 * (x * z - y * w), 2 * (y * z + x * w), -x * x - y * y + z * z + w * w};
        double *o = out + 9 * i;
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++)
                o[3 * r + c] = Ri[3 * r] * T[c] + Ri[3 * r + 1] * T[3 + c] + Ri[3 * r + 2] * T[6 + c];
    }
    return 0;
}

/* The damped attitude blocks' Schur pieces (ml_joint's schur_terms for lam > 0): per sample
   M = Hll + lam diag(D) (Hll (n, 3, 3), D (n, 3)), the inverse Ci of its Cholesky factor (lower
   triangular, Ci^T Ci = M^-1; closed form, as block_lm.cholesky_inverse3), inv = M^-1 (n, 3, 3),
   W = Ci Hlg (n, 3, ng) and c = Ci gl (n, 3). Returns 0, or 2 when a block is not positive
   definite. */
int fm_schur(int n, int ng, const double *Hll, const double *Hlg, const double *gl, const double *D, double lam,
             double *inv, double *W, double *c)
{
    for (int i = 0; i < n; i++) {
        const double *m = Hll + 9 * i, *d = D + 3 * i;
        const double c00 = sqrt(m[0] + lam * d[0]);
        const double c10 = m[3] / c00, c20 = m[6] / c00;
        const double c11 = sqrt(m[4] + lam * d[1] - c10 * c10);
        const double c21 = (m[7] - c20 * c10) / c11;
        const double c22 = sqrt(m[8] + lam * d[2] - c20 * c20 - c21 * c21);
        if (!(c00 > 0) || !(c11 > 0) || !(c22 > 0) || !isfinite(c22)) return 2;
        const double i00 = 1.0 / c00, i11 = 1.0 / c11, i22 = 1.0 / c22;
        const double i10 = -c10 * i00 * i11, i21 = -c21 * i11 * i22, i20 = -(c20 * i00 + c21 * i10) * i22;
        double *v = inv + 9 * i;
        v[0] = i00 * i00 + i10 * i10 + i20 * i20;
        v[1] = v[3] = i10 * i11 + i20 * i21;
        v[2] = v[6] = i20 * i22;
        v[4] = i11 * i11 + i21 * i21;
        v[5] = v[7] = i21 * i22;
        v[8] = i22 * i22;
        const double *h0 = Hlg + (size_t)i * 3 * ng, *h1 = h0 + ng, *h2 = h1 + ng;
        double *w0 = W + (size_t)i * 3 * ng, *w1 = w0 + ng, *w2 = w1 + ng;
        for (int j = 0; j < ng; j++) {
            w0[j] = i00 * h0[j];
            w1[j] = i10 * h0[j] + i11 * h1[j];
            w2[j] = i20 * h0[j] + i21 * h1[j] + i22 * h2[j];
        }
        const double *g = gl + 3 * i;
        c[3 * i] = i00 * g[0];
        c[3 * i + 1] = i10 * g[0] + i11 * g[1];
        c[3 * i + 2] = i20 * g[0] + i21 * g[1] + i22 * g[2];
    }
    return 0;
}
