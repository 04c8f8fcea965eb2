/* Fused per-pair derotation + masked EMD + integration: libc and libm only. See derot.h. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "derot.h"

#define LANES 8

/* On x86-64 with GCC and glibc (ifunc) the hot loops are also compiled for AVX2 and picked at
 * load time (the same IEEE operations in the same order, so the same results); elsewhere C99. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__GLIBC__) && !defined(HT_NO_CLONES)
#define HT_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define HT_CLONES
#endif

/* With GCC or Clang on x86-64 the bilinear gather also has an AVX2 form (hardware gathers; the
 * same float32 operations in the same order), chosen at run time; elsewhere plain C99. */
#if (defined(__GNUC__) || defined(__clang__)) && defined(__x86_64__) && !defined(HT_NO_CLONES)
#define HT_AVX2_GATHER 1
#include <immintrin.h>
#else
#define HT_AVX2_GATHER 0
#endif

#define TINY 1e-10 /* as halteres.flow.integrate._TINY */

/* ---- the trajectory ------------------------------------------------------------------------ */

/* Largest k with time_s[k] <= t, clipped to [0, n - 2] (Trajectory.at's searchsorted); `guess`
 * is tried first (row times mostly increase). */
static size_t interval(const ht_trajectory *tr, double t, size_t guess) {
    const double *x = tr->time_s;
    const size_t last = tr->n - 2;
    if (guess <= last && x[guess] <= t && (guess == last || t < x[guess + 1])) return guess;
    if (guess < last && x[guess + 1] <= t && (guess + 1 == last || t < x[guess + 2])) return guess + 1;
    if (t < x[1]) return 0;
    size_t lo = 1, hi = tr->n - 1; /* x[lo] <= t; answer in [lo, hi) or beyond */
    if (t >= x[last]) return last;
    while (hi - lo > 1) {
        size_t mid = lo + (hi - lo) / 2;
        if (x[mid] <= t) lo = mid; else hi = mid;
    }
    return lo;
}

/* Piecewise polynomial (K coefficients, scipy PPoly layout (K, n - 1, 3)) on interval i at offset dx. */
static void ppoly3(const double *c, size_t K, size_t nint, size_t i, double dx, double out[3]) {
    for (int a = 0; a < 3; ++a) {
        double v = c[i * 3 + (size_t)a];
        for (size_t m = 1; m < K; ++m) v = v * dx + c[(m * nint + i) * 3 + (size_t)a];
        out[a] = v;
    }
}

static void quat_matrix(double x, double y, double z, double w, double R[9]) {
    const double nrm = sqrt(x * x + y * y + z * z + w * w);
    x /= nrm; y /= nrm; z /= nrm; w /= nrm;
    R[0] = 1 - 2 * (y * y + z * z); R[1] = 2 * (x * y - z * w);     R[2] = 2 * (x * z + y * w);
    R[3] = 2 * (x * y + z * w);     R[4] = 1 - 2 * (x * x + z * z); R[5] = 2 * (y * z - x * w);
    R[6] = 2 * (x * z - y * w);     R[7] = 2 * (y * z + x * w);     R[8] = 1 - 2 * (x * x + y * y);
}

/* R(t): the knot's quaternion times one Magnus step (two Gauss-Legendre nodes), as Trajectory.at. */
static void magnus(const double *rate_c, size_t nint, size_t k, double h, double th[3]);
static void rotvec_quat(const double th[3], double q[4]);
static void quat_mul(const double a[4], const double b[4], double out[4]);

static void orientation(const ht_trajectory *tr, double t, size_t *guess, double R[9]) {
    const size_t k = interval(tr, t, *guess);
    *guess = k;
    double th[3], step[4], q[4];
    magnus(tr->rate_c, tr->n - 1, k, t - tr->time_s[k], th);
    rotvec_quat(th, step);
    quat_mul(tr->quat + 4 * k, step, q);
    quat_matrix(q[0], q[1], q[2], q[3], R);
}

/* Rotation vector theta to the quaternion (x, y, z, w); small angles by the series scipy uses. */
static void rotvec_quat(const double th[3], double q[4]) {
    const double ang2 = th[0] * th[0] + th[1] * th[1] + th[2] * th[2], ang = sqrt(ang2);
    if (ang <= 1e-3) { /* scipy's series for the sine; the cosine's to double precision (x^8 < 1e-26) */
        const double scale = 0.5 - ang2 / 48.0 + ang2 * ang2 / 3840.0, h2 = 0.25 * ang2;
        q[0] = th[0] * scale; q[1] = th[1] * scale; q[2] = th[2] * scale;
        q[3] = 1.0 - h2 / 2.0 + h2 * h2 / 24.0 - h2 * h2 * h2 / 720.0;
        return;
    }
    const double scale = sin(0.5 * ang) / ang;
    q[0] = th[0] * scale; q[1] = th[1] * scale; q[2] = th[2] * scale; q[3] = cos(0.5 * ang);
}

