/* halteres fixed-point on-board core, the frame work: derotation of a pair's rows (the thesis
 * method), the EMD, the contrast responses and the integration (see ht_fixed.h; ht_fixed.c holds
 * the firmware-loop API, the gyro and the frame bookkeeping). Same rules as ht_fixed.c: no signed
 * overflow, no shift of a negative number; the Python model halteres.fixed mirrors every operation. */
#include "ht_fixed.h"

#if defined(__GNUC__)
#define HT_FX_NOINLINE __attribute__((noinline)) /* stage boundaries the instruction counter sees */
#else
#define HT_FX_NOINLINE
#endif

#define ONE_Q30 1073741824
#define FRAME_BYTES (HT_FX_W * HT_FX_H)
#define LIM_POS 536870912 /* 2^29: a row offset beyond this is off the image anyway */

typedef struct {
    int32_t a0, ac, b0, bc; /* source column and kept row, Q16: a0 + col * ac, b0 + col * bc */
    int32_t lo, hi;         /* columns whose source lies inside the frame (empty when lo > hi) */
} row_map;

static int32_t s32(uint32_t x) { return x <= 0x7FFFFFFFu ? (int32_t)x : -(int32_t)(~x) - 1; }
static int64_t asr64(int64_t x, int s) { return x >= 0 ? x >> s : ~((~x) >> s); }
static int32_t fdiv32(int32_t a, int32_t b) {
    int32_t q = a / b;
    if (a % b != 0 && ((a < 0) != (b < 0))) q -= 1;
    return q;
}
static int32_t clamp_pos(int64_t x) { return (int32_t)(x > LIM_POS ? LIM_POS : x < -LIM_POS ? -LIM_POS : x); }
static int32_t imax(int32_t a, int32_t b) { return a > b ? a : b; }
static int32_t imin(int32_t a, int32_t b) { return a < b ? a : b; }
static int64_t mul_q30(int64_t a, int64_t b) { return asr64(a * b, 30); }

void ht_fx_sincos(uint32_t bam, int32_t *s_q16, int32_t *c_q16) {
    /* Nearest quadrant, then Taylor series to x^8 on |x| <= pi/4 (error < 4e-7). */
    uint32_t q = (bam + 0x20000000u) >> 30;
    int32_t rem = s32(bam - (q << 30));                          /* [-2^29, 2^29) */
    int32_t x = (int32_t)asr64((int64_t)rem * 1686629713, 30);   /* rad Q30 (pi/2 in Q30) */
    int32_t x2 = (int32_t)mul_q30(x, x);
    int32_t t = ONE_Q30 - x2 / 42;
    t = ONE_Q30 - (int32_t)mul_q30(x2, t) / 20;
    t = ONE_Q30 - (int32_t)mul_q30(x2, t) / 6;
    int64_t s = mul_q30(x, t);
    int32_t c = ONE_Q30 - x2 / 56;
    c = ONE_Q30 - (int32_t)mul_q30(x2, c) / 30;
    c = ONE_Q30 - (int32_t)mul_q30(x2, c) / 12;
    c = ONE_Q30 - (int32_t)mul_q30(x2, c) / 2;
    int32_t sq = (int32_t)asr64(s + 8192, 14), cq = (int32_t)asr64((int64_t)c + 8192, 14);
    switch (q & 3u) {
    case 0: *s_q16 = sq; *c_q16 = cq; break;
    case 1: *s_q16 = cq; *c_q16 = -sq; break;
    case 2: *s_q16 = -sq; *c_q16 = -cq; break;
    default: *s_q16 = -cq; *c_q16 = sq; break;
    }
}

uint32_t ht_fx_isqrt64(uint64_t x) {
    uint64_t r = 0, bit = (uint64_t)1 << 62;
    while (bit > x) bit >>= 2;
    while (bit) {
        if (x >= r + bit) {
            x -= r + bit;
            r = (r >> 1) + bit;
        } else {
            r >>= 1;
        }
        bit >>= 2;
    }
    return (uint32_t)r;
}

static void span(int32_t a0, int32_t ac, int32_t lim, int32_t *lo, int32_t *hi) {
    int32_t l, h;
    if (ac == 0) {
        int in = a0 >= 0 && a0 <= lim;
        l = in ? 0 : HT_FX_W;
        h = in ? HT_FX_W - 1 : -1;
    } else if (ac > 0) {
        l = -fdiv32(a0, ac);
        h = fdiv32(lim - a0, ac);
    } else {
        l = -fdiv32(a0 - lim, ac);
        h = fdiv32(-a0, ac);
    }
    *lo = imax(l, 0);
    *hi = imin(h, HT_FX_W - 1);
}

