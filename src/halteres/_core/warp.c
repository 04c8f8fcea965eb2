/* The per-row warps of the fused kernel: libc and libm only. See warp.h and derot.h. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "warp.h"
#include "simd.h"
#if HT_AVX2_GATHER
#include <immintrin.h>
#endif


/* Inlined into each caller, the AVX2 clones included: a call from AVX code into this function's
 * SSE form stalled on the register-state switch (the rolling-shutter pass ran 60x slower). */
#if defined(__GNUC__)
#define HT_INLINE static inline __attribute__((always_inline))
#else
#define HT_INLINE static inline
#endif

/* Kept-row index of sensor row x in [s0, sN]: np.interp(x, sensor_rows, arange(H)). */
HT_INLINE double row_index(const geometry *g, double x) {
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

/* Passes 2 and 3: samples of img at the row's clipped positions (cb, sb), 0 where invalid.
 * Weights as numpy: float32(c - floor(c)) of the double position. */
HT_CLONES static void prepare_row(const geometry *g) {
    const size_t W = g->W;
    const int wm2 = (int)W - 2, hm2 = (int)g->H - 2;
    const double *restrict cb = g->cb, *restrict sb = g->sb;
    int *restrict idx = g->idx, *restrict c0b = g->c0b, *restrict r0b = g->r0b;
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
            c0b[i] = c0;
            r0b[i] = r0;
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
            c0b[i] = c0;
            r0b[i] = r0;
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
        const __m256 fc = _mm256_loadu_ps(g->fcb + i), fr = _mm256_loadu_ps(g->frb + i);
        const __m256 ok = _mm256_loadu_ps(g->okb + i);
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

/* Pass 3, cubic: the 4 x 4 pixels about each prepared top-left pixel, each row's four taps summed
 * in order, then the rows'; a tap past the frame's edge continues its slope (2 p[0] - p[1], as
 * halteres.rowwarp._sample); 0 where invalid. One sample at a time (cubic_sample), or eight with
 * AVX2 gathers where all eight lie inside. The weights are rowwarp._keys's, in its order. */
HT_INLINE void keys(float f, float w[4]) {
    const float f2 = f * f, f3 = f2 * f;
    w[0] = 0.5f * ((2.0f * f2 - f3) - f);
    w[1] = 0.5f * ((3.0f * f3 - 5.0f * f2) + 2.0f);
    w[2] = 0.5f * ((4.0f * f2 - 3.0f * f3) + f);
    w[3] = 0.5f * (f3 - f2);
}

HT_INLINE float cubic_sample(const geometry *g, const float *img, size_t i) {
    const size_t W = g->W;
    const int w = (int)W, wm1 = w - 1, hm1 = (int)g->H - 1;
    const int c0 = g->c0b[i], r0 = g->r0b[i];
    float wc[4], wr[4], h[4];
    keys(g->fcb[i], wc);
    keys(g->frb[i], wr);
    if (c0 >= 1 && c0 <= w - 3 && r0 >= 1 && r0 <= hm1 - 2) { /* inside: no tap past an edge */
        const float *p = img + (size_t)(r0 - 1) * W + (size_t)(c0 - 1);
        for (int k = 0; k < 4; ++k, p += W) h[k] = ((wc[0] * p[0] + wc[1] * p[1]) + wc[2] * p[2]) + wc[3] * p[3];
    } else {
        int c[4];
        for (int k = 0; k < 4; ++k) {
            const int q = c0 + k - 1;
            c[k] = q < 0 ? 0 : (q > wm1 ? wm1 : q);
        }
        for (int k = 0; k < 4; ++k) {
            const int r = r0 + k - 1;
            const float *p = img + (size_t)(r < 0 ? 0 : (r > hm1 ? hm1 : r)) * W;
            float q[4] = {p[c[0]], p[c[1]], p[c[2]], p[c[3]]};
            if (c0 == 0) q[0] = 2.0f * q[1] - q[2];
            if (c0 == w - 2) q[3] = 2.0f * q[2] - q[1];
            h[k] = ((wc[0] * q[0] + wc[1] * q[1]) + wc[2] * q[2]) + wc[3] * q[3];
        }
        if (r0 == 0) h[0] = 2.0f * h[1] - h[2];
        if (r0 == hm1 - 1) h[3] = 2.0f * h[2] - h[1];
    }
    return ((wr[0] * h[0] + wr[1] * h[1]) + wr[2] * h[2]) + wr[3] * h[3];
}

static void gather_row_cubic_c(const geometry *g, const float *img, float *o, float *vo, size_t i0) {
    for (size_t i = i0; i < g->W; ++i) {
        const float v = cubic_sample(g, img, i);
        o[i] = g->okb[i] != 0 ? v : 0.0f;
        vo[i] = g->okb[i];
    }
}

#if HT_AVX2_GATHER
/* keys() on eight fractions: the same float32 operations in the same order. */
__attribute__((target("avx2"))) static inline void keys8(__m256 f, __m256 w[4]) {
    const __m256 half = _mm256_set1_ps(0.5f), two = _mm256_set1_ps(2.0f), three = _mm256_set1_ps(3.0f);
    const __m256 four = _mm256_set1_ps(4.0f), five = _mm256_set1_ps(5.0f);
    const __m256 f2 = _mm256_mul_ps(f, f), f3 = _mm256_mul_ps(f2, f);
    w[0] = _mm256_mul_ps(half, _mm256_sub_ps(_mm256_sub_ps(_mm256_mul_ps(two, f2), f3), f));
    w[1] = _mm256_mul_ps(half, _mm256_add_ps(_mm256_sub_ps(_mm256_mul_ps(three, f3), _mm256_mul_ps(five, f2)), two));
    w[2] = _mm256_mul_ps(half, _mm256_add_ps(_mm256_sub_ps(_mm256_mul_ps(four, f2), _mm256_mul_ps(three, f3)), f));
    w[3] = _mm256_mul_ps(half, _mm256_sub_ps(f3, f2));
}

__attribute__((target("avx2"))) static void gather_row_cubic_avx2(const geometry *g, const float *img, float *o,
                                                                  float *vo) {
    const size_t W = g->W;
    const __m256i zero_i = _mm256_setzero_si256(), w_i = _mm256_set1_epi32((int)W);
    const __m256i c_hi = _mm256_set1_epi32((int)W - 2), r_hi = _mm256_set1_epi32((int)g->H - 2);
    const __m256i one_i = _mm256_set1_epi32(1);
    const __m256 zero = _mm256_setzero_ps();
    size_t i = 0;
    for (; i + 8 <= W; i += 8) {
        const __m256i c0 = _mm256_loadu_si256((const __m256i *)(const void *)(g->c0b + i));
        const __m256i r0 = _mm256_loadu_si256((const __m256i *)(const void *)(g->r0b + i));
        const __m256i inside = _mm256_and_si256(
            _mm256_and_si256(_mm256_cmpgt_epi32(c0, zero_i), _mm256_cmpgt_epi32(c_hi, c0)),
            _mm256_and_si256(_mm256_cmpgt_epi32(r0, zero_i), _mm256_cmpgt_epi32(r_hi, r0)));
        if (_mm256_movemask_epi8(inside) != -1) { /* a sample at an edge: these eight one by one */
            for (size_t k = i; k < i + 8; ++k) {
                const float v = cubic_sample(g, img, k);
                o[k] = g->okb[k] != 0 ? v : 0.0f;
                vo[k] = g->okb[k];
            }
            continue;
        }
        __m256 wc[4], wr[4];
        keys8(_mm256_loadu_ps(g->fcb + i), wc);
        keys8(_mm256_loadu_ps(g->frb + i), wr);
        __m256i id = _mm256_add_epi32(_mm256_mullo_epi32(_mm256_sub_epi32(r0, one_i), w_i), _mm256_sub_epi32(c0, one_i));
        __m256 v = zero;
        for (int k = 0; k < 4; ++k, id = _mm256_add_epi32(id, w_i)) {
            const __m256 p0 = _mm256_i32gather_ps(img, id, 4), p1 = _mm256_i32gather_ps(img + 1, id, 4);
            const __m256 p2 = _mm256_i32gather_ps(img + 2, id, 4), p3 = _mm256_i32gather_ps(img + 3, id, 4);
            const __m256 h = _mm256_add_ps(
                _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(wc[0], p0), _mm256_mul_ps(wc[1], p1)), _mm256_mul_ps(wc[2], p2)),
                _mm256_mul_ps(wc[3], p3));
            const __m256 t = _mm256_mul_ps(wr[k], h);
            v = k == 0 ? t : _mm256_add_ps(v, t);
        }
        const __m256 ok = _mm256_loadu_ps(g->okb + i);
        _mm256_storeu_ps(o + i, _mm256_and_ps(v, _mm256_cmp_ps(ok, zero, _CMP_NEQ_OQ)));
        _mm256_storeu_ps(vo + i, ok);
    }
    gather_row_cubic_c(g, img, o, vo, i);
}
#endif