/* Hamilton product a * b of scalar-last quaternions, into out (may alias neither). */
static void quat_mul(const double a[4], const double b[4], double out[4]) {
    out[0] = a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1];
    out[1] = a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0];
    out[2] = a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3];
    out[3] = a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2];
}

/* One Magnus step's rotation vector over interval k of the rate spline, to offset h. */
static void magnus(const double *rate_c, size_t nint, size_t k, double h, double th[3]) {
    const double s3 = sqrt(3.0), c1 = 0.5 - s3 / 6.0, c2 = 0.5 + s3 / 6.0;
    double w1[3], w2[3];
    ppoly3(rate_c, 4, nint, k, c1 * h, w1);
    ppoly3(rate_c, 4, nint, k, c2 * h, w2);
    const double cr[3] = {w1[1] * w2[2] - w1[2] * w2[1], w1[2] * w2[0] - w1[0] * w2[2], w1[0] * w2[1] - w1[1] * w2[0]};
    for (int a = 0; a < 3; ++a) th[a] = 0.5 * h * (w1[a] + w2[a]) + (s3 / 12.0) * h * h * cr[a];
}

int ht_traj_build(size_t n, const double *x, const double *w, double *quat, double *rate_c, double *angle_c) {
    if (n < 4) return -2;
    const size_t m = n - 1;
    double *work = malloc(sizeof(double) * 6 * n);
    if (!work) return -1;
    double *dx = work, *lo = dx + n, *di = lo + n, *up = di + n, *b = up + n, *sl = b + n;
    for (size_t i = 0; i < m; ++i) dx[i] = x[i + 1] - x[i];
    const double d0 = x[2] - x[0], d1 = x[n - 1] - x[n - 3];
    /* the tridiagonal system for the knot slopes: not-a-knot at both ends (scipy's CubicSpline) */
    lo[0] = 0; di[0] = dx[1]; up[0] = d0;
    for (size_t i = 1; i + 1 < n; ++i) { lo[i] = dx[i]; di[i] = 2 * (dx[i - 1] + dx[i]); up[i] = dx[i - 1]; }
    lo[n - 1] = d1; di[n - 1] = dx[m - 2]; up[n - 1] = 0;
    for (size_t i = 1; i < n; ++i) { /* elimination, shared by the three axes */
        lo[i] /= di[i - 1];
        di[i] -= lo[i] * up[i - 1];
    }
    for (size_t a = 0; a < 3; ++a) {
        for (size_t i = 0; i < m; ++i) sl[i] = (w[3 * (i + 1) + a] - w[3 * i + a]) / dx[i];
        b[0] = ((dx[0] + 2 * d0) * dx[1] * sl[0] + dx[0] * dx[0] * sl[1]) / d0;
        for (size_t i = 1; i + 1 < n; ++i) b[i] = 3 * (dx[i] * sl[i - 1] + dx[i - 1] * sl[i]);
        b[n - 1] = (dx[m - 1] * dx[m - 1] * sl[m - 2] + (2 * d1 + dx[m - 1]) * dx[m - 2] * sl[m - 1]) / d1;
        for (size_t i = 1; i < n; ++i) b[i] -= lo[i] * b[i - 1];
        b[n - 1] /= di[n - 1];
        for (size_t i = n - 1; i-- > 0;) b[i] = (b[i] - up[i] * b[i + 1]) / di[i];
        double acc = 0; /* the antiderivative's constant: continuous, 0 at x[0] */
        for (size_t i = 0; i < m; ++i) {
            const double t = (b[i] + b[i + 1] - 2 * sl[i]) / dx[i];
            const double c0 = t / dx[i], c1 = (sl[i] - b[i]) / dx[i] - t, c2 = b[i], c3 = w[3 * i + a];
            rate_c[(0 * m + i) * 3 + a] = c0; rate_c[(1 * m + i) * 3 + a] = c1;
            rate_c[(2 * m + i) * 3 + a] = c2; rate_c[(3 * m + i) * 3 + a] = c3;
            angle_c[(0 * m + i) * 3 + a] = c0 / 4; angle_c[(1 * m + i) * 3 + a] = c1 / 3;
            angle_c[(2 * m + i) * 3 + a] = c2 / 2; angle_c[(3 * m + i) * 3 + a] = c3;
            angle_c[(4 * m + i) * 3 + a] = acc;
            const double h = dx[i];
            acc += (((c0 / 4 * h + c1 / 3) * h + c2 / 2) * h + c3) * h;
        }
    }
    free(work);
    /* orientations at the knots: one Magnus step per interval, composed in order */
    quat[0] = 0; quat[1] = 0; quat[2] = 0; quat[3] = 1;
    for (size_t k = 0; k < m; ++k) {
        double th[3], step[4], q[4];
        magnus(rate_c, m, k, x[k + 1] - x[k], th);
        rotvec_quat(th, step);
        quat_mul(quat + 4 * k, step, q);
        const double nrm = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        for (int c = 0; c < 4; ++c) quat[4 * (k + 1) + (size_t)c] = q[c] / nrm;
    }
    return 0;
}

