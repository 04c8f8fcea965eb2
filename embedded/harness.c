/* Bare-metal harness for the fixed-point core on a Cortex-M4 (run under the Unicorn emulator by
 * halteres.fixed.emulate): reads a test vector at VECTOR_IN, feeds its events to the core as a
 * firmware loop would, writes each frame pair's result to RESULTS_OUT, and stops at halt().
 * No libc: memcpy and memset are here because the compiler may call them. */
#include <stddef.h>
#include <stdint.h>
#include "ht_fixed.h"

#define VECTOR_IN ((const uint8_t *)0x60000000u)
#define RESULTS_OUT ((volatile uint32_t *)0x70000000u)
#define N_OUT 17

static ht_fx_state st; /* the core's whole state: the RAM it needs besides the stack */

void *memcpy(void *d, const void *s, size_t n);
void *memset(void *d, int c, size_t n);
void *memcpy(void *d, const void *s, size_t n) { /* word copies when both are aligned, as newlib's */
    uint8_t *dd = d;
    const uint8_t *ss = s;
    if ((((uintptr_t)dd | (uintptr_t)ss) & 3u) == 0) {
        for (; n >= 4; n -= 4, dd += 4, ss += 4) *(uint32_t *)(void *)dd = *(const uint32_t *)(const void *)ss;
    }
    while (n--) *dd++ = *ss++;
    return d;
}
void *memset(void *d, int c, size_t n) {
    uint8_t *dd = d;
    while (n--) *dd++ = (uint8_t)c;
    return d;
}

static uint32_t rd32(const uint8_t *p) { return p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24; }
static int16_t rd16(const uint8_t *p) { return (int16_t)(uint16_t)(p[0] | p[1] << 8); }

/* One result out: the emulator snapshots its instruction counters on entry. */
__attribute__((noinline)) void emit(uint32_t k, const ht_fx_result *r) {
    volatile uint32_t *o = RESULTS_OUT + 4 + 2 * N_OUT * k;
#define PUT(i, x) (o[2 * (i)] = (uint32_t)((uint64_t)(x) & 0xFFFFFFFFu), o[2 * (i) + 1] = (uint32_t)((uint64_t)(x) >> 32))
    PUT(0, (int64_t)r->frame);
    PUT(1, r->u_sum);
    PUT(2, r->v_sum);
    PUT(3, r->u_left);
    PUT(4, r->u_right);
    PUT(5, r->v_left);
    PUT(6, r->v_right);
    PUT(7, r->u_sq);
    PUT(8, r->v_sq);
    PUT(9, (int64_t)r->u_l2_q16);
    PUT(10, (int64_t)r->v_l2_q16);
    PUT(11, (int64_t)r->n_u);
    PUT(12, (int64_t)r->n_v);
    PUT(13, (int64_t)r->u_px_q16);
    PUT(14, r->u_csum);
    PUT(15, r->u_ra);
    PUT(16, r->u_rb);
#undef PUT
}

__attribute__((noinline)) void halt(void) {
    for (;;) __asm__ volatile("bkpt #0");
}

int main(void);
int main(void) {
    const uint8_t *in = VECTOR_IN;
    uint32_t E = rd32(in + 8);
    ht_fx_config cfg;
    int32_t w[HT_FX_CONFIG_WORDS];
    for (int i = 0; i < HT_FX_CONFIG_WORDS; i++) w[i] = (int32_t)rd32(in + 24 + 4 * i);
    cfg.bias_q4[0] = w[0];
    cfg.bias_q4[1] = w[1];
    cfg.bias_q4[2] = w[2];
    cfg.yaw_k = w[3];
    cfg.pitch_k = w[4];
    cfg.roll_k = w[5];
    cfg.ratio_yx_q16 = w[6];
    cfg.ratio_xy_q16 = w[7];
    cfg.cx_q16 = w[8];
    cfg.cy_q16 = w[9];
    cfg.row0_q16 = w[10];
    cfg.pitch_q16 = w[11];
    cfg.inv_pitch_q16 = w[12];
    cfg.reference = w[13];
    cfg.contrast = w[14];
    if (ht_fx_init(&st, &cfg) != HT_FX_OK) {
        RESULTS_OUT[0] = 0xFFFFFFFFu;
        return 1;
    }
    const uint8_t *p = in + 24 + 4 * HT_FX_CONFIG_WORDS;
    uint32_t n = 0, refused = 0;
    for (uint32_t e = 0; e < E; e++) {
        int r;
        if (p[0] == 0) {
            int16_t g[3] = {rd16(p + 8), rd16(p + 10), rd16(p + 12)};
            r = ht_fx_gyro(&st, rd32(p + 4), g);
            p += 16;
        } else {
            r = ht_fx_row(&st, p[1], rd32(p + 4), p + 8);
            p += 8 + HT_FX_W;
        }
        if (r == HT_FX_ETIME) refused++;
        if (r == HT_FX_RESULT) emit(n++, &st.result);
    }
    RESULTS_OUT[0] = n;
    RESULTS_OUT[1] = st.frames_bad;
    RESULTS_OUT[2] = refused;
    return 0;
}

__attribute__((section(".text._start"), noreturn)) void _start(void);
void _start(void) {
    main();
    halt();
    for (;;) {
    }
}
