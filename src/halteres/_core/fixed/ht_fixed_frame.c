/* halteres fixed-point on-board core, the frame work: derotation of a pair's rows (the thesis
 * method), the EMD, the contrast responses and the integration (see ht_fixed.h; ht_fixed.c holds
 * the firmware-loop API, the gyro and the frame bookkeeping). Same rules as ht_fixed.c: no signed
 * overflow, no shift of a negative number; the Python model halteres.fixed mirrors every operation. */
#include "ht_fixed.h"
#include <string.h> /* memcpy of 2 and 4 bytes: single loads */

#if defined(__GNUC__)
#define HT_FX_NOINLINE __attribute__((noinline)) /* stage boundaries the instruction counter sees */
#define HT_FX_COPY __builtin_memcpy /* a load even when freestanding (-fno-builtin) */
#else
#define HT_FX_COPY memcpy
#define HT_FX_NOINLINE
#endif

/* The Cortex-M4's DSP extension (ACLE intrinsics) where the target has it; the portable forms compute
 * the same integers. */
#if defined(__ARM_FEATURE_DSP) && defined(__ARM_FEATURE_SIMD32)
#include <arm_acle.h>
#define HT_FX_DSP 1
#else
#define HT_FX_DSP 0
#endif
/* Thumb-2 assembly for the four innermost loops (warp_row, warp_row_beside, acc_uv, contrast_row) where
 * GCC targets the M4 with optimisation on: they compute what the C beside them computes, which the host
 * builds; the emulator (tests/test_fixed_m4.py) checks the M4 build against every vector. */
#if HT_FX_DSP && defined(__GNUC__) && defined(__thumb2__) && defined(__OPTIMIZE__) && HT_FX_W + 1 <= 4095
#define HT_FX_ASM 1 /* -O0 keeps the C: the loops need 14 registers; 4095: ldrb's immediate offset */
#else
#define HT_FX_ASM 0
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
    *lo = imin(imax(l, 0), HT_FX_W); /* an empty span stays near the row: lo * ac cannot overflow */
    *hi = imax(imin(h, HT_FX_W - 1), -1);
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

/* Both frames' pixel i of an interleaved row: a_i in the low half, b_i in the high. */
static uint32_t pair_at(const uint16_t *w, int32_t i) {
    uint32_t x;
    HT_FX_COPY(&x, w + 2 * i, 4); /* one load (unaligned loads are fine on the M4 and the host) */
    return x;
}

/* a_i b_j - b_i a_j for the pairs x = (a_i, b_i), y = (a_j, b_j): an EMD entry (SMUSDX). */
static int32_t cross(uint32_t x, uint32_t y) {
#if HT_FX_DSP
    return __smusdx((int16x2_t)x, (int16x2_t)y);
#else
    return (int32_t)(x & 0xFFFFu) * (int32_t)(y >> 16) - (int32_t)(x >> 16) * (int32_t)(y & 0xFFFFu);
#endif
}

#if !HT_FX_ASM
/* One bilinear sample (Q8 weights) at source position (sc, sr), Q16, Q4 out: (the four taps times their
 * weights + 2048) >> 12 (the same integer in either order of the two interpolations). */
static uint32_t bilinear(const uint8_t *f, int32_t sc, int32_t sr) {
    const uint8_t *p = f + (sr >> 16) * HT_FX_W + (sc >> 16); /* sc, sr >= 0 inside the span */
    uint32_t fc = ((uint32_t)sc >> 8) & 255u, fr = ((uint32_t)sr >> 8) & 255u;
    uint32_t top = p[0] * (256u - fc) + p[1] * fc, bot = p[HT_FX_W] * (256u - fc) + p[HT_FX_W + 1] * fc;
    return (top * (256u - fr) + bot * fr + 2048u) >> 12;
}
#endif