static void gather_row_cubic(const geometry *g, const float *img, float *o, float *vo) {
#if HT_AVX2_GATHER
    if (g->avx2) {
        gather_row_cubic_avx2(g, img, o, vo);
        return;
    }
#endif
    gather_row_cubic_c(g, img, o, vo, 0);
}

static void gather_row(const geometry *g, const float *img, float *o, float *vo) {
    if (g->cubic) {
        gather_row_cubic(g, img, o, vo);
        return;
    }
#if HT_AVX2_GATHER
    if (g->avx2) {
        gather_row_avx2(g, img, o, vo);
        return;
    }
#endif
    gather_row_c(g, img, o, vo, 0);
}

/* The rolling-shutter step's row offset t (float32) of each column of kept row j: the kept-row index
 * of the last guess's sensor row frb, clipped to the sensor, less j (warp_rows: np.interp, then
 * float32). Rows from 0 by a power of two are exact in float32 (as pass 2 below). */
HT_INLINE void landing_rows(const geometry *g, size_t j) {
    const size_t W = g->W;
    const float *restrict frb = g->frb;
    float *restrict tb = g->tb;
    const double s0 = g->s0, sN = g->sN;
    if (g->float_rows) {
        const float sNf = (float)sN, ipf = (float)g->inv_pitch, jf = (float)j;
        for (size_t i = 0; i < W; ++i) { /* vectorised */
            const float f = frb[i], x = f < 0.0f ? 0.0f : (f > sNf ? sNf : f);
            tb[i] = x * ipf - jf;
        }
    } else if (g->uniform) {
        const double ip = g->inv_pitch, hm1 = (double)(g->H - 1), jd = (double)j;
        for (size_t i = 0; i < W; ++i) { /* vectorised: selects, no call */
            const double f = (double)frb[i], x = f < s0 ? s0 : (f > sN ? sN : f), r = (x - s0) * ip;
            tb[i] = (float)((x >= sN ? hm1 : r) - jd);
        }
    } else {
        for (size_t i = 0; i < W; ++i) {
            const double x = (double)frb[i] < s0 ? s0 : ((double)frb[i] > sN ? sN : (double)frb[i]);
            tb[i] = (float)(row_index(g, x) - (double)j);
        }
    }
}

