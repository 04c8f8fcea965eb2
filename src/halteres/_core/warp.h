/* Internal to the fused kernel (derot.c): the per-row warps of one frame into a reference
 * orientation, exact and the thesis's (see derot.h for the methods and the arithmetic). */
#ifndef HALTERES_WARP_H
#define HALTERES_WARP_H
#include <stddef.h>
#include "derot.h"

/* Per-row buffers of the warp: each row is done in three passes, the first two free of branches
 * and calls so that the compiler vectorises them, the third the gather (bilinear or cubic). */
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
    float *okb, *fcb, *frb;      /* (W,) its validity (0 or 1) and the samples' fractions past c0, r0 */
    float *tb;                   /* (W,) the rolling-shutter step's row offsets (exact) */
    int *idx;                    /* (W,) offset of each sample's top-left pixel */
    int *c0b, *r0b;              /* (W,) its column and kept row (the cubic gather's) */
    float *q00;                  /* (4, W) the four neighbours of each sample */
    float *Mall;                 /* (H, 9) each kept row's matrix R_row^T R_ref (exact), float32 */
    int avx2;                    /* the CPU has AVX2 (and HT_AVX2_GATHER) */
    int cubic;                   /* sample by cubic convolution (HT_CUBIC), else bilinearly */
    void *block;                 /* the buffers' one allocation */
} geometry;

/* The camera's tables and one row's buffers (allocated once; 0, or -1 without memory). */
int ht_geometry_init(geometry *g, const ht_camera *cam);
void ht_geometry_free(geometry *g);

/* Frame img (mask msk, output-pixel validity, or NULL) into the reference: exact with the row
 * matrices Rrow (H, 9) and the reference Rref (9); thesis with per-row angles ang (H, 3) and the
 * reference angle aref (3). out (H, W) is 0 where invalid, valid (H, W) is 1 or 0 (0 everywhere
 * when covered is 0: the frame lies outside the gyro's span). */
void ht_warp_exact(const geometry *g, const float *img, const unsigned char *msk, int covered, const double *Rrow,
                   const double *Rref, float *out, float *valid);
void ht_warp_thesis(const geometry *g, const float *img, const unsigned char *msk, int covered, const double *ang,
                    const double *aref, float *out, float *valid);

/* Per-row rotation (HT_EXACT: H x 9 matrices) or angles (HT_THESIS: H x 3) of a frame whose kept
 * rows were captured at rt (H,). */
void ht_frame_rows(const ht_trajectory *tr, const double *rt, size_t H, int method, double *dst);

#endif