/* Thesis method for row j: shift the frame by the row's yaw and pitch, rotate it by its roll
 * about the principal point, read row j. Angles relative to the pair's reference. */
static HT_FX_NOINLINE void map_row(const ht_fx_config *cfg, int32_t j, const uint32_t au[3], const uint32_t ref[3],
                                   row_map *m) {
    int32_t d_roll = s32(au[0] - ref[0]), d_pitch = s32(au[1] - ref[1]), d_yaw = s32(au[2] - ref[2]);
    int32_t s, c, lo_r, hi_r;
    ht_fx_sincos((uint32_t)(uint64_t)asr64((int64_t)d_roll * cfg->roll_k, 16), &s, &c);
    int64_t yaw = asr64((int64_t)d_yaw * cfg->yaw_k, 24);
    int64_t pit = asr64((int64_t)d_pitch * cfg->pitch_k, 24);
    int64_t y = (int64_t)cfg->row0_q16 + (int64_t)j * cfg->pitch_q16 - cfg->cy_q16;
    int64_t syx = asr64((int64_t)s * cfg->ratio_yx_q16, 16);
    int64_t sxy = asr64((int64_t)s * cfg->ratio_xy_q16, 16);
    int64_t a0 = cfg->cx_q16 - asr64((int64_t)c * cfg->cx_q16, 16) + asr64(syx * y, 16) + yaw;
    int64_t s0 = cfg->cy_q16 + asr64(sxy * cfg->cx_q16, 16) + asr64((int64_t)c * y, 16) - pit;
    m->a0 = clamp_pos(a0);
    m->ac = c;
    m->b0 = clamp_pos(asr64((int64_t)clamp_pos(s0 - cfg->row0_q16) * cfg->inv_pitch_q16, 16));
    m->bc = (int32_t)asr64(-sxy * cfg->inv_pitch_q16, 16);
    span(m->a0, m->ac, (HT_FX_W - 1) * 65536, &m->lo, &m->hi);
    span(m->b0, m->bc, (HT_FX_H - 1) * 65536, &lo_r, &hi_r);
    m->lo = imax(m->lo, lo_r);
    m->hi = imin(m->hi, hi_r);
}

/* Bilinear samples (Q8 weights) of frame f along the row's map, Q4 out, columns lo .. hi. */
static HT_FX_NOINLINE void warp_row(const uint8_t *f, const row_map *m, uint16_t *out) {
    int32_t sc = m->a0 + m->lo * m->ac, sr = m->b0 + m->lo * m->bc;
    const int32_t ac = m->ac, bc = m->bc;
    for (int32_t col = m->lo; col <= m->hi; col++) {
        const uint8_t *p = f + (sr >> 16) * HT_FX_W + (sc >> 16); /* sc, sr >= 0 inside the span */
        int32_t fc = (sc >> 8) & 255, fr = (sr >> 8) & 255;
        int32_t top = p[0] * 256 + (p[1] - p[0]) * fc;
        int32_t bot = p[HT_FX_W] * 256 + (p[HT_FX_W + 1] - p[HT_FX_W]) * fc;
        out[col] = (uint16_t)((top * 256 + (bot - top) * fr + 2048) >> 12);
        sc += ac;
        sr += bc;
    }
}

/* Sums over one field row's entries EXPR (column i) in LO .. HI, split at the halves, scaled to Q8. */
#define EMD_SUMS(EXPR, LO, HI, LEFT, RIGHT, SQ, N, SCALE)                                            \
    for (int h = 0; h < 2; h++) {                                                                     \
        int32_t lo_ = imax(LO, h ? HT_FX_HALF : 0), hi_ = imin(HI, h ? HT_FX_W - 2 : HT_FX_HALF - 1); \
        int32_t sum_ = 0; /* at most 76 entries below 2^24 */                                          \
        uint64_t sq_ = 0;                                                                             \
        for (int32_t i = lo_; i <= hi_; i++) {                                                        \
            int32_t e_ = (EXPR);                                                                      \
            sum_ += e_;                                                                               \
            sq_ += (uint64_t)((int64_t)e_ * e_);                                                      \
        }                                                                                             \
        if (hi_ >= lo_) {                                                                             \
            *(h ? &(RIGHT) : &(LEFT)) += (int64_t)sum_ * (SCALE);                                     \
            SQ += sq_ * (uint64_t)((SCALE) * (SCALE));                                                \
            N += (uint32_t)(hi_ - lo_ + 1);                                                           \
        }                                                                                             \
    }

