/* Fused per-pair derotation + masked EMD + integration: portable C99, libc and libm only, no Python
 * (on x86-64 with GCC or Clang, AVX2 forms of the hot loops are chosen at run time: warp.c, sums.c).
 *
 * For the pair of frames k, k + 1 both frames are expressed in the camera orientation at frame k's
 * mean row time (halteres.derotated_flow's reference="pair"), or each frame in its own given
 * orientation (refs: reference="smoothed"), row by row from the gyro trajectory:
 *
 *   HT_EXACT   the warp K R^T K^-1 of every kept row (K the camera's projection: pinhole or equidistant), with R = R(t_row)^T R(t_ref) the exact
 *              relative rotation (orientation at the row's time by one 4th-order Magnus step from the
 *              nearest knot's quaternion, as halteres.motion.Trajectory.at); under a rolling shutter
 *              each source pixel then takes the orientation of the row it lies in, by HT_RS_STEPS
 *              fixed-point steps with the row matrix linear in the row about the output row (none
 *              where a frame's rows share one orientation: a global shutter gives the same bits
 *              without them). With refs each frame is warped once, for both of its pairs.
 *   HT_THESIS  thesis section 4.3: shift by the row's yaw and pitch angle, rotate by its roll about
 *              the image centre; angles are the per-axis integrated rates (Trajectory.angle_at) since
 *              the reference time.
 *
 * Then each warped pair goes through the masked EMD (halteres.flow.emd's sign convention) and is
 * integrated (halteres.flow.integrate): HT_NORM_L2 sum / L2 norm, HT_NORM_NONE the plain sum
 * (both NaN for a pair with no valid entry, 0 for valid zeros), HT_NORM_CONTRAST the
 * contrast-normalised shift in pixels per frame (NaN where unmeasurable). The field is written only
 * when asked. Memory: a few frames of workspace, allocated once per call; nothing recording-sized.
 *
 * Arithmetic (chosen to reproduce the numpy reference, halteres.derotate.warp_rows, to rounding):
 *   - rotations, spline evaluations and per-row matrices in double; the exact method's per-pixel
 *     ray and projection in float32 (as numpy does), the thesis method's in double;
 *   - bilinear or cubic weights and samples in float32; EMD entries in float32;
 *   - sums (L2 and plain): each row's entries are accumulated in float32 over 8 interleaved partial
 *     sums (at most ceil((W - 1) / 8) terms each), rows and pairs in double; the contrast method's
 *     sums are accumulated in double throughout.
 */
#ifndef HALTERES_DEROT_H
#define HALTERES_DEROT_H
#include <stddef.h>
#include "traj.h"

enum { HT_EXACT = 0, HT_THESIS = 1 };
/* or-ed into a method: sample the frames by Keys's cubic convolution (a = -1/2, the 4 x 4 nearest
 * pixels, the edge's slope continued beyond the frame) instead of bilinearly
 * (halteres.rowwarp._sample) */
#define HT_CUBIC 4
/* fixed-point steps of the rolling-shutter inverse (halteres.rowwarp._RS_STEPS) */
#define HT_RS_STEPS 2
enum { HT_NORM_L2 = 0, HT_NORM_NONE = 1, HT_NORM_CONTRAST = 2 };

enum { HT_PINHOLE = 0, HT_EQUIDISTANT = 1 };

/* Geometry of the kept pixels (halteres.Camera). */
typedef struct {
    size_t width, height;       /* W, H */
    double cx, cy;              /* principal point: column of a kept row, sensor row */
    double ifov_x, ifov_y;      /* rad per pixel along a row, rad per sensor row */
    const double *sensor_rows;  /* (H,), strictly increasing */
    int projection;             /* HT_PINHOLE, or HT_EQUIDISTANT (HT_EXACT only) */
    const float *rays;          /* (H, W, 3) float32 viewing directions (Camera.rays) for HT_EQUIDISTANT */
} ht_camera;

/* Pairs p0 <= p < p1 of a recording of T frames (frames p and p + 1).
 *   frames      (T, H, W) float32
 *   mask        (T, H, W) bytes, nonzero = valid, or NULL (all valid)
 *   covered     (T,) bytes, zero = frame outside the gyro's span (all its pixels invalid)
 *   row_time_s  (T, H) capture time of each kept row on the trajectory's clock, inside its span
 *   u_int, v_int  (p1 - p0,) outputs
 *   field       (p1 - p0, H - 1, W - 1, 2) float32 output (u, v; NaN where an entry reads an
 *               invalid pixel), or NULL
 *   halves      (p1 - p0, 4) output: u, v of the field's left columns [0, (W - 1) / 2) and u, v of
 *               the rest (halteres.integrate_halves), L2 or plain only; or NULL
 *   refs        (T, 9) row-major rotation matrices: frame f is expressed in refs[f] (HT_EXACT only;
 *               halteres.derotated_flow's reference="smoothed" passes its low-pass path), or NULL for
 *               the pair reference (both frames of a pair in the orientation at frame k's mean time)
 *   ref_time_s  (T,) the pair reference's time of each frame (numpy's mean of its row times, so that
 *               both paths take the same reference to the bit), or NULL: the kernel's own mean
 * Returns 0, or -1 if the workspace could not be allocated, -2 for bad arguments. */
int ht_derot_pairs_f32(const ht_camera *cam, const ht_trajectory *traj, const float *frames,
                       const unsigned char *mask, const unsigned char *covered, const double *row_time_s,
                       size_t p0, size_t p1, int method, int normalize,
                       double *u_int, double *v_int, float *field, double *halves, const double *refs,
                       const double *ref_time_s);

/* Frames f0 <= f < f1 each warped into its reference (halteres.derotate: the same warps):
 *   ref_time_s  (T,) the reference's time on the trajectory's clock (used where refs is NULL)
 *   refs        (T, 9) row-major reference rotations (HT_EXACT only), or NULL
 *   out         (f1 - f0, H, W) float32 output: the warped frame, 0 where invalid
 *   valid       (f1 - f0, H, W) bytes output: 1 where the pixel was seen (not masked: the caller
 *               applies a recording's mask), 0 everywhere in a frame that covered marks 0
 * Returns 0, -1 without memory, -2 for bad arguments. */
int ht_warp_frames_f32(const ht_camera *cam, const ht_trajectory *traj, const float *frames,
                       const unsigned char *covered, const double *row_time_s, const double *ref_time_s,
                       const double *refs, size_t f0, size_t f1, int method, float *out, unsigned char *valid);

#endif