#if HT_FX_ASM
/* bilinear() in Thumb-2, for the pixel at (sc, sr): leaves the Q4 sample in t1; t0, t2, t3 scratch. */
#define HT_FX_BILINEAR                                                                                                 \
    "asr    %[t0], %[sr], #16\n\t"                                                                                    \
    "mla    %[t0], %[t0], %[stride], %[f]\n\t"                                                                        \
    "add    %[t0], %[t0], %[sc], asr #16\n\t" /* the top left tap */                                                  \
    "ubfx   %[t3], %[sc], #8, #8\n\t"         /* fc */                                                                \
    "ldrb   %[t1], [%[t0]]\n\t"                                                                                       \
    "ldrb   %[t2], [%[t0], #1]\n\t"                                                                                   \
    "sub    %[t2], %[t2], %[t1]\n\t"                                                                                  \
    "lsl    %[t1], %[t1], #8\n\t"                                                                                     \
    "mla    %[t1], %[t2], %[t3], %[t1]\n\t" /* top */                                                                 \
    "ldrb   %[t2], [%[t0], %[w]]\n\t"                                                                                 \
    "ldrb   %[t0], [%[t0], %[w1]]\n\t"                                                                                \
    "sub    %[t0], %[t0], %[t2]\n\t"                                                                                  \
    "lsl    %[t2], %[t2], #8\n\t"                                                                                     \
    "mla    %[t2], %[t0], %[t3], %[t2]\n\t" /* bottom */                                                              \
    "ubfx   %[t3], %[sr], #8, #8\n\t"       /* fr */                                                                  \
    "sub    %[t2], %[t2], %[t1]\n\t"                                                                                  \
    "add    %[t1], %[half], %[t1], lsl #8\n\t"                                                                        \
    "mla    %[t1], %[t2], %[t3], %[t1]\n\t"                                                                           \
    "lsr    %[t1], %[t1], #12\n\t"
#endif

/* Frame f derotated along the row's map, columns lo .. hi, to every second entry of out (frame A's
 * or B's lane of an interleaved row). */
static HT_FX_NOINLINE void warp_row(const uint8_t *f, const row_map *m, uint16_t *out) {
    int32_t sc = m->a0 + m->lo * m->ac, sr = m->b0 + m->lo * m->bc;
    const int32_t ac = m->ac, bc = m->bc;
    uint16_t *o = out + 2 * m->lo;
#if HT_FX_ASM
    int32_t n = m->hi - m->lo + 1;
    uint32_t t0, t1, t2, t3, stride = HT_FX_W, half = 2048u; /* rounding, folded into a multiply-add */
    if (n > 0)
        __asm__ volatile("1:\n\t" HT_FX_BILINEAR "strh   %[t1], [%[o]], #4\n\t"
                                                  "add    %[sc], %[sc], %[ac]\n\t"
                                                  "add    %[sr], %[sr], %[bc]\n\t"
                                                  "subs   %[n], %[n], #1\n\t"
                                                  "bne    1b\n\t"
                         : [sc] "+r"(sc), [sr] "+r"(sr), [o] "+r"(o), [n] "+r"(n), [t0] "=&r"(t0), [t1] "=&r"(t1),
                           [t2] "=&r"(t2), [t3] "=&r"(t3)
                         : [f] "r"(f), [ac] "r"(ac), [bc] "r"(bc), [stride] "r"(stride), [half] "r"(half),
                           [w] "i"(HT_FX_W), [w1] "i"(HT_FX_W + 1)
                         : "cc", "memory");
#else
    const uint16_t *const end = out + 2 * (m->hi + 1);
    for (; o < end; o += 2, sc += ac, sr += bc) *o = (uint16_t)bilinear(f, sc, sr);
#endif
}

/* The ROW reference: frame B derotated along the map as warp_row, and beside it frame A's row as captured
 * (Q4: 16 times its 8 bits, as its sums and responses count), one word per column. Columns outside B's
 * span are left alone: no EMD entry reads them. */
