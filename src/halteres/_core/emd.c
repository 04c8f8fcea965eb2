/* Portable EMD core: libc only. See emd.h. */
#include <math.h>
#include "emd.h"

void ht_emd_pairs_f32(const float *f0, const float *f1, size_t P, size_t H, size_t W,
                      float *u, float *v) {
    const size_t plane = H * W, out_plane = (H - 1) * (W - 1);
    for (size_t p = 0; p < P; ++p) {
        const float *a0 = f0 + p * plane, *a1 = f1 + p * plane;
        float *up = u + p * out_plane, *vp = v + p * out_plane;
        for (size_t j = 0; j + 1 < H; ++j) {
            const float *r0 = a0 + j * W, *r1 = a1 + j * W;
            const float *d0 = r0 + W, *d1 = r1 + W;
            float *uo = up + j * (W - 1), *vo = vp + j * (W - 1);
            for (size_t i = 0; i + 1 < W; ++i) {
                uo[i] = r1[i + 1] * r0[i] - r1[i] * r0[i + 1];
                vo[i] = d1[i] * r0[i] - r1[i] * d0[i];
            }
        }
    }
}

void ht_emd_integrate_f32(const float *f0, const float *f1, size_t P, size_t H, size_t W,
                          double *u_int, double *v_int) {
    const size_t plane = H * W;
    for (size_t p = 0; p < P; ++p) {
        const float *a0 = f0 + p * plane, *a1 = f1 + p * plane;
        double su = 0.0, sv = 0.0, qu = 0.0, qv = 0.0;
        for (size_t j = 0; j + 1 < H; ++j) {
            const float *r0 = a0 + j * W, *r1 = a1 + j * W;
            const float *d0 = r0 + W, *d1 = r1 + W;
            float su_row = 0.0f, sv_row = 0.0f, qu_row = 0.0f, qv_row = 0.0f;
            for (size_t i = 0; i + 1 < W; ++i) {
                const float uu = r1[i + 1] * r0[i] - r1[i] * r0[i + 1];
                const float vv = d1[i] * r0[i] - r1[i] * d0[i];
                su_row += uu;
                sv_row += vv;
                qu_row += uu * uu;
                qv_row += vv * vv;
            }
            su += su_row; sv += sv_row; qu += qu_row; qv += qv_row;
        }
        u_int[p] = qu > 0.0 ? su / sqrt(qu) : 0.0;
        v_int[p] = qv > 0.0 ? sv / sqrt(qv) : 0.0;
    }
}