void ht_traj_matrices(const ht_trajectory *traj, const double *t, size_t m, double *R) {
    size_t guess = 0;
    for (size_t i = 0; i < m; ++i) orientation(traj, t[i], &guess, R + 9 * i);
}

static void angle(const ht_trajectory *tr, double t, size_t *guess, double out[3]) {
    const size_t k = interval(tr, t, *guess);
    *guess = k;
    ppoly3(tr->angle_c, 5, tr->n - 1, k, t - tr->time_s[k], out);
}

/* ---- the warp ------------------------------------------------------------------------------ */

/* Per-row buffers of the warp: each row is done in three passes, the first two free of branches
 * and calls so that the compiler vectorises them, the third the bilinear gather. */
typedef struct {
    const ht_camera *cam;
    size_t W, H;
    int uniform;                 /* sensor rows evenly spaced: the row index is one multiply */
    int float_rows;              /* ... from row 0 by a power of two: exact in float32 too */
    double s0, sN, inv_pitch;    /* first and last sensor row, 1 / their mean spacing */
    float clo, chi, slo, shi;    /* validity bounds on the column and sensor row, float32 */
    double *slope;               /* (H - 1,) 1 / (s[j + 1] - s[j]), as np.interp */
    float *ray_y;                /* (W,) reference ray's y component per column (float32, as numpy) */
    float *ray_z;                /* (H,) its z component per kept row */
    double *xcol;                /* (W,) angular column position (thesis), rad */
    double *cb, *sb;             /* (W,) one row's clipped column and sensor row */
    float *okb, *fcb, *frb;      /* (W,) its validity (0 or 1) and bilinear weights */
    int *idx;                    /* (W,) offset of each sample's top-left pixel */
    float *q00;                  /* (4, W) the four neighbours of each sample */
    int avx2;                    /* the CPU has AVX2 (and HT_AVX2_GATHER) */
} geometry;

/* Kept-row index of sensor row x in [s0, sN]: np.interp(x, sensor_rows, arange(H)). */
static double row_index(const geometry *g, double x) {
    const double *s = g->cam->sensor_rows;
    const size_t H = g->H;
    if (x >= g->sN) return (double)(H - 1);
    double q = (x - g->s0) * g->inv_pitch;
    size_t j = q > 0 ? (size_t)q : 0;
    if (j > H - 2) j = H - 2;
    while (j > 0 && s[j] > x) --j;
    while (j < H - 2 && s[j + 1] <= x) ++j;
    return g->slope[j] * (x - s[j]) + (double)j;
}

/* Largest float32 f with (double)f <= x (up = 0), or smallest with (double)f >= x (up = 1). */
static float float_bound(double x, int up) {
    float f = (float)x;
    if (up && (double)f < x) f = nextafterf(f, INFINITY);
    if (!up && (double)f > x) f = nextafterf(f, -INFINITY);
    return f;
}

/* Passes 2 and 3: bilinear samples of img at the row's clipped positions (cb, sb), 0 where invalid.
 * Weights as numpy: float32(c - floor(c)) of the double position. */
HT_CLONES static void prepare_row(const geometry *g) {
    const size_t W = g->W;
    const int wm2 = (int)W - 2, hm2 = (int)g->H - 2;
    const double *restrict cb = g->cb, *restrict sb = g->sb;
    int *restrict idx = g->idx;
    float *restrict fcb = g->fcb, *restrict frb = g->frb;
    if (g->uniform) {
        const double s0 = g->s0, ip = g->inv_pitch;
        for (size_t i = 0; i < W; ++i) { /* vectorised */
            const double c = cb[i], r = (sb[i] - s0) * ip;
            int c0 = (int)c, r0 = (int)r;
            c0 = c0 > wm2 ? wm2 : c0;
            r0 = r0 > hm2 ? hm2 : r0;
            fcb[i] = (float)(c - (double)c0);
            frb[i] = (float)(r - (double)r0);
            idx[i] = r0 * (int)W + c0;
        }
    } else {
        for (size_t i = 0; i < W; ++i) {
            const double c = cb[i], r = row_index(g, sb[i]);
            int c0 = (int)c, r0 = (int)r;
            c0 = c0 > wm2 ? wm2 : c0;
            r0 = r0 > hm2 ? hm2 : r0;
            fcb[i] = (float)(c - (double)c0);
            frb[i] = (float)(r - (double)r0);
            idx[i] = r0 * (int)W + c0;
        }
    }
}

