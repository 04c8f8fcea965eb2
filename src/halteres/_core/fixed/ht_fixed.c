/* halteres fixed-point on-board core: the firmware-loop API, the gyro and the frame bookkeeping
 * (see ht_fixed.h for the API and the Q formats; ht_fixed_frame.c does the work on a frame pair).
 *
 * No signed overflow, no shift of a negative number, no out-of-range conversion: signed right
 * shifts go through asr64 (floor division by a power of two, well defined for every value), and
 * uint32 differences become signed through s32. The Python model halteres.fixed mirrors every
 * operation here; change both together. */
#include "ht_fixed.h"
#include <string.h> /* memcpy: the one library call (freestanding GCC code needs it anyway) */

#if defined(__GNUC__)
#define HT_FX_NOINLINE __attribute__((noinline)) /* stage boundaries the instruction counter sees */
#else
#define HT_FX_NOINLINE
#endif

enum { SLOT_EMPTY = 0, SLOT_RECEIVING, SLOT_COMPLETE, SLOT_READY, SLOT_BAD };
#define FRAME_BYTES (HT_FX_W * HT_FX_H)

static int32_t s32(uint32_t x) { return x <= 0x7FFFFFFFu ? (int32_t)x : -(int32_t)(~x) - 1; }
static int64_t asr64(int64_t x, int s) { return x >= 0 ? x >> s : ~((~x) >> s); }
static int in(int32_t x, int32_t lo, int32_t hi) { return x >= lo && x <= hi; }
static int cfg_ok(const ht_fx_config *c) { /* the ranges the overflow bounds of docs/embedded.md assume */
    const int32_t big = 1 << 24, b20 = 1 << 20;
    return in(c->bias_q4[0], -b20, b20) && in(c->bias_q4[1], -b20, b20) && in(c->bias_q4[2], -b20, b20) &&
           in(c->yaw_k, -big, big) && in(c->pitch_k, -big, big) && in(c->roll_k, -big, big) &&
           in(c->ratio_yx_q16, 1, 4 * 65536) && in(c->ratio_xy_q16, 1, 4 * 65536) && in(c->cx_q16, -big, big) &&
           in(c->cy_q16, -big, big) && in(c->row0_q16, -big, big) && in(c->pitch_q16, 1, big / HT_FX_H) &&
           in(c->inv_pitch_q16, 1, 65536) && in(c->reference, HT_FX_REF_MEAN, HT_FX_REF_ROW) && in(c->contrast, 0, 1);
}

int ht_fx_init(ht_fx_state *st, const ht_fx_config *cfg) {
    uint8_t *p = (uint8_t *)st;
    for (uint32_t i = 0; i < sizeof *st; i++) p[i] = 0;
    if (!cfg_ok(cfg)) return HT_FX_ECONFIG;
    st->cfg = *cfg;
    st->cur = -1;
    st->last_row = -1;
    return HT_FX_OK;
}

/* Angle (AU) at time t from the gyro history: 0 done, 1 not yet (t after the newest sample),
 * -1 never (t before the oldest kept sample). The rate is linear between samples. */
static int angle_at(const ht_fx_state *st, uint32_t t, uint32_t au[3]) {
    if (st->ring_n == 0) return 1;
    uint32_t k = st->ring_head, i = 0;
    const ht_fx_gyro_entry *e = &st->ring[k], *nx = 0;
    int32_t d = s32(t - e->t_us);
    if (d > 0) return 1;
    while (d < 0) {
        if (++i >= st->ring_n) return -1;
        nx = e;
        k = k ? k - 1 : HT_FX_RING - 1;
        e = &st->ring[k];
        d = s32(t - e->t_us);
    }
    if (d == 0 || !nx) {
        for (int a = 0; a < 3; a++) au[a] = e->au[a];
        return 0;
    }
    uint32_t dt = (uint32_t)s32(nx->t_us - e->t_us); /* 1 .. HT_FX_MAX_GAP_US */
    uint32_t w = ((uint32_t)d << 16) / dt;            /* Q16 fraction of the step */
    for (int a = 0; a < 3; a++) {
        int64_t inc = 2 * (int64_t)e->rate_q4[a] * d + asr64((int64_t)(nx->rate_q4[a] - e->rate_q4[a]) * d * w, 16);
        au[a] = e->au[a] + (uint32_t)(uint64_t)asr64(inc + e->au_lo[a], 8); /* bits 8..39 of acc + inc */
    }
    return 0;
}

/* The lowest-numbered pair of adjacent ready frames not produced yet; one per call (a frame that
 * became ready sets maybe_pair, which stays set until no pair is left). */
static int try_pair(ht_fx_state *st) {
    int best = -1, best_b = -1;
    int32_t best_d = 0;
    for (int i = 0; i < 3; i++) {
        if (st->slot[i].status != SLOT_READY) continue;
        int32_t d = s32(st->slot[i].seq - st->pair_next);
        if (d < 0 || (best >= 0 && d >= best_d)) continue;
        for (int j = 0; j < 3; j++) {
            if (st->slot[j].status == SLOT_READY && st->slot[j].seq == st->slot[i].seq + 1u) {
                best = i;
                best_b = j;
                best_d = d;
            }
        }
    }
    if (best < 0) {
        st->maybe_pair = 0;
        return HT_FX_OK;
    }
    ht_fx__process(st, best, best_b);
    st->pair_next = st->slot[best].seq + 1u;
    st->pairs_done++;
    return HT_FX_RESULT;
}

