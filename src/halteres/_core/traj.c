/* Gyro trajectory for the float kernels: rate spline, Magnus steps, orientations. libc and libm only. */
#include <math.h>
#include <stdlib.h>
#include "traj.h"

/* Largest k with time_s[k] <= t, clipped to [0, n - 2] (Trajectory.at's searchsorted); `guess`
 * is tried first (row times mostly increase). */
static size_t interval(const ht_trajectory *tr, double t, size_t guess) {
    const double *x = tr->time_s;
    const size_t last = tr->n - 2;
    if (guess <= last && x[guess] <= t && (guess == last || t < x[guess + 1])) return guess;
    if (guess < last && x[guess + 1] <= t && (guess + 1 == last || t < x[guess + 2])) return guess + 1;
    if (t < x[1]) return 0;
    size_t lo = 1, hi = tr->n - 1; /* x[lo] <= t; answer in [lo, hi) or beyond */
    if (t >= x[last]) return last;
    while (hi - lo > 1) {
        size_t mid = lo + (hi - lo) / 2;
        if (x[mid] <= t) lo = mid; else hi = mid;
    }
    return lo;
}

/* Piecewise polynomial (K coefficients, scipy PPoly layout (K, n - 1, 3)) on interval i at offset dx. */
static void ppoly3(const double *c, size_t K, size_t nint, size_t i, double dx, double out[3]) {
    for (int a = 0; a < 3; ++a) {
        double v = c[i * 3 + (size_t)a];
        for (size_t m = 1; m < K; ++m) v = v * dx + c[(m * nint + i) * 3 + (size_t)a];
        out[a] = v;
    }
}

static void quat_matrix(double x, double y, double z, double w, double R[9]) {
    const double nrm = sqrt(x * x + y * y + z * z + w * w);
    x /= nrm; y /= nrm; z /= nrm; w /= nrm;
    R[0] = 1 - 2 * (y * y + z * z); R[1] = 2 * (x * y - z * w);     R[2] = 2 * (x * z + y * w);
    R[3] = 2 * (x * y + z * w);     R[4] = 1 - 2 * (x * x + z * z); R[5] = 2 * (y * z - x * w);
    R[6] = 2 * (x * z - y * w);     R[7] = 2 * (y * z + x * w);     R[8] = 1 - 2 * (x * x + y * y);
}

/* R(t): the knot's quaternion times one Magnus step (two Gauss-Legendre nodes), as Trajectory.at. */
static void magnus(const double *rate_c, size_t nint, size_t k, double h, double th[3]);
static void rotvec_quat(const double th[3], double q[4]);
static void quat_mul(const double a[4], const double b[4], double out[4]);

void ht_orientation(const ht_trajectory *tr, double t, size_t *guess, double R[9]) {
    const size_t k = interval(tr, t, *guess);
    *guess = k;
    double th[3], step[4], q[4];
    magnus(tr->rate_c, tr->n - 1, k, t - tr->time_s[k], th);
    rotvec_quat(th, step);
    quat_mul(tr->quat + 4 * k, step, q);
    quat_matrix(q[0], q[1], q[2], q[3], R);
}

/* Rotation vector theta to the quaternion (x, y, z, w); small angles by the series scipy uses. */
static void rotvec_quat(const double th[3], double q[4]) {
    const double ang2 = th[0] * th[0] + th[1] * th[1] + th[2] * th[2], ang = sqrt(ang2);
    if (ang <= 1e-3) { /* scipy's series for the sine; the cosine's to double precision (x^8 < 1e-26) */
        const double scale = 0.5 - ang2 / 48.0 + ang2 * ang2 / 3840.0, h2 = 0.25 * ang2;
        q[0] = th[0] * scale; q[1] = th[1] * scale; q[2] = th[2] * scale;
        q[3] = 1.0 - h2 / 2.0 + h2 * h2 / 24.0 - h2 * h2 * h2 / 720.0;
        return;
    }
    const double scale = sin(0.5 * ang) / ang;
    q[0] = th[0] * scale; q[1] = th[1] * scale; q[2] = th[2] * scale; q[3] = cos(0.5 * ang);
}

/* Hamilton product a * b of scalar-last quaternions, into out (may alias neither). */
static void quat_mul(const double a[4], const double b[4], double out[4]) {
    out[0] = a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1];
    out[1] = a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0];
    out[2] = a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3];
    out[3] = a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2];
}

/* One Magnus step's rotation vector over interval k of the rate spline, to offset h. */
static void magnus(const double *rate_c, size_t nint, size_t k, double h, double th[3]) {
    const double s3 = sqrt(3.0), c1 = 0.5 - s3 / 6.0, c2 = 0.5 + s3 / 6.0;
    double w1[3], w2[3];
    ppoly3(rate_c, 4, nint, k, c1 * h, w1);
    ppoly3(rate_c, 4, nint, k, c2 * h, w2);
    const double cr[3] = {w1[1] * w2[2] - w1[2] * w2[1], w1[2] * w2[0] - w1[0] * w2[2], w1[0] * w2[1] - w1[1] * w2[0]};
    for (int a = 0; a < 3; ++a) th[a] = 0.5 * h * (w1[a] + w2[a]) + (s3 / 12.0) * h * h * cr[a];
}