/* Pass 3: the bilinear gather of one row at the prepared offsets and weights; 0 where invalid.
 * The loads are split from the arithmetic so that the blend vectorises. */
HT_CLONES static void gather_row_c(const geometry *g, const float *restrict img, float *restrict o, float *restrict vo,
                                   size_t i0) {
    const size_t W = g->W;
    const int *restrict idx = g->idx;
    const float *restrict fcb = g->fcb, *restrict frb = g->frb, *restrict okb = g->okb;
    float *restrict q00 = g->q00, *restrict q01 = q00 + W, *restrict q10 = q01 + W, *restrict q11 = q10 + W;
    for (size_t i = i0; i < W; ++i) {
        const float *p = img + idx[i];
        q00[i] = p[0]; q01[i] = p[1]; q10[i] = p[W]; q11[i] = p[W + 1];
    }
    for (size_t i = i0; i < W; ++i) {
        const float fc = fcb[i], fr = frb[i];
        const float top = q00[i] * (1 - fc) + q01[i] * fc;
        const float bot = q10[i] * (1 - fc) + q11[i] * fc;
        const float v = top * (1 - fr) + bot * fr;
        o[i] = okb[i] != 0 ? v : 0.0f;
        vo[i] = okb[i];
    }
}

#if HT_AVX2_GATHER
__attribute__((target("avx2"))) static void gather_row_avx2(const geometry *g, const float *img, float *o, float *vo) {
    const size_t W = g->W;
    const __m256 one = _mm256_set1_ps(1.0f), zero = _mm256_setzero_ps();
    size_t i = 0;
    for (; i + 8 <= W; i += 8) {
        const __m256i id = _mm256_loadu_si256((const __m256i *)(const void *)(g->idx + i));
        const __m256 p00 = _mm256_i32gather_ps(img, id, 4), p01 = _mm256_i32gather_ps(img + 1, id, 4);
        const __m256 p10 = _mm256_i32gather_ps(img + W, id, 4), p11 = _mm256_i32gather_ps(img + W + 1, id, 4);
        const __m256 fc = _mm256_loadu_ps(g->fcb + i), fr = _mm256_loadu_ps(g->frb + i), ok = _mm256_loadu_ps(g->okb + i);
        const __m256 ic = _mm256_sub_ps(one, fc), ir = _mm256_sub_ps(one, fr);
        const __m256 top = _mm256_add_ps(_mm256_mul_ps(p00, ic), _mm256_mul_ps(p01, fc));
        const __m256 bot = _mm256_add_ps(_mm256_mul_ps(p10, ic), _mm256_mul_ps(p11, fc));
        const __m256 v = _mm256_add_ps(_mm256_mul_ps(top, ir), _mm256_mul_ps(bot, fr));
        _mm256_storeu_ps(o + i, _mm256_and_ps(v, _mm256_cmp_ps(ok, zero, _CMP_NEQ_OQ)));
        _mm256_storeu_ps(vo + i, ok);
    }
    gather_row_c(g, img, o, vo, i);
}
#endif

static void gather_row(const geometry *g, const float *img, float *o, float *vo) {
#if HT_AVX2_GATHER
    if (g->avx2) {
        gather_row_avx2(g, img, o, vo);
        return;
    }
#endif
    gather_row_c(g, img, o, vo, 0);
}

/* Frame img (mask msk or NULL) into the reference, exact method: row matrices Rrow (H, 9) and
 * the reference Rref (9). The ray and projection in float32 in numpy's order (warp_rows). */
