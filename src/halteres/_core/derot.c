/* Fused per-pair derotation + masked EMD + integration, and the derotated frames on their own:
 * libc and libm only. See derot.h; the warps are warp.c's. */
#include <math.h>
#include <stdlib.h>
#include "derot.h"
#include "simd.h"
#include "warp.h"

/* u, v integrated from sums (u, v, u^2, v^2, valid counts): L2 or plain, NaN with no valid entry
 * and 0 for valid zeros under L2 (halteres.integrate). */
static void integrated(const double s[6], int normalize, double *u, double *v) {
    if (normalize == HT_NORM_NONE) {
        *u = s[4] > 0 ? s[0] : NAN;
        *v = s[5] > 0 ? s[1] : NAN;
    } else {
        *u = s[4] > 0 ? (s[2] > 0 ? s[0] / sqrt(s[2]) : 0.0) : NAN;
        *v = s[5] > 0 ? (s[3] > 0 ? s[1] / sqrt(s[3]) : 0.0) : NAN;
    }
}

int ht_derot_pairs_f32(const ht_camera *cam, const ht_trajectory *traj, const float *frames,
                       const unsigned char *mask, const unsigned char *covered, const double *row_time_s,
                       size_t p0, size_t p1, int method, int normalize,
                       double *u_int, double *v_int, float *field, double *halves, const double *refs,
                       const double *ref_time_s) {
    const size_t W = cam->width, H = cam->height, n = W * H;
    const int cubic = (method & HT_CUBIC) != 0;
    method &= ~HT_CUBIC;
    if (cam->projection != HT_PINHOLE && (cam->projection != HT_EQUIDISTANT || !cam->rays || method != HT_EXACT))
        return -2;
    if (W < 2 || H < 2 || traj->n < 2 || (method != HT_EXACT && method != HT_THESIS) || (refs && method != HT_EXACT) ||
        normalize < HT_NORM_L2 || normalize > HT_NORM_CONTRAST || (halves && normalize == HT_NORM_CONTRAST))
        return -2;
    if (p1 <= p0) return 0;
    const size_t per_row = method == HT_EXACT ? 9 : 3;
    geometry g;
    if (ht_geometry_init(&g, cam) != 0) return -1;
    g.cubic = cubic;
    /* one block: doubles (two frames' row tables, the reference), floats (two frames, their
     * validity, the both-valid map), then three byte maps */
    unsigned char *blk = malloc((2 * H * per_row + 9) * sizeof(double) + 5 * n * sizeof(float) + 3 * n);
    if (!blk) {
        ht_geometry_free(&g);
        return -1;
    }
    double *rows_a = (double *)blk, *rows_b = rows_a + H * per_row, *ref = rows_b + H * per_row;
    float *fa = (float *)(ref + 9), *fb = fa + n, *va = fb + n, *vb = va + n, *m = vb + n;
    unsigned char *ok = (unsigned char *)(m + n), *wx = ok + n, *wy = wx + n;

    ht_frame_rows(traj, row_time_s + p0 * H, H, method, rows_b); /* becomes frame p0's rows below */
    for (size_t p = p0; p < p1; ++p) {
        double *tmp = rows_a; rows_a = rows_b; rows_b = tmp;  /* frame p's rows from the last pair */
        ht_frame_rows(traj, row_time_s + (p + 1) * H, H, method, rows_b);
        const double *rt = row_time_s + p * H;
        double tref = 0;
        if (ref_time_s) {
            tref = ref_time_s[p];
        } else {
            for (size_t j = 0; j < H; ++j) tref += rt[j];
            tref /= (double)H;
        }
        size_t guess = 0;
        const float *img0 = frames + p * n, *img1 = img0 + n;
        const unsigned char *m0 = mask ? mask + p * n : NULL, *m1 = mask ? m0 + n : NULL;
        if (method == HT_EXACT && refs) { /* each frame in its own reference: frame p as the last pair left it */
            if (p == p0) ht_warp_exact(&g, img0, m0, covered[p], rows_a, refs + 9 * p, fa, va);
            ht_warp_exact(&g, img1, m1, covered[p + 1], rows_b, refs + 9 * (p + 1), fb, vb);
        } else if (method == HT_EXACT) {
            ht_orientation(traj, tref, &guess, ref);
            ht_warp_exact(&g, img0, m0, covered[p], rows_a, ref, fa, va);
            ht_warp_exact(&g, img1, m1, covered[p + 1], rows_b, ref, fb, vb);
        } else {
            ht_angle(traj, tref, &guess, ref);
            ht_warp_thesis(&g, img0, m0, covered[p], rows_a, ref, fa, va);
            ht_warp_thesis(&g, img1, m1, covered[p + 1], rows_b, ref, fb, vb);
        }
        double sums[12];
        ht_emd_sums(W, H, fa, fb, va, vb, m, field ? field + (p - p0) * (H - 1) * (W - 1) * 2 : NULL, (W - 1) / 2,
                    sums);
        const size_t o = p - p0;
        if (normalize == HT_NORM_CONTRAST) {
            ht_contrast(W, H, fa, fb, m, ok, wx, wy, u_int + o, v_int + o);
        } else {
            double all[6];
            for (int k = 0; k < 6; ++k) all[k] = sums[k] + sums[6 + k];
            integrated(all, normalize, u_int + o, v_int + o);
        }
        if (halves) { /* left: u, v; right: u, v (halteres.integrate_halves) */
            integrated(sums, normalize, halves + 4 * o, halves + 4 * o + 1);
            integrated(sums + 6, normalize, halves + 4 * o + 2, halves + 4 * o + 3);
        }
        if (refs) { /* frame p + 1, warped into its own reference, is the next pair's first frame */
            float *t = fa; fa = fb; fb = t;
            t = va; va = vb; vb = t;
        }
    }
    free(blk);
    ht_geometry_free(&g);
    return 0;
}