/* Pass 1 of warp_exact for a pinhole camera: each column's ray (1, ray_y, ray_z[j]) seen along
 * (M + D t) in float32 and projected (Camera.project_xyz, warp_rows). A guess (last = 0) needs
 * only its sensor row, for the next rolling-shutter step. */
HT_INLINE void project_pinhole(const geometry *g, const float *M, const float *d9, float rz, float row_ok,
                               int last) {
    const size_t W = g->W;
    const float cxf = (float)g->cam->cx, cyf = (float)g->cam->cy;
    const float ifx = (float)g->cam->ifov_x, ify = (float)g->cam->ifov_y, wm1 = (float)(W - 1);
    const float clo = g->clo, chi = g->chi, slo = g->slo, shi = g->shi;
    const float *restrict ray_y = g->ray_y, *restrict tb = g->tb;
    float *restrict okb = g->okb, *restrict fcb = g->fcb, *restrict frb = g->frb;
    const float m0 = M[0], m1 = M[1], m3 = M[3], m4 = M[4], m6 = M[6], m7 = M[7];
    const float e0 = d9[0], e1 = d9[1], e3 = d9[3], e4 = d9[4], e6 = d9[6], e7 = d9[7];
    const float m2r = M[2] * rz, m5r = M[5] * rz, m8r = M[8] * rz;
    const float d2r = d9[2] * rz, d5r = d9[5] * rz, d8r = d9[8] * rz;
    if (!last) {
        for (size_t i = 0; i < W; ++i) { /* vectorised */
            const float ry = ray_y[i], t = tb[i];
            const float dx = ((m0 + e0 * t) + (m1 + e1 * t) * ry) + (m2r + d2r * t);
            const float dz = ((m6 + e6 * t) + (m7 + e7 * t) * ry) + (m8r + d8r * t);
            frb[i] = cyf - dz / (dx > 1e-12f ? dx : 1.0f) / ify;
        }
        return;
    }
    for (size_t i = 0; i < W; ++i) { /* vectorised */
        const float ry = ray_y[i], t = tb[i];
        const float dx = ((m0 + e0 * t) + (m1 + e1 * t) * ry) + (m2r + d2r * t);
        const float dy = ((m3 + e3 * t) + (m4 + e4 * t) * ry) + (m5r + d5r * t);
        const float dz = ((m6 + e6 * t) + (m7 + e7 * t) * ry) + (m8r + d8r * t);
        const int front = dx > 1e-12f;
        const float xs = front ? dx : 1.0f;
        const float c = cxf - dy / xs / ifx, sr = cyf - dz / xs / ify;
        const int ok = front & (c >= clo) & (c <= chi) & (sr >= slo) & (sr <= shi);
        okb[i] = ok ? row_ok : 0.0f;
        const float cc0 = c < 0 ? 0.0f : c;
        fcb[i] = cc0 > wm1 ? wm1 : cc0; /* clipped column and raw sensor row, for pass 2 */
        frb[i] = sr;
    }
}

