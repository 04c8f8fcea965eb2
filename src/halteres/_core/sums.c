/* Masked EMD of a warped pair and its integrations (L2, plain, contrast). libc and libm only. */
#include <math.h>
#include <string.h>
#include "simd.h"

/* Sums of one row's entries over field columns [i0, i1): u, v, u^2, v^2 and the valid counts
 * (out[0..5] += them); float32 over LANES interleaved partial sums, then double. */
static inline void row_sums(const float *restrict r0, const float *restrict r1, const float *restrict d0,
                            const float *restrict d1, const float *restrict m0, const float *restrict md, size_t i0,
                            size_t i1, double out[6]) {
    float lsu[LANES] = {0}, lsv[LANES] = {0}, lqu[LANES] = {0}, lqv[LANES] = {0};
    float lnu[LANES] = {0}, lnv[LANES] = {0};
    size_t i = i0;
    for (; i + LANES <= i1; i += LANES) {
        for (int l = 0; l < LANES; ++l) {
            const size_t k = i + (size_t)l;
            const float mu = m0[k] * m0[k + 1], mv = m0[k] * md[k];
            const float uu = (r1[k + 1] * r0[k] - r1[k] * r0[k + 1]) * mu;
            const float vv = (d1[k] * r0[k] - r1[k] * d0[k]) * mv;
            lsu[l] += uu; lsv[l] += vv; lqu[l] += uu * uu; lqv[l] += vv * vv; lnu[l] += mu; lnv[l] += mv;
        }
    }
    for (; i < i1; ++i) {
        const float mu = m0[i] * m0[i + 1], mv = m0[i] * md[i];
        const float uu = (r1[i + 1] * r0[i] - r1[i] * r0[i + 1]) * mu;
        const float vv = (d1[i] * r0[i] - r1[i] * d0[i]) * mv;
        lsu[0] += uu; lsv[0] += vv; lqu[0] += uu * uu; lqv[0] += vv * vv; lnu[0] += mu; lnv[0] += mv;
    }
    for (int l = 0; l < LANES; ++l) {
        out[0] += lsu[l]; out[1] += lsv[l]; out[2] += lqu[l]; out[3] += lqv[l]; out[4] += lnu[l]; out[5] += lnv[l];
    }
}

/* Masked EMD of warped frames a, b (validity va, vb) summed as L2 / plain, for the field's
 * columns [0, half) into out[0..5] and [half, W - 1) into out[6..11]; field written if asked. */
HT_CLONES void ht_emd_sums(size_t W, size_t H, const float *restrict a, const float *restrict b,
                           const float *restrict va, const float *restrict vb, float *restrict m,
                           float *restrict field, size_t half, double out[12]) {
    const size_t n = H * W;
    for (size_t q = 0; q < n; ++q) m[q] = va[q] * vb[q];
    for (int k = 0; k < 12; ++k) out[k] = 0;
    for (size_t j = 0; j + 1 < H; ++j) {
        const float *r0 = a + j * W, *r1 = b + j * W, *d0 = r0 + W, *d1 = r1 + W;
        const float *m0 = m + j * W, *md = m0 + W;
        row_sums(r0, r1, d0, d1, m0, md, 0, half, out);
        row_sums(r0, r1, d0, d1, m0, md, half, W - 1, out + 6);
        if (field) {
            float *fo = field + j * (W - 1) * 2;
            for (size_t k = 0; k + 1 < W; ++k) {
                fo[2 * k] = m0[k] * m0[k + 1] > 0 ? r1[k + 1] * r0[k] - r1[k] * r0[k + 1] : NAN;
                fo[2 * k + 1] = m0[k] * md[k] > 0 ? d1[k] * r0[k] - r1[k] * d0[k] : NAN;
            }
        }
    }
}

/* Five-point slope of row/column line x (stride st, length len) at position k (0 within 2 of an end). */
static inline double slope5(const float *x, size_t st, size_t len, size_t k) {
    if (k < 2 || k + 2 >= len) return 0.0;
    const double d1 = (double)x[(k + 1) * st] - (double)x[(k - 1) * st];
    const double d2 = (double)x[(k + 2) * st] - (double)x[(k - 2) * st];
    return (8 * d1 - d2) / 12;
}

/* Contrast-normalised integration (halteres.flow.integrate, normalize="contrast") of one pair.
 * m: both-valid map as float (from emd_sums); ok, wx, wy: (H, W) byte workspaces. */
void ht_contrast(size_t W, size_t H, const float *a, const float *b, const float *m, unsigned char *ok,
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