/* EMD entries of one field row from derotated rows a0 = a_j, a1 = a_j+1, b0, b1 (thesis section
 * 3.1, sign as halteres.flow.emd: u > 0 rightward, v > 0 downward): u over columns ulo .. uhi,
 * v over vlo .. vhi, added to the result's sums. */
static HT_FX_NOINLINE void emd_row(const uint16_t *a0, const uint16_t *a1, const uint16_t *b0, const uint16_t *b1,
                                   int32_t ulo, int32_t uhi, int32_t vlo, int32_t vhi, ht_fx_result *r) {
    EMD_SUMS(b0[i + 1] * a0[i] - b0[i] * a0[i + 1], ulo, uhi, r->u_left, r->u_right, r->u_sq, r->n_u, 1)
    EMD_SUMS(b1[i] * a0[i] - b0[i] * a1[i], vlo, vhi, r->v_left, r->v_right, r->v_sq, r->n_v, 1)
}

/* The same for the ROW reference, whose first frame is the raw 8-bit rows: b Q4 times a Q0 is
 * Q4 (entries below 2^20), scaled by 16 (squares by 256) to the Q8 of emd_row. */
static HT_FX_NOINLINE void emd_row_raw(const uint8_t *a0, const uint8_t *a1, const uint16_t *b0, const uint16_t *b1,
                                       int32_t ulo, int32_t uhi, int32_t vlo, int32_t vhi, ht_fx_result *r) {
    EMD_SUMS(b0[i + 1] * a0[i] - b0[i] * a0[i + 1], ulo, uhi, r->u_left, r->u_right, r->u_sq, r->n_u, 16)
    EMD_SUMS(b1[i] * a0[i] - b0[i] * a1[i], vlo, vhi, r->v_left, r->v_right, r->v_sq, r->n_v, 16)
}

/* Contrast normalisation of u (halteres.integrate(normalize="contrast")): over the entries at
 * least two pixels inside the row's u run, the field sum and each frame's response to a shift,
 * sum(D[i] I[i+1] - D[i+1] I[i]) with the five-point slope D (times 12). A raw 8-bit first frame
 * (ROW reference) counts 16x (responses 256x), as its Q4 copy would. */
/* Response over entries lo .. hi of row x (pixels lo - 2 .. hi + 3), the slope window sliding. */
#define RESPONSE(x, lo, hi, out)                                                                    \
    do {                                                                                            \
        int32_t xm2 = (x)[(lo) - 2], xm1 = (x)[(lo) - 1], x0 = (x)[lo], x1 = (x)[(lo) + 1];         \
        int32_t x2 = (x)[(lo) + 2], d0 = 8 * (x1 - xm1) - (x2 - xm2);                              \
        int64_t pos = 0, neg = 0;                                                                   \
        for (int32_t i = lo; i <= hi; i++) {                                                        \
            int32_t x3 = (x)[i + 3], d1 = 8 * (x2 - x0) - (x3 - xm1);                              \
            pos += (int64_t)d0 * x1;                                                                \
            neg += (int64_t)d1 * x0;                                                                \
            d0 = d1, xm1 = x0, x0 = x1, x1 = x2, x2 = x3;                                           \
        }                                                                                           \
        out += pos - neg;                                                                           \
    } while (0)
static HT_FX_NOINLINE void contrast_row(const uint16_t *a, const uint8_t *a_raw, const uint16_t *b, int32_t lo,
                                        int32_t hi, ht_fx_result *r) {
    int64_t sum = 0, ra = 0, rb = 0;
    if (a_raw) {
        for (int32_t i = lo; i <= hi; i++) sum += b[i + 1] * a_raw[i] - b[i] * a_raw[i + 1];
        if (lo <= hi) RESPONSE(a_raw, lo, hi, ra);
        sum *= 16;
        ra *= 256;
    } else {
        for (int32_t i = lo; i <= hi; i++) sum += b[i + 1] * a[i] - b[i] * a[i + 1];
        if (lo <= hi) RESPONSE(a, lo, hi, ra);
    }
    if (lo <= hi) RESPONSE(b, lo, hi, rb);
    r->u_csum += sum;
    r->u_ra += ra;
    r->u_rb += rb;
}