/* Pass 1 of warp_exact for an equidistant camera: each pixel's own ray (cam->rays), seen along
 * (M + D t) r in float32, projected by its angle off the axis in double and rounded to float32
 * (Camera.project_xyz, then warp_rows). */
HT_CLONES static void project_equidistant(const geometry *g, const float *M, const float *d9, size_t j,
                                          float row_ok) {
    const size_t W = g->W;
    const float wm1 = (float)(W - 1);
    const double cx = g->cam->cx, cy = g->cam->cy, ifx = g->cam->ifov_x, ify = g->cam->ifov_y;
    const float *r = g->cam->rays + 3 * W * j;
    for (size_t i = 0; i < W; ++i, r += 3) {
        const float t = g->tb[i];
        const float dx = ((M[0] + d9[0] * t) * r[0] + (M[1] + d9[1] * t) * r[1]) + (M[2] + d9[2] * t) * r[2];
        const float dy = ((M[3] + d9[3] * t) * r[0] + (M[4] + d9[4] * t) * r[1]) + (M[5] + d9[5] * t) * r[2];
        const float dz = ((M[6] + d9[6] * t) * r[0] + (M[7] + d9[7] * t) * r[1]) + (M[8] + d9[8] * t) * r[2];
        const double rho = sqrt((double)dy * dy + (double)dz * dz), theta = atan2(rho, (double)dx);
        const int front = theta < 3.14159265358979323846 - 1e-9;
        const double xp = dx > 0 ? (double)dx : 1.0, q = rho / xp;
        const double k = dx > 0 && rho < 1e-6 * (double)dx ? (1.0 - q * q / 3.0) / xp : theta / (rho > 0 ? rho : 1.0);
        const float c = (float)(cx - (double)dy * k / ifx), sr = (float)(cy - (double)dz * k / ify);
        const int ok = front & (c >= g->clo) & (c <= g->chi) & (sr >= g->slo) & (sr <= g->shi);
        g->okb[i] = ok ? row_ok : 0.0f;
        const float cc0 = c < 0 ? 0.0f : c;
        g->fcb[i] = cc0 > wm1 ? wm1 : cc0;
        g->frb[i] = sr;
    }
}