static HT_FX_NOINLINE void warp_row_beside(const uint8_t *f, const row_map *m, const uint8_t *a, uint16_t *out) {
    int32_t sc = m->a0 + m->lo * m->ac, sr = m->b0 + m->lo * m->bc;
    const int32_t ac = m->ac, bc = m->bc;
#if HT_FX_ASM
    int32_t n = m->lo - m->hi - 1; /* counts up to 0; the addresses are taken from the ends */
    const uint8_t *aend = a + m->hi + 1;
    uint16_t *oend = out + 2 * (m->hi + 1);
    uint32_t t0, t1, t2, t3, stride = HT_FX_W, half = 2048u; /* rounding, folded into a multiply-add */
    if (n < 0)
        __asm__ volatile("1:\n\t" HT_FX_BILINEAR "ldrb   %[t0], [%[aend], %[n]]\n\t"
                                                  "lsl    %[t0], %[t0], #4\n\t"
                                                  "orr    %[t1], %[t0], %[t1], lsl #16\n\t"
                                                  "str    %[t1], [%[oend], %[n], lsl #2]\n\t"
                                                  "add    %[sc], %[sc], %[ac]\n\t"
                                                  "add    %[sr], %[sr], %[bc]\n\t"
                                                  "adds   %[n], %[n], #1\n\t"
                                                  "bne    1b\n\t"
                         : [sc] "+r"(sc), [sr] "+r"(sr), [n] "+r"(n), [t0] "=&r"(t0), [t1] "=&r"(t1), [t2] "=&r"(t2),
                           [t3] "=&r"(t3)
                         : [f] "r"(f), [ac] "r"(ac), [bc] "r"(bc), [stride] "r"(stride), [half] "r"(half),
                           [aend] "r"(aend), [oend] "r"(oend), [w] "i"(HT_FX_W), [w1] "i"(HT_FX_W + 1)
                         : "cc", "memory");
#else
    const uint8_t *ap = a + m->lo, *const end = a + m->hi + 1;
    uint16_t *o = out + 2 * m->lo;
    for (; ap < end; ap++, o += 2, sc += ac, sr += bc) {
        uint32_t x = (uint32_t)*ap * 16u | bilinear(f, sc, sr) << 16;
        HT_FX_COPY(o, &x, 4);
    }
#endif
}

/* Sums of one field row's entries (Q8), accumulated per half row: each below 2^24, at most 76 a half. */
typedef struct {
    int32_t u, v;
    uint64_t uu, vv;
} emd_acc;

static void acc_u(const uint16_t *w0, int32_t lo, int32_t hi, emd_acc *s) {
    int32_t sum = 0;
    uint64_t sq = 0;
    for (int32_t i = lo; i <= hi; i++) {
        int32_t e = cross(pair_at(w0, i), pair_at(w0, i + 1));
        sum += e;
        sq += (uint64_t)((int64_t)e * e);
    }
    s->u += sum, s->uu += sq;
}

static void acc_v(const uint16_t *w0, const uint16_t *w1, int32_t lo, int32_t hi, emd_acc *s) {
    int32_t sum = 0;
    uint64_t sq = 0;
    for (int32_t i = lo; i <= hi; i++) {
        int32_t e = cross(pair_at(w0, i), pair_at(w1, i));
        sum += e;
        sq += (uint64_t)((int64_t)e * e);
    }
    s->v += sum, s->vv += sq;
}