static int32_t l2_q16(int64_t sum, uint64_t sq) {
    uint32_t n = ht_fx_isqrt64(sq);
    return n ? (int32_t)(sum * 65536 / (int64_t)n) : 0;
}

static HT_FX_NOINLINE void finish(ht_fx_result *r, uint32_t frame) {
    r->frame = frame;
    r->u_sum = r->u_left + r->u_right;
    r->v_sum = r->v_left + r->v_right;
    r->u_l2_q16 = l2_q16(r->u_sum, r->u_sq);
    r->v_l2_q16 = l2_q16(r->v_sum, r->v_sq);
    r->u_px_q16 = INT32_MIN;
    if (r->u_ra > 0 && r->u_rb > 0) { /* sqrt(ra rb) as a product of roots: ra rb may pass 2^64 */
        int64_t den = (int64_t)ht_fx_isqrt64((uint64_t)r->u_ra) * ht_fx_isqrt64((uint64_t)r->u_rb);
        int64_t q = den ? r->u_csum * (12 * 65536) / den : 0;
        r->u_px_q16 = den ? (int32_t)(q > INT32_MAX ? INT32_MAX : q < -INT32_MAX ? -INT32_MAX : q) : INT32_MIN;
    }
}

/* Derotate frames A and B to the pair's reference row by row, two rows of each kept, and run the
 * EMD (and the contrast responses) on them. With the ROW reference A stays as captured. */
HT_FX_NOINLINE void ht_fx__process(ht_fx_state *st, int ia, int ib) {
    const ht_fx_slot *A = &st->slot[ia], *B = &st->slot[ib];
    const uint8_t *fa = st->pix + ia * FRAME_BYTES, *fb = st->pix + ib * FRAME_BYTES;
    const int row_ref = st->cfg.reference == HT_FX_REF_ROW;
    ht_fx_result *r = &st->result;
    row_map m;
    int32_t lo[4] = {0, 0, 0, 0}, hi[4] = {HT_FX_W - 1, HT_FX_W - 1, 0, 0}; /* spans: a_j-1, a_j, b_j-1, b_j */
    r->u_left = r->u_right = r->v_left = r->v_right = r->u_csum = r->u_ra = r->u_rb = 0;
    r->u_sq = r->v_sq = 0;
    r->n_u = r->n_v = 0;
    for (int32_t j = 0; j < HT_FX_H; j++) {
        int k = j & 1;
        lo[0] = lo[1], hi[0] = hi[1], lo[2] = lo[3], hi[2] = hi[3];
        if (!row_ref) {
            map_row(&st->cfg, j, A->row_au[j], A->ref_au, &m);
            warp_row(fa, &m, st->warp[k]);
            lo[1] = m.lo, hi[1] = m.hi;
        }
        map_row(&st->cfg, j, B->row_au[j], row_ref ? A->row_au[j] : A->ref_au, &m);
        warp_row(fb, &m, st->warp[2 + k]);
        lo[3] = m.lo, hi[3] = m.hi;
        if (j == 0) continue;
        int32_t ulo = imax(lo[0], lo[2]), uhi = imin(hi[0], hi[2]) - 1;
        int32_t vlo = imax(imax(lo[0], lo[1]), imax(lo[2], lo[3]));
        int32_t vhi = imin(imin(imin(hi[0], hi[1]), imin(hi[2], hi[3])), HT_FX_W - 2);
        if (row_ref)
            emd_row_raw(fa + (j - 1) * HT_FX_W, fa + j * HT_FX_W, st->warp[3 - k], st->warp[2 + k], ulo, uhi, vlo, vhi,
                        r);
        else
            emd_row(st->warp[1 - k], st->warp[k], st->warp[3 - k], st->warp[2 + k], ulo, uhi, vlo, vhi, r);
        if (st->cfg.contrast)
            contrast_row(row_ref ? 0 : st->warp[1 - k], row_ref ? fa + (j - 1) * HT_FX_W : 0, st->warp[3 - k], ulo + 2,
                         uhi - 2, r);
    }
    finish(r, A->seq);
}