/* Frame img (mask msk or NULL) into the reference, exact method: row matrices Rrow (H, 9) and
 * the reference Rref (9). The ray and projection in float32 in numpy's order (warp_rows). */
HT_CLONES void ht_warp_exact(const geometry *g, const float *img, const unsigned char *msk, int covered,
                       const double *Rrow, const double *Rref, float *out, float *valid) {
    const size_t W = g->W, H = g->H;
    const double s0 = g->s0, sN = g->sN;
    const float sNf = (float)g->sN, ipf = (float)g->inv_pitch;
    const int wm2 = (int)W - 2, hm2 = (int)H - 2;
    /* not restrict: the passes below (landing_rows, project_*, prepare_row, gather_row) reach the
     * same buffers through g */
    double *cb = g->cb, *sb = g->sb;
    float *okb = g->okb, *fcb = g->fcb, *frb = g->frb;
    int *idx = g->idx, *c0b = g->c0b, *r0b = g->r0b;
    float *Mall = g->Mall;
    for (size_t j = 0; j < H; ++j) {
        const double *A = Rrow + 9 * j;
        for (int i = 0; i < 3; ++i)
            for (int k = 0; k < 3; ++k)
                Mall[9 * j + 3 * i + k] = (float)(A[i] * Rref[k] + A[3 + i] * Rref[3 + k] + A[6 + i] * Rref[6 + k]);
    }
    for (size_t j = 0; j < H; ++j) {
        const float *M = Mall + 9 * j;
        const float rz = g->ray_z[j];
        const unsigned char *mo = msk ? msk + j * W : NULL;
        const float row_ok = covered ? 1.0f : 0.0f;
        /* pass 1: positions and validity, then the rolling-shutter inverse: the source pixel's own
         * row's orientation, by fixed-point iteration from this row (t = 0, the same-row warp) with
         * the matrix linear in the row about this one (warp_rows) */
        const float *D = Mall + 9 * (j + 1 < H ? j : j - 1);
        float d9[9];
        for (int q = 0; q < 9; ++q) d9[q] = D[9 + q] - D[q];
        /* a global shutter (or a still camera): the rows' matrices are equal, d9 is zero and every
         * step would give the t = 0 warp again, to the bit */
        int steps = 0;
        for (int q = 0; q < 9; ++q) steps |= d9[q] != 0.0f;
        steps = steps ? HT_RS_STEPS : 0;
        for (int it = 0; it <= steps; ++it) {
            if (it > 0) landing_rows(g, j);
            else memset(g->tb, 0, W * sizeof(float)); /* t = 0: the same-row warp */
            if (g->cam->projection == HT_EQUIDISTANT) {
                project_equidistant(g, M, d9, j, row_ok);
                continue;
            }
            project_pinhole(g, M, d9, rz, row_ok, it == steps);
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
                c0b[i] = c0;
                r0b[i] = r0;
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
HT_CLONES void ht_warp_thesis(const geometry *g, const float *img, const unsigned char *msk, int covered,
                        const double *ang, const double *aref, float *out, float *valid) {
    const size_t W = g->W, H = g->H;
    const double cx = g->cam->cx, cy = g->cam->cy, ifx = g->cam->ifov_x, ify = g->cam->ifov_y;
    const double clo = -1e-9, chi = (double)(W - 1) + 1e-9, slo = g->s0 - 1e-9, shi = g->sN + 1e-9;
    const double wm1 = (double)(W - 1), s0 = g->s0, sN = g->sN;
    const double *s = g->cam->sensor_rows, *xcol = g->xcol;
    double *cb = g->cb, *sb = g->sb; /* not restrict: prepare_row and gather_row reach them through g */
    float *okb = g->okb;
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

/* Per-row rotation (exact: H x 9 matrices) or angles (thesis: H x 3) of frame f. */
void ht_frame_rows(const ht_trajectory *tr, const double *rt, size_t H, int method, double *dst) {
    size_t guess = 0;
    for (size_t j = 0; j < H; ++j) {
        if (method == HT_EXACT) ht_orientation(tr, rt[j], &guess, dst + 9 * j);
        else ht_angle(tr, rt[j], &guess, dst + 3 * j);
    }
}

int ht_geometry_init(geometry *g, const ht_camera *cam) {
    const size_t W = cam->width, H = cam->height;
    /* doubles (slopes; columns and a row's positions), then floats (rays, a row's buffers, the
     * four neighbours, the row matrices), then the row's offsets, columns and rows */
    const size_t nd = H + 3 * W, nf = 9 * W + 10 * H;
    unsigned char *blk = malloc(nd * sizeof(double) + nf * sizeof(float) + 3 * W * sizeof(int));
    if (!blk) return -1;
    double *slope = (double *)blk, *xcol = slope + H, *cb = xcol + W, *sb = cb + W;
    float *ray_y = (float *)(sb + W), *ray_z = ray_y + W, *okb = ray_z + H, *fcb = okb + W, *frb = fcb + W;
    float *tb = frb + W, *q00 = tb + W, *Mall = q00 + 4 * W;
    int *idx = (int *)(Mall + 9 * H), *c0b = idx + W, *r0b = c0b + W;
    g->block = blk;
    const double *s = cam->sensor_rows;
    int expo;
    g->cam = cam; g->W = W; g->H = H; g->cubic = 0;
    g->s0 = s[0]; g->sN = s[H - 1]; g->inv_pitch = (double)(H - 1) / (g->sN - g->s0);
    g->uniform = 1;
    for (size_t j = 0; j < H; ++j) /* evenly spaced: the linear map hits every kept row exactly */
        if ((s[j] - g->s0) * g->inv_pitch != (double)j) g->uniform = 0;
    g->float_rows = g->uniform && g->s0 == 0.0 && (double)(float)g->sN == g->sN && frexp(g->inv_pitch, &expo) == 0.5;
    /* numpy compares float32 columns with float32(bound) and float32 rows with double bounds */
    g->clo = (float)-1e-9; g->chi = (float)((double)(W - 1) + 1e-9);
    g->slo = float_bound(g->s0 - 1e-9, 1); g->shi = float_bound(g->sN + 1e-9, 0);
    g->slope = slope; g->ray_y = ray_y; g->ray_z = ray_z; g->xcol = xcol; g->cb = cb; g->sb = sb;
    g->fcb = fcb; g->frb = frb; g->tb = tb; g->okb = okb; g->idx = idx; g->q00 = q00; g->Mall = Mall;
    g->c0b = c0b; g->r0b = r0b;
#if HT_AVX2_GATHER
    g->avx2 = __builtin_cpu_supports("avx2");
#else
    g->avx2 = 0;
#endif
    for (size_t j = 0; j + 1 < H; ++j) slope[j] = 1.0 / (s[j + 1] - s[j]);
    for (size_t i = 0; i < W; ++i) ray_y[i] = (float)(-((double)i - cam->cx) * cam->ifov_x);
    for (size_t i = 0; i < W; ++i) xcol[i] = ((double)i - cam->cx) * cam->ifov_x;
    for (size_t j = 0; j < H; ++j) ray_z[j] = (float)(-(s[j] - cam->cy) * cam->ifov_y);
    return 0;
}

void ht_geometry_free(geometry *g) {
    free(g->block);
    g->block = NULL;
}