/* u and v together where both are wanted: one load of row j - 1 serves u_i, u_i+1 and v_i. */
static void acc_uv(const uint16_t *w0, const uint16_t *w1, int32_t lo, int32_t hi, emd_acc *s) {
    int32_t su = 0, sv = 0;
    uint64_t qu = 0, qv = 0;
    uint32_t x = pair_at(w0, lo);
    int32_t i = lo;
#if HT_FX_ASM
    int32_t n = (hi - lo + 1) / 2; /* two columns a turn */
    if (n > 0) {
        const uint16_t *p0 = w0 + 2 * (lo + 1), *p1 = w1 + 2 * lo;
        uint32_t y, z, e, qul = 0, quh = 0, qvl = 0, qvh = 0;
        __asm__ volatile("1:\n\t"
                         "ldr    %[y], [%[p0]], #4\n\t"
                         "ldr    %[z], [%[p1]], #4\n\t"
                         "smusdx %[e], %[x], %[y]\n\t"
                         "smusdx %[z], %[x], %[z]\n\t"
                         "add    %[su], %[su], %[e]\n\t"
                         "add    %[sv], %[sv], %[z]\n\t"
                         "smlal  %[qul], %[quh], %[e], %[e]\n\t"
                         "smlal  %[qvl], %[qvh], %[z], %[z]\n\t"
                         "ldr    %[x], [%[p0]], #4\n\t"
                         "ldr    %[z], [%[p1]], #4\n\t"
                         "smusdx %[e], %[y], %[x]\n\t"
                         "smusdx %[z], %[y], %[z]\n\t"
                         "add    %[su], %[su], %[e]\n\t"
                         "add    %[sv], %[sv], %[z]\n\t"
                         "smlal  %[qul], %[quh], %[e], %[e]\n\t"
                         "smlal  %[qvl], %[qvh], %[z], %[z]\n\t"
                         "subs   %[n], %[n], #1\n\t"
                         "bne    1b\n\t"
                         : [x] "+r"(x), [su] "+r"(su), [sv] "+r"(sv), [qul] "+r"(qul), [quh] "+r"(quh),
                           [qvl] "+r"(qvl), [qvh] "+r"(qvh), [p0] "+r"(p0), [p1] "+r"(p1), [n] "+r"(n), [y] "=&r"(y),
                           [z] "=&r"(z), [e] "=&r"(e)
                         :
                         : "cc", "memory");
        qu = (uint64_t)quh << 32 | qul;
        qv = (uint64_t)qvh << 32 | qvl;
        i = lo + 2 * ((hi - lo + 1) / 2);
    }
#endif
    for (; i <= hi; i++) {
        uint32_t y = pair_at(w0, i + 1);
        int32_t eu = cross(x, y), ev = cross(x, pair_at(w1, i));
        su += eu, sv += ev;
        qu += (uint64_t)((int64_t)eu * eu);
        qv += (uint64_t)((int64_t)ev * ev);
        x = y;
    }
    s->u += su, s->v += sv, s->uu += qu, s->vv += qv;
}

/* EMD entries of one field row from the interleaved derotated rows w0 (row j - 1) and w1 (row j)
 * (thesis section 3.1, sign as halteres.flow.emd: u > 0 rightward, v > 0 downward):
 * u_i = b0[i+1] a0[i] - b0[i] a0[i+1] over columns ulo .. uhi, v_i = b1[i] a0[i] - b0[i] a1[i] over
 * vlo .. vhi, added to the result's sums, each half row (the middle column to the right) apart. */
static HT_FX_NOINLINE void emd_row(const uint16_t *w0, const uint16_t *w1, int32_t ulo, int32_t uhi, int32_t vlo,
                                   int32_t vhi, ht_fx_result *r) {
    for (int h = 0; h < 2; h++) {
        int32_t first = h ? HT_FX_HALF : 0, last = h ? HT_FX_W - 2 : HT_FX_HALF - 1;
        int32_t ul = imax(ulo, first), uh = imin(uhi, last), vl = imax(vlo, first), vh = imin(vhi, last);
        int32_t il = imax(ul, vl), ih = imin(uh, vh);
        emd_acc s = {0, 0, 0, 0};
        if (il <= ih) { /* both over il .. ih; each alone before and after */
            acc_uv(w0, w1, il, ih, &s);
            acc_u(w0, ul, il - 1, &s);
            acc_u(w0, ih + 1, uh, &s);
            acc_v(w0, w1, vl, il - 1, &s);
            acc_v(w0, w1, ih + 1, vh, &s);
        } else {
            acc_u(w0, ul, uh, &s);
            acc_v(w0, w1, vl, vh, &s);
        }
        if (uh >= ul) {
            *(h ? &r->u_right : &r->u_left) += s.u;
            r->u_sq += s.uu;
            r->n_u += (uint32_t)(uh - ul + 1);
        }
        if (vh >= vl) {
            *(h ? &r->v_right : &r->v_left) += s.v;
            r->v_sq += s.vv;
            r->n_v += (uint32_t)(vh - vl + 1);
        }
    }
}