HT_CLONES static void warp_exact(const geometry *g, const float *img, const unsigned char *msk, int covered,
                       const double *Rrow, const double *Rref, float *out, float *valid) {
    const size_t W = g->W, H = g->H;
    const float cxf = (float)g->cam->cx, cyf = (float)g->cam->cy;
    const float ifx = (float)g->cam->ifov_x, ify = (float)g->cam->ifov_y, wm1 = (float)(W - 1);
    const float clo = g->clo, chi = g->chi, slo = g->slo, shi = g->shi;
    const double s0 = g->s0, sN = g->sN;
    const float sNf = (float)g->sN, ipf = (float)g->inv_pitch;
    const int wm2 = (int)W - 2, hm2 = (int)H - 2;
    double *restrict cb = g->cb, *restrict sb = g->sb;
    float *restrict okb = g->okb, *restrict fcb = g->fcb, *restrict frb = g->frb;
    int *restrict idx = g->idx;
    const float *restrict ray_y = g->ray_y;
    for (size_t j = 0; j < H; ++j) {
        const double *A = Rrow + 9 * j;
        float M[9];
        for (int i = 0; i < 3; ++i)
            for (int k = 0; k < 3; ++k)
                M[3 * i + k] = (float)(A[i] * Rref[k] + A[3 + i] * Rref[3 + k] + A[6 + i] * Rref[6 + k]);
        const float rz = g->ray_z[j];
        const float m0 = M[0], m1 = M[1], m2 = M[2] * rz, m3 = M[3], m4 = M[4], m5 = M[5] * rz;
        const float m6 = M[6], m7 = M[7], m8 = M[8] * rz;
        const unsigned char *mo = msk ? msk + j * W : NULL;
        const float row_ok = covered ? 1.0f : 0.0f;
        for (size_t i = 0; i < W; ++i) { /* pass 1: positions and validity (vectorised) */
            const float ry = ray_y[i];
            const float dx = (m0 + m1 * ry) + m2, dy = (m3 + m4 * ry) + m5, dz = (m6 + m7 * ry) + m8;
            const int front = dx > 1e-12f;
            const float xs = front ? dx : 1.0f;
            const float c = cxf - dy / xs / ifx, sr = cyf - dz / xs / ify;
            const int ok = front & (c >= clo) & (c <= chi) & (sr >= slo) & (sr <= shi);
            okb[i] = ok ? row_ok : 0.0f;
            const float cc0 = c < 0 ? 0.0f : c;
            fcb[i] = cc0 > wm1 ? wm1 : cc0; /* clipped column and raw sensor row, for pass 2 */
            frb[i] = sr;
        }
        if (g->float_rows) {
            for (size_t i = 0; i < W; ++i) { /* pass 2 in float32: numpy's double numbers exactly */
                const float cc = fcb[i], ss0 = frb[i] < 0 ? 0.0f : frb[i], r = (ss0 > sNf ? sNf : ss0) * ipf;
                int c0 = (int)cc, r0 = (int)r;
                c0 = c0 > wm2 ? wm2 : c0;
                r0 = r0 > hm2 ? hm2 : r0;
                fcb[i] = cc - (float)c0;
                frb[i] = r - (float)r0;
                idx[i] = r0 * (int)W + c0;
            }
        } else {
            for (size_t i = 0; i < W; ++i) {
                cb[i] = (double)fcb[i];
                const double ss = (double)frb[i] < s0 ? s0 : (double)frb[i]; /* numpy clips in double */
                sb[i] = ss > sN ? sN : ss;
            }
            prepare_row(g);
        }
        if (mo)
            for (size_t i = 0; i < W; ++i) okb[i] = mo[i] ? okb[i] : 0.0f;
        gather_row(g, img, out + j * W, valid + j * W);
    }
}

/* Thesis method: per-row angles ang (H, 3) minus the reference angle aref (3); double, as numpy. */
HT_CLONES static void warp_thesis(const geometry *g, const float *img, const unsigned char *msk, int covered,
                        const double *ang, const double *aref, float *out, float *valid) {
    const size_t W = g->W, H = g->H;
    const double cx = g->cam->cx, cy = g->cam->cy, ifx = g->cam->ifov_x, ify = g->cam->ifov_y;
    const double clo = -1e-9, chi = (double)(W - 1) + 1e-9, slo = g->s0 - 1e-9, shi = g->sN + 1e-9;
    const double wm1 = (double)(W - 1), s0 = g->s0, sN = g->sN;
    const double *s = g->cam->sensor_rows, *xcol = g->xcol;
    double *restrict cb = g->cb, *restrict sb = g->sb;
    float *restrict okb = g->okb;
    for (size_t j = 0; j < H; ++j) {
        const double roll = ang[3 * j] - aref[0], pitch = ang[3 * j + 1] - aref[1], yaw = ang[3 * j + 2] - aref[2];
        const double cr = cos(roll), sn = sin(roll), y = (s[j] - cy) * ify;
        const unsigned char *mo = msk ? msk + j * W : NULL;
        const float row_ok = covered ? 1.0f : 0.0f;
        for (size_t i = 0; i < W; ++i) {
            const double x = xcol[i];
            /* numpy: (cr x + sn y) + yaw and (-sn x + cr y) - pitch */
            const double xs = cr * x + sn * y + yaw, ys = -sn * x + cr * y - pitch;
            const double c = cx + xs / ifx, sr = cy + ys / ify;
            const int ok = (c >= clo) & (c <= chi) & (sr >= slo) & (sr <= shi);
            okb[i] = ok ? row_ok : 0.0f;
            const double cc = c < 0 ? 0.0 : c;
            cb[i] = cc > wm1 ? wm1 : cc;
            const double ss = sr < s0 ? s0 : sr;
            sb[i] = ss > sN ? sN : ss;
        }
        prepare_row(g);
        if (mo)
            for (size_t i = 0; i < W; ++i) okb[i] = mo[i] ? okb[i] : 0.0f;
        gather_row(g, img, out + j * W, valid + j * W);
    }
}