static void mark_bad(ht_fx_state *st, ht_fx_slot *s) {
    s->status = SLOT_BAD;
    st->frames_bad++;
}

/* Row angles as the gyro covers them, then the frame's reference. */
static HT_FX_NOINLINE int resolve(ht_fx_state *st) {
    for (int i = 0; i < 3; i++) {
        ht_fx_slot *s = &st->slot[i];
        if (s->status != SLOT_RECEIVING && s->status != SLOT_COMPLETE) continue;
        while (s->resolved < s->received) {
            int r = angle_at(st, s->row_t[s->resolved], s->row_au[s->resolved]);
            if (r > 0) break;
            if (r < 0) {
                mark_bad(st, s);
                break;
            }
            s->resolved++;
        }
        if (s->status == SLOT_COMPLETE && s->resolved == HT_FX_H) {
            /* The reference: the angle at the frame's mean row time, interpolated between the two
             * rows around it (no gyro history needed). */
            uint32_t sum = 0; /* each offset < 2^24 (HT_FX_MAX_SPAN_US) */
            for (int j = 1; j < HT_FX_H; j++) sum += s->row_t[j] - s->row_t[0];
            uint32_t off = sum / HT_FX_H;
            int j = 0;
            while (j < HT_FX_H - 2 && s->row_t[j + 1] - s->row_t[0] <= off) j++;
            uint32_t part = off - (s->row_t[j] - s->row_t[0]), dt = s->row_t[j + 1] - s->row_t[j];
            uint32_t w = (uint32_t)(((uint64_t)part << 16) / dt); /* Q16, <= 1 */
            for (int a = 0; a < 3; a++) {
                int32_t d = s32(s->row_au[j + 1][a] - s->row_au[j][a]);
                s->ref_au[a] = s->row_au[j][a] + (uint32_t)(uint64_t)asr64((int64_t)d * w, 16);
            }
            s->status = SLOT_READY;
            st->maybe_pair = 1;
        }
    }
    return st->maybe_pair ? try_pair(st) : HT_FX_OK;
}

int ht_fx_gyro(ht_fx_state *st, uint32_t t_us, const int16_t raw[3]) {
    int32_t r[3];
    for (int a = 0; a < 3; a++) r[a] = (int32_t)raw[a] * 16 - st->cfg.bias_q4[a];
    if (st->gyro_n > 0) {
        int32_t dt = s32(t_us - st->last_t_us);
        if (dt <= 0) return HT_FX_ETIME;
        if (dt > HT_FX_MAX_GAP_US) {
            st->ring_n = 0; /* rows inside the gap can no longer be resolved */
        } else {
            for (int a = 0; a < 3; a++)
                st->acc_q5[a] += (uint64_t)((int64_t)(st->last_rate_q4[a] + r[a]) * dt);
        }
    }
    st->ring_head = st->ring_n ? (st->ring_head + 1) % HT_FX_RING : 0;
    if (st->ring_n < HT_FX_RING) st->ring_n++;
    ht_fx_gyro_entry *e = &st->ring[st->ring_head];
    e->t_us = t_us;
    for (int a = 0; a < 3; a++) {
        e->rate_q4[a] = r[a];
        e->au[a] = (uint32_t)(st->acc_q5[a] >> 8);
        e->au_lo[a] = (uint8_t)(st->acc_q5[a] & 255u);
        st->last_rate_q4[a] = r[a];
    }
    st->last_t_us = t_us;
    if (st->gyro_n < 0xFFFFFFFFu) st->gyro_n++;
    return resolve(st);
}

int ht_fx_row(ht_fx_state *st, int32_t row, uint32_t t_us, const uint8_t *pixels) {
    if (row < 0 || row >= HT_FX_H) return HT_FX_EROW;
    if (st->cur < 0 || row <= st->last_row) { /* a new frame */
        if (st->cur >= 0 && st->slot[st->cur].status == SLOT_RECEIVING) mark_bad(st, &st->slot[st->cur]);
        st->cur = st->cur < 0 ? 0 : (st->cur + 1) % 3;
        ht_fx_slot *n = &st->slot[st->cur];
        n->seq = st->seq_next++;
        n->received = 0;
        n->resolved = 0;
        n->status = SLOT_RECEIVING;
    }
    st->last_row = row;
    ht_fx_slot *s = &st->slot[st->cur];
    if (s->status == SLOT_RECEIVING) {
        if (row != s->received || (row > 0 && s32(t_us - s->row_t[row - 1]) <= 0)) {
            mark_bad(st, s); /* a dropped row, or time going backwards */
        } else {
            memcpy(st->pix + st->cur * FRAME_BYTES + row * HT_FX_W, pixels, HT_FX_W);
            s->row_t[row] = t_us;
            s->received++;
            if (s->received == HT_FX_H) {
                if (s32(t_us - s->row_t[0]) >= HT_FX_MAX_SPAN_US) mark_bad(st, s);
                else s->status = SLOT_COMPLETE;
            }
        }
    }
    return resolve(st);
}
