/* Internal to the float kernels (warp.c, sums.c): lanes, where AVX2 forms are built, sums.c's functions. */
#ifndef HALTERES_SIMD_H
#define HALTERES_SIMD_H
#include <stddef.h>
#include <stdlib.h> /* defines __GLIBC__ where it applies */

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
#else
#define HT_AVX2_GATHER 0
#endif

#define TINY 1e-10 /* as halteres.flow.integrate._TINY */

/* EMD and integration of one warped pair (sums.c). */
void ht_emd_sums(size_t W, size_t H, const float *a, const float *b, const float *va, const float *vb, float *m,
                 float *field, size_t half, double out[12]);
void ht_contrast(size_t W, size_t H, const float *a, const float *b, const float *m, unsigned char *ok,
                 unsigned char *wx, unsigned char *wy, double *u_px, double *v_px);
#endif