int ht_warp_frames_f32(const ht_camera *cam, const ht_trajectory *traj, const float *frames,
                       const unsigned char *covered, const double *row_time_s, const double *ref_time_s,
                       const double *refs, size_t f0, size_t f1, int method, float *out, unsigned char *valid) {
    const size_t W = cam->width, H = cam->height, n = W * H;
    const int cubic = (method & HT_CUBIC) != 0;
    method &= ~HT_CUBIC;
    if (cam->projection != HT_PINHOLE && (cam->projection != HT_EQUIDISTANT || !cam->rays || method != HT_EXACT))
        return -2;
    if (W < 2 || H < 2 || traj->n < 2 || (method != HT_EXACT && method != HT_THESIS) || (refs && method != HT_EXACT))
        return -2;
    if (f1 <= f0) return 0;
    geometry g;
    if (ht_geometry_init(&g, cam) != 0) return -1;
    g.cubic = cubic;
    const size_t per_row = method == HT_EXACT ? 9 : 3;
    double *rows = malloc((H * per_row + 9) * sizeof(double)), *ref = rows ? rows + H * per_row : NULL;
    float *v = malloc(n * sizeof(float));
    if (!rows || !v) {
        free(rows);
        free(v);
        ht_geometry_free(&g);
        return -1;
    }
    for (size_t f = f0; f < f1; ++f) {
        size_t guess = 0;
        const size_t o = (f - f0) * n;
        ht_frame_rows(traj, row_time_s + f * H, H, method, rows);
        if (method == HT_EXACT) {
            if (!refs) ht_orientation(traj, ref_time_s[f], &guess, ref);
            ht_warp_exact(&g, frames + f * n, NULL, covered[f], rows, refs ? refs + 9 * f : ref, out + o, v);
        } else {
            ht_angle(traj, ref_time_s[f], &guess, ref);
            ht_warp_thesis(&g, frames + f * n, NULL, covered[f], rows, ref, out + o, v);
        }
        for (size_t i = 0; i < n; ++i) valid[o + i] = v[i] != 0.0f;
    }
    free(rows);
    free(v);
    ht_geometry_free(&g);
    return 0;
}