/* Contrast normalisation of u (halteres.integrate(normalize="contrast")): over the entries lo .. hi
 * (at least two pixels inside the row's u run), the field sum and each frame's response to a shift,
 * R = sum(D[i] x[i+1] - D[i+1] x[i]) with the five-point slope D[i] = 8 (x[i+1] - x[i-1]) -
 * (x[i+2] - x[i-2]) (times 12). Expanded, R = 2 sum_lo^hi E[m] H[m] + 2 (x[lo-1] E[lo] - x[hi] E[hi+1])
 * + a dozen products at the ends, with E[m] = x[m] - x[m+2] and H[m] = 8 x[m] - x[m-1] (both fit 16
 * bits): one dual multiply-accumulate per entry gives both frames (SMLALD their sum, SMLSLD their
 * difference). The same integer as the slope form, which the Python model computes. */
static int64_t px(const uint16_t *w, int lane, int32_t m) { return w[2 * m + lane]; }
static int64_t lag(const uint16_t *w, int lane, int d, int32_t m) { return px(w, lane, m) * px(w, lane, m + d); }
static int64_t ends(const uint16_t *w, int lane, int32_t lo, int32_t hi) {
    int64_t e = 2 * (px(w, lane, lo - 1) * (px(w, lane, lo) - px(w, lane, lo + 2)) -
                     px(w, lane, hi) * (px(w, lane, hi + 1) - px(w, lane, hi + 3)));
    e += 8 * (lag(w, lane, 0, hi + 1) - lag(w, lane, 0, lo));
    e -= lag(w, lane, 1, lo - 1) + lag(w, lane, 1, hi + 1) - lag(w, lane, 1, lo) - lag(w, lane, 1, hi);
    e -= 8 * (lag(w, lane, 2, lo - 1) - lag(w, lane, 2, hi));
    e += lag(w, lane, 3, lo - 2) + lag(w, lane, 3, lo - 1) - lag(w, lane, 3, hi - 1) - lag(w, lane, 3, hi);
    return e;
}
static HT_FX_NOINLINE void contrast_row(const uint16_t *w, int32_t lo, int32_t hi, int64_t sum, ht_fx_result *r) {
    if (lo > hi) return;
    int64_t both = 0, diff = 0; /* sum_m E[m] H[m] of frame A plus, and minus, frame B's */
#if HT_FX_DSP
    uint32_t xm1 = pair_at(w, lo - 1), x0 = pair_at(w, lo), x1 = pair_at(w, lo + 1);
    int32_t m = lo;
#if HT_FX_ASM
    int32_t n = (hi - lo + 1) / 4; /* four entries a turn, the four registers of x[m-1] .. x[m+2] in rotation */
    if (n > 0) {
        const uint16_t *p = w + 2 * (lo + 2);
        uint32_t x2, e, h, bl = 0, bh = 0, dl = 0, dh = 0;
#define HT_FX_STEP(A, B, C, D)                                                                                         \
    "ldr    %[" #D "], [%[p]], #4\n\t"                                                                                \
    "ssub16 %[e], %[" #B "], %[" #D "]\n\t"                                                                           \
    "lsl    %[h], %[" #B "], #3\n\t"                                                                                  \
    "ssub16 %[h], %[h], %[" #A "]\n\t"                                                                                \
    "smlald %[bl], %[bh], %[e], %[h]\n\t"                                                                             \
    "smlsld %[dl], %[dh], %[e], %[h]\n\t"
        __asm__ volatile("1:\n\t" HT_FX_STEP(a, b, c, d) HT_FX_STEP(b, c, d, a) HT_FX_STEP(c, d, a, b)
                             HT_FX_STEP(d, a, b, c) "subs   %[n], %[n], #1\n\t"
                                                    "bne    1b\n\t"
                         : [a] "+r"(xm1), [b] "+r"(x0), [c] "+r"(x1), [d] "=&r"(x2), [bl] "+r"(bl), [bh] "+r"(bh),
                           [dl] "+r"(dl), [dh] "+r"(dh), [p] "+r"(p), [n] "+r"(n), [e] "=&r"(e), [h] "=&r"(h)
                         :
                         : "cc", "memory");
#undef HT_FX_STEP
        both = (int64_t)((uint64_t)bh << 32 | bl);
        diff = (int64_t)((uint64_t)dh << 32 | dl);
        m = lo + 4 * ((hi - lo + 1) / 4);
    }
#endif
    for (; m <= hi; m++) {
        uint32_t x2 = pair_at(w, m + 2);
        int16x2_t e = __ssub16((int16x2_t)x0, (int16x2_t)x2);          /* x[m] - x[m+2] */
        int16x2_t h = __ssub16((int16x2_t)(x0 << 3), (int16x2_t)xm1); /* 8 x[m] - x[m-1]: 8 x < 2^16 a half */
        both = __smlald(e, h, both);
        diff = __smlsld(e, h, diff);
        xm1 = x0, x0 = x1, x1 = x2;
    }
#else
    for (int32_t m = lo; m <= hi; m++) {
        int64_t ea = px(w, 0, m) - px(w, 0, m + 2), eb = px(w, 1, m) - px(w, 1, m + 2);
        int64_t ta = ea * (8 * px(w, 0, m) - px(w, 0, m - 1)), tb = eb * (8 * px(w, 1, m) - px(w, 1, m - 1));
        both += ta + tb;
        diff += ta - tb;
    }
#endif
    r->u_csum += sum;
    r->u_ra += (both + diff) + ends(w, 0, lo, hi); /* 2 x frame A's sum */
    r->u_rb += (both - diff) + ends(w, 1, lo, hi);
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
 * EMD (and the contrast responses) on them. With the ROW reference A stays as captured (in Q4, 16
 * times its 8 bits, as its sums and responses count). */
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
        uint16_t *w1 = st->warp[j & 1], *w0 = st->warp[1 - (j & 1)];
        lo[0] = lo[1], hi[0] = hi[1], lo[2] = lo[3], hi[2] = hi[3];
        if (row_ref) {
            map_row(&st->cfg, j, B->row_au[j], A->row_au[j], &m);
            warp_row_beside(fb, &m, fa + j * HT_FX_W, w1);
        } else {
            map_row(&st->cfg, j, A->row_au[j], A->ref_au, &m);
            warp_row(fa, &m, w1);
            lo[1] = m.lo, hi[1] = m.hi;
            map_row(&st->cfg, j, B->row_au[j], A->ref_au, &m);
            warp_row(fb, &m, w1 + 1);
        }
        lo[3] = m.lo, hi[3] = m.hi;
        if (j == 0) continue;
        int32_t ulo = imax(lo[0], lo[2]), uhi = imin(hi[0], hi[2]) - 1;
        int32_t vlo = imax(imax(lo[0], lo[1]), imax(lo[2], lo[3]));
        int32_t vhi = imin(imin(imin(hi[0], hi[1]), imin(hi[2], hi[3])), HT_FX_W - 2);
        int64_t before = r->u_left + r->u_right;
        emd_row(w0, w1, ulo, uhi, vlo, vhi, r);
        if (st->cfg.contrast && ulo + 2 <= uhi - 2) /* the row's u sum less its two entries at each end */
            contrast_row(w0, ulo + 2, uhi - 2,
                         r->u_left + r->u_right - before -
                             (int64_t)(cross(pair_at(w0, ulo), pair_at(w0, ulo + 1)) +
                                       cross(pair_at(w0, ulo + 1), pair_at(w0, ulo + 2))) -
                             (cross(pair_at(w0, uhi - 1), pair_at(w0, uhi)) + cross(pair_at(w0, uhi), pair_at(w0, uhi + 1))),
                         r);
    }
    finish(r, A->seq);
}