/* ---- EMD and integration ------------------------------------------------------------------- */

/* Masked EMD of warped frames a, b (validity va, vb) summed as L2 / plain; field written if asked. */
HT_CLONES static void emd_sums(size_t W, size_t H, const float *restrict a, const float *restrict b,
                               const float *restrict va, const float *restrict vb, float *restrict m,
                               float *restrict field, double out[6]) {
    const size_t n = H * W;
    for (size_t q = 0; q < n; ++q) m[q] = va[q] * vb[q];
    double su = 0, sv = 0, qu = 0, qv = 0, nu = 0, nv = 0;
    for (size_t j = 0; j + 1 < H; ++j) {
        const float *r0 = a + j * W, *r1 = b + j * W, *d0 = r0 + W, *d1 = r1 + W;
        const float *m0 = m + j * W, *md = m0 + W;
        float lsu[LANES] = {0}, lsv[LANES] = {0}, lqu[LANES] = {0}, lqv[LANES] = {0};
        float lnu[LANES] = {0}, lnv[LANES] = {0};
        size_t i = 0;
        for (; i + LANES < W; i += LANES) {
            for (int l = 0; l < LANES; ++l) {
                const size_t k = i + (size_t)l;
                const float mu = m0[k] * m0[k + 1], mv = m0[k] * md[k];
                const float uu = (r1[k + 1] * r0[k] - r1[k] * r0[k + 1]) * mu;
                const float vv = (d1[k] * r0[k] - r1[k] * d0[k]) * mv;
                lsu[l] += uu; lsv[l] += vv; lqu[l] += uu * uu; lqv[l] += vv * vv; lnu[l] += mu; lnv[l] += mv;
            }
        }
        for (; i + 1 < W; ++i) {
            const float mu = m0[i] * m0[i + 1], mv = m0[i] * md[i];
            const float uu = (r1[i + 1] * r0[i] - r1[i] * r0[i + 1]) * mu;
            const float vv = (d1[i] * r0[i] - r1[i] * d0[i]) * mv;
            lsu[0] += uu; lsv[0] += vv; lqu[0] += uu * uu; lqv[0] += vv * vv; lnu[0] += mu; lnv[0] += mv;
        }
        for (int l = 0; l < LANES; ++l) {
            su += lsu[l]; sv += lsv[l]; qu += lqu[l]; qv += lqv[l]; nu += lnu[l]; nv += lnv[l];
        }
        if (field) {
            float *fo = field + j * (W - 1) * 2;
            for (size_t k = 0; k + 1 < W; ++k) {
                fo[2 * k] = m0[k] * m0[k + 1] > 0 ? r1[k + 1] * r0[k] - r1[k] * r0[k + 1] : NAN;
                fo[2 * k + 1] = m0[k] * md[k] > 0 ? d1[k] * r0[k] - r1[k] * d0[k] : NAN;
            }
        }
    }
    out[0] = su; out[1] = sv; out[2] = qu; out[3] = qv; out[4] = nu; out[5] = nv;
}

/* Five-point slope of row/column line x (stride st, length len) at position k (0 within 2 of an end). */
static inline double slope5(const float *x, size_t st, size_t len, size_t k) {
    if (k < 2 || k + 2 >= len) return 0.0;
    return (8 * ((double)x[(k + 1) * st] - (double)x[(k - 1) * st]) - ((double)x[(k + 2) * st] - (double)x[(k - 2) * st])) / 12;
}

/* Contrast-normalised integration (halteres.flow.integrate, normalize="contrast") of one pair.
 * m: both-valid map as float (from emd_sums); ok, wx, wy: (H, W) byte workspaces. */