int ht_traj_build(size_t n, const double *x, const double *w, double *quat, double *rate_c, double *angle_c) {
    if (n < 4) return -2;
    const size_t m = n - 1;
    double *work = malloc(sizeof(double) * 10 * n);
    if (!work) return -1;
    /* bands of the tridiagonal system, then per-axis right-hand sides and slopes, interleaved
     * (i, axis) so that the three axes' dependency chains overlap */
    double *dx = work, *lo = dx + n, *di = lo + n, *up = di + n, *b = up + n, *sl = b + 3 * n;
    for (size_t i = 0; i < m; ++i) dx[i] = x[i + 1] - x[i];
    const double d0 = x[2] - x[0], d1 = x[n - 1] - x[n - 3];
    /* the tridiagonal system for the knot slopes: not-a-knot at both ends (scipy's CubicSpline) */
    lo[0] = 0; di[0] = dx[1]; up[0] = d0;
    for (size_t i = 1; i + 1 < n; ++i) { lo[i] = dx[i]; di[i] = 2 * (dx[i - 1] + dx[i]); up[i] = dx[i - 1]; }
    lo[n - 1] = d1; di[n - 1] = dx[m - 2]; up[n - 1] = 0;
    for (size_t i = 1; i < n; ++i) { /* elimination, shared by the three axes */
        lo[i] /= di[i - 1];
        di[i] -= lo[i] * up[i - 1];
    }
    for (size_t i = 0; i < m; ++i)
        for (size_t a = 0; a < 3; ++a) sl[3 * i + a] = (w[3 * (i + 1) + a] - w[3 * i + a]) / dx[i];
    for (size_t a = 0; a < 3; ++a) {
        b[a] = ((dx[0] + 2 * d0) * dx[1] * sl[a] + dx[0] * dx[0] * sl[3 + a]) / d0;
        b[3 * (n - 1) + a] = (dx[m - 1] * dx[m - 1] * sl[3 * (m - 2) + a] +
                              (2 * d1 + dx[m - 1]) * dx[m - 2] * sl[3 * (m - 1) + a]) / d1;
    }
    for (size_t i = 1; i + 1 < n; ++i)
        for (size_t a = 0; a < 3; ++a) b[3 * i + a] = 3 * (dx[i] * sl[3 * (i - 1) + a] + dx[i - 1] * sl[3 * i + a]);
    for (size_t i = 1; i < n; ++i)
        for (size_t a = 0; a < 3; ++a) b[3 * i + a] -= lo[i] * b[3 * (i - 1) + a];
    for (size_t a = 0; a < 3; ++a) b[3 * (n - 1) + a] /= di[n - 1];
    for (size_t i = n - 1; i-- > 0;)
        for (size_t a = 0; a < 3; ++a) b[3 * i + a] = (b[3 * i + a] - up[i] * b[3 * (i + 1) + a]) / di[i];
    double acc[3] = {0, 0, 0}; /* the antiderivative's constant: continuous, 0 at x[0] */
    for (size_t i = 0; i < m; ++i)
        for (size_t a = 0; a < 3; ++a) {
            const double bi = b[3 * i + a], bj = b[3 * (i + 1) + a], si = sl[3 * i + a];
            const double t = (bi + bj - 2 * si) / dx[i];
            const double c0 = t / dx[i], c1 = (si - bi) / dx[i] - t, c2 = bi, c3 = w[3 * i + a];
            rate_c[(0 * m + i) * 3 + a] = c0; rate_c[(1 * m + i) * 3 + a] = c1;
            rate_c[(2 * m + i) * 3 + a] = c2; rate_c[(3 * m + i) * 3 + a] = c3;
            angle_c[(0 * m + i) * 3 + a] = c0 / 4; angle_c[(1 * m + i) * 3 + a] = c1 / 3;
            angle_c[(2 * m + i) * 3 + a] = c2 / 2; angle_c[(3 * m + i) * 3 + a] = c3;
            angle_c[(4 * m + i) * 3 + a] = acc[a];
            const double h = dx[i];
            acc[a] += (((c0 / 4 * h + c1 / 3) * h + c2 / 2) * h + c3) * h;
        }
    free(work);
    /* orientations at the knots: one Magnus step per interval, composed in order */
    quat[0] = 0; quat[1] = 0; quat[2] = 0; quat[3] = 1;
    for (size_t k = 0; k < m; ++k) {
        double th[3], step[4], q[4];
        magnus(rate_c, m, k, x[k + 1] - x[k], th);
        rotvec_quat(th, step);
        quat_mul(quat + 4 * k, step, q);
        const double nrm = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        for (int c = 0; c < 4; ++c) quat[4 * (k + 1) + (size_t)c] = q[c] / nrm;
    }
    return 0;
}

void ht_traj_matrices(const ht_trajectory *traj, const double *t, size_t m, double *R) {
    size_t guess = 0;
    for (size_t i = 0; i < m; ++i) ht_orientation(traj, t[i], &guess, R + 9 * i);
}

void ht_angle(const ht_trajectory *tr, double t, size_t *guess, double out[3]) {
    const size_t k = interval(tr, t, *guess);
    *guess = k;
    ppoly3(tr->angle_c, 5, tr->n - 1, k, t - tr->time_s[k], out);
}
