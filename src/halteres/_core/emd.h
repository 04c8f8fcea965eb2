/* Portable EMD core: libc only, no Python. */
#ifndef HALTERES_EMD_H
#define HALTERES_EMD_H
#include <stddef.h>

/* EMD field of P frame pairs of H x W float32 pixels (C order). u and v have P x (H-1) x (W-1)
 * entries. Sign convention as halteres.flow.emd: positive u is rightward image motion. */
void ht_emd_pairs_f32(const float *f0, const float *f1, size_t P, size_t H, size_t W,
                      float *u, float *v);

/* The same EMD reduced on the fly to the thesis's integrated flow: for each pair,
 * u_int = sum(u) / ||u||_2 (0 for an all-zero field), likewise v. No field is stored.
 * Precision: within a row, the sums of u, v and of their squares accumulate in float32; the row
 * totals are added in double. A row of W entries thus carries a relative rounding error of order
 * sqrt(W) * 2^-24 (W * 2^-24 at worst, 9e-6 for the board's 151), where numpy's field path
 * (halteres.integrate) sums in float64: the two agree to about 1e-5, not bit for bit. The
 * fused derotation path (sums.c, ht_emd_sums) sums the same way, in per-lane float32 partials. */
void ht_emd_integrate_f32(const float *f0, const float *f1, size_t P, size_t H, size_t W,
                          double *u_int, double *v_int);
#endif