static void contrast(size_t W, size_t H, const float *a, const float *b, const float *m, unsigned char *ok,
                     unsigned char *wx, unsigned char *wy, double *u_px, double *v_px) {
    /* pixels read by a finite entry */
    memset(ok, 0, H * W);
    for (size_t j = 0; j + 1 < H; ++j)
        for (size_t i = 0; i + 1 < W; ++i) {
            const size_t q = j * W + i;
            if (m[q] > 0 && m[q + 1] > 0) ok[q] = ok[q + 1] = 1;
            if (m[q] > 0 && m[q + W] > 0) ok[q] = ok[q + W] = 1;
        }
    /* room for the five-point slope: two valid neighbours each side along the axis */
    for (size_t j = 0; j < H; ++j)
        for (size_t i = 0; i < W; ++i) {
            const size_t q = j * W + i;
            wx[q] = (unsigned char)(i >= 2 && i + 2 < W && ok[q - 2] && ok[q - 1] && ok[q] && ok[q + 1] && ok[q + 2]);
            wy[q] = (unsigned char)(j >= 2 && j + 2 < H && ok[q - 2 * W] && ok[q - W] && ok[q] && ok[q + W] &&
                                    ok[q + 2 * W]);
        }
    double tu = 0, tv = 0, ru0 = 0, ru1 = 0, eu0 = 0, eu1 = 0, rv0 = 0, rv1 = 0, ev0 = 0, ev1 = 0;
    for (size_t j = 0; j + 1 < H; ++j)
        for (size_t i = 0; i + 1 < W; ++i) {
            const size_t q = j * W + i;
            if (m[q] > 0 && m[q + 1] > 0 && wx[q] && wx[q + 1]) {
                tu += (double)(b[q + 1] * a[q] - b[q] * a[q + 1]);
                const float *la = a + j * W, *lb = b + j * W;
                const double A0 = la[i], A1 = la[i + 1], B0 = lb[i], B1 = lb[i + 1];
                ru0 += slope5(la, 1, W, i) * A1 - slope5(la, 1, W, i + 1) * A0;
                ru1 += slope5(lb, 1, W, i) * B1 - slope5(lb, 1, W, i + 1) * B0;
                eu0 += A0 * A0 + A1 * A1;
                eu1 += B0 * B0 + B1 * B1;
            }
            if (m[q] > 0 && m[q + W] > 0 && wy[q] && wy[q + W]) {
                tv += (double)(b[q + W] * a[q] - b[q] * a[q + W]);
                const float *la = a + i, *lb = b + i;
                const double A0 = a[q], A1 = a[q + W], B0 = b[q], B1 = b[q + W];
                rv0 += slope5(la, W, H, j) * A1 - slope5(la, W, H, j + 1) * A0;
                rv1 += slope5(lb, W, H, j) * B1 - slope5(lb, W, H, j + 1) * B0;
                ev0 += A0 * A0 + A1 * A1;
                ev1 += B0 * B0 + B1 * B1;
            }
        }
    *u_px = (ru0 > TINY * eu0 && ru1 > TINY * eu1) ? tu / sqrt(ru0 * ru1) : NAN;
    *v_px = (rv0 > TINY * ev0 && rv1 > TINY * ev1) ? tv / sqrt(rv0 * rv1) : NAN;
}

/* ---- the driver ---------------------------------------------------------------------------- */

/* Per-row rotation (exact: H x 9 matrices) or angles (thesis: H x 3) of frame f. */
static void frame_rows(const ht_trajectory *tr, const double *rt, size_t H, int method, double *dst) {
    size_t guess = 0;
    for (size_t j = 0; j < H; ++j) {
        if (method == HT_EXACT) orientation(tr, rt[j], &guess, dst + 9 * j);
        else angle(tr, rt[j], &guess, dst + 3 * j);
    }
}

