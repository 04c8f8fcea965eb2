/* Gyro trajectory for the float kernels (halteres.motion's, in C): libc and libm only, no Python. */
#ifndef HALTERES_TRAJ_H
#define HALTERES_TRAJ_H
#include <stddef.h>

/* A gyro trajectory (halteres.motion.Trajectory): scipy PPoly layouts, C order. */
typedef struct {
    size_t n;                   /* knots, >= 2 */
    const double *time_s;       /* (n,) strictly increasing */
    const double *quat;         /* (n, 4) orientation at each knot, scalar last (x, y, z, w) */
    const double *rate_c;       /* (4, n - 1, 3) cubic spline of the body rates, rad/s */
    const double *angle_c;      /* (5, n - 1, 3) its antiderivative (angle since time_s[0]), rad */
} ht_trajectory;

/* A trajectory from n >= 4 gyro samples (times x (n,), body rates w (n, 3), rad/s): the rates'
 * cubic spline with not-a-knot ends (scipy's CubicSpline; its tridiagonal system by elimination
 * without pivoting, which its diagonal dominance inside allows), its antiderivative, and the
 * orientation at every knot by one Magnus step per interval from R(x[0]) = I (as
 * halteres.motion.integrate_gyro). Outputs: quat (n, 4), rate_c (4, n - 1, 3), angle_c (5, n - 1, 3).
 * Returns 0, -1 if memory ran out, -2 for n < 4. */
int ht_traj_build(size_t n, const double *x, const double *w, double *quat, double *rate_c, double *angle_c);

/* Orientation matrices R(t) (row-major 3 x 3, camera axes to world) at times t (m,): the
 * trajectory query the kernel uses, exposed for tests. */
void ht_traj_matrices(const ht_trajectory *traj, const double *t, size_t m, double *R);

/* R(t) (row-major 3 x 3) and the per-axis angle at t; *guess: the last interval, tried first. */
void ht_orientation(const ht_trajectory *tr, double t, size_t *guess, double R[9]);
void ht_angle(const ht_trajectory *tr, double t, size_t *guess, double out[3]);
#endif
