/* Portable EMD core: libc only, no Python. */
#ifndef HALTERES_EMD_H
#define HALTERES_EMD_H
#include <stddef.h>

/* EMD field of P frame pairs of H x W float32 pixels (C order). u and v have P x (H-1) x (W-1)
 * entries. Sign convention as halteres.flow.emd: positive u is rightward image motion. */
void ht_emd_pairs_f32(const float *f0, const float *f1, size_t P, size_t H, size_t W,
                      float *u, float *v);

/* The same EMD reduced on the fly to the thesis's integrated flow: for each pair,
 * u_int = sum(u) / ||u||_2 (0 for an all-zero field), likewise v. No field is stored. */
void ht_emd_integrate_f32(const float *f0, const float *f1, size_t P, size_t H, size_t W,
                          double *u_int, double *v_int);
#endif