int ht_derot_pairs_f32(const ht_camera *cam, const ht_trajectory *traj, const float *frames,
                       const unsigned char *mask, const unsigned char *covered, const double *row_time_s,
                       size_t p0, size_t p1, int method, int normalize,
                       double *u_int, double *v_int, float *field) {
    const size_t W = cam->width, H = cam->height, n = W * H;
    if (W < 2 || H < 2 || traj->n < 2 || (method != HT_EXACT && method != HT_THESIS) ||
        normalize < HT_NORM_L2 || normalize > HT_NORM_CONTRAST)
        return -2;
    if (p1 <= p0) return 0;
    const size_t per_row = method == HT_EXACT ? 9 : 3;
    /* one block: doubles (row tables, slopes, columns), then floats (two frames, their validity,
     * the both-valid map, the rays, three row buffers), then three byte maps */
    const size_t nd = H + 2 * H * per_row + 9 + 3 * W, nf = 5 * n + 8 * W + H;
    unsigned char *blk = malloc(nd * sizeof(double) + nf * sizeof(float) + W * sizeof(int) + 3 * n);
    if (!blk) return -1;
    double *slope = (double *)blk;
    double *rows_a = slope + H, *rows_b = rows_a + H * per_row, *ref = rows_b + H * per_row, *xcol = ref + 9;
    double *cb = xcol + W, *sb = cb + W;
    float *fa = (float *)(sb + W), *fb = fa + n, *va = fb + n, *vb = va + n, *m = vb + n;
    float *ray_y = m + n, *ray_z = ray_y + W, *okb = ray_z + H, *fcb = okb + W, *frb = fcb + W;
    float *q00 = frb + W;
    int *idx = (int *)(q00 + 4 * W);
    unsigned char *ok = (unsigned char *)(idx + W), *wx = ok + n, *wy = wx + n;

    const double *s = cam->sensor_rows;
    geometry g;
    int expo;
    g.cam = cam; g.W = W; g.H = H;
    g.s0 = s[0]; g.sN = s[H - 1]; g.inv_pitch = (double)(H - 1) / (g.sN - g.s0);
    g.uniform = 1;
    for (size_t j = 0; j < H; ++j) /* evenly spaced: the linear map hits every kept row exactly */
        if ((s[j] - g.s0) * g.inv_pitch != (double)j) g.uniform = 0;
    g.float_rows = g.uniform && g.s0 == 0.0 && (double)(float)g.sN == g.sN && frexp(g.inv_pitch, &expo) == 0.5;
    /* numpy compares float32 columns with float32(bound) and float32 rows with double bounds */
    g.clo = (float)-1e-9; g.chi = (float)((double)(W - 1) + 1e-9);
    g.slo = float_bound(g.s0 - 1e-9, 1); g.shi = float_bound(g.sN + 1e-9, 0);
    g.slope = slope; g.ray_y = ray_y; g.ray_z = ray_z; g.xcol = xcol; g.cb = cb; g.sb = sb;
    g.fcb = fcb; g.frb = frb; g.okb = okb; g.idx = idx; g.q00 = q00;
#if HT_AVX2_GATHER
    g.avx2 = __builtin_cpu_supports("avx2");
#else
    g.avx2 = 0;
#endif
    for (size_t j = 0; j + 1 < H; ++j) slope[j] = 1.0 / (s[j + 1] - s[j]);
    for (size_t i = 0; i < W; ++i) ray_y[i] = (float)(-((double)i - cam->cx) * cam->ifov_x);
    for (size_t i = 0; i < W; ++i) xcol[i] = ((double)i - cam->cx) * cam->ifov_x;
    for (size_t j = 0; j < H; ++j) ray_z[j] = (float)(-(s[j] - cam->cy) * cam->ifov_y);

    frame_rows(traj, row_time_s + p0 * H, H, method, rows_b); /* becomes frame p0's rows below */
    for (size_t p = p0; p < p1; ++p) {
        double *tmp = rows_a; rows_a = rows_b; rows_b = tmp;  /* frame p's rows from the last pair */
        frame_rows(traj, row_time_s + (p + 1) * H, H, method, rows_b);
        const double *rt = row_time_s + p * H;
        double tref = 0;
        for (size_t j = 0; j < H; ++j) tref += rt[j];
        tref /= (double)H;
        size_t guess = 0;
        const float *img0 = frames + p * n, *img1 = img0 + n;
        const unsigned char *m0 = mask ? mask + p * n : NULL, *m1 = mask ? m0 + n : NULL;
        if (method == HT_EXACT) {
            orientation(traj, tref, &guess, ref);
            warp_exact(&g, img0, m0, covered[p], rows_a, ref, fa, va);
            warp_exact(&g, img1, m1, covered[p + 1], rows_b, ref, fb, vb);
        } else {
            angle(traj, tref, &guess, ref);
            warp_thesis(&g, img0, m0, covered[p], rows_a, ref, fa, va);
            warp_thesis(&g, img1, m1, covered[p + 1], rows_b, ref, fb, vb);
        }
        double sums[6];
        emd_sums(W, H, fa, fb, va, vb, m, field ? field + (p - p0) * (H - 1) * (W - 1) * 2 : NULL, sums);
        const size_t o = p - p0;
        if (normalize == HT_NORM_NONE) { /* NaN: no valid entry (halteres.integrate) */
            u_int[o] = sums[4] > 0 ? sums[0] : NAN;
            v_int[o] = sums[5] > 0 ? sums[1] : NAN;
        } else if (normalize == HT_NORM_L2) { /* 0 for valid zeros */
            u_int[o] = sums[4] > 0 ? (sums[2] > 0 ? sums[0] / sqrt(sums[2]) : 0.0) : NAN;
            v_int[o] = sums[5] > 0 ? (sums[3] > 0 ? sums[1] / sqrt(sums[3]) : 0.0) : NAN;
        } else {
            contrast(W, H, fa, fb, m, ok, wx, wy, u_int + o, v_int + o);
        }
    }
    free(blk);
    return 0;
}
