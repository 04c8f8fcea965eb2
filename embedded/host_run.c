/* Host driver for the fixed-point core: runs a test vector (embedded/vectors/NAME.bin) and prints
 * one line of 17 integers per frame pair, then "dropped N refused M". Built with
 * -fsanitize=undefined,address by tests/test_fixed_sanitize.py and `make fixed-sanitize`. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include "ht_fixed.h"

static uint32_t rd32(const uint8_t *p) { return p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24; }
static int16_t rd16(const uint8_t *p) { return (int16_t)(uint16_t)(p[0] | p[1] << 8); }

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s VECTOR.bin\n", argv[0]);
        return 2;
    }
    FILE *f = fopen(argv[1], "rb");
    if (!f) {
        perror(argv[1]);
        return 2;
    }
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    uint8_t *buf = malloc((size_t)n);
    if (!buf || fread(buf, 1, (size_t)n, f) != (size_t)n) {
        fprintf(stderr, "%s: cannot read\n", argv[1]);
        return 2;
    }
    fclose(f);
    uint32_t E = rd32(buf + 8);
    int32_t w[HT_FX_CONFIG_WORDS];
    for (int i = 0; i < HT_FX_CONFIG_WORDS; i++) w[i] = (int32_t)rd32(buf + 24 + 4 * i);
    ht_fx_config cfg = {{w[0], w[1], w[2]}, w[3], w[4], w[5], w[6], w[7], w[8], w[9], w[10], w[11], w[12], w[13], w[14]};
    ht_fx_state *st = malloc(sizeof *st);
    if (!st || ht_fx_init(st, &cfg) != HT_FX_OK) {
        fprintf(stderr, "configuration refused\n");
        return 2;
    }
    const uint8_t *p = buf + 24 + 4 * HT_FX_CONFIG_WORDS, *end = buf + n;
    unsigned refused = 0;
    for (uint32_t e = 0; e < E; e++) {
        int r;
        if (p + 16 > end) return 3;
        if (p[0] == 0) {
            int16_t g[3] = {rd16(p + 8), rd16(p + 10), rd16(p + 12)};
            r = ht_fx_gyro(st, rd32(p + 4), g);
            p += 16;
        } else {
            if (p + 8 + HT_FX_W > end) return 3;
            r = ht_fx_row(st, p[1], rd32(p + 4), p + 8);
            p += 8 + HT_FX_W;
        }
        if (r == HT_FX_ETIME) refused++;
        if (r == HT_FX_RESULT) {
            const ht_fx_result *q = &st->result;
            printf("%lu %lld %lld %lld %lld %lld %lld %llu %llu %ld %ld %lu %lu %ld %lld %lld %lld\n", (unsigned long)q->frame,
                   (long long)q->u_sum, (long long)q->v_sum, (long long)q->u_left, (long long)q->u_right,
                   (long long)q->v_left, (long long)q->v_right, (unsigned long long)q->u_sq,
                   (unsigned long long)q->v_sq, (long)q->u_l2_q16, (long)q->v_l2_q16, (unsigned long)q->n_u,
                   (unsigned long)q->n_v, (long)q->u_px_q16, (long long)q->u_csum, (long long)q->u_ra,
                   (long long)q->u_rb);
        }
    }
    printf("dropped %lu refused %u\n", (unsigned long)st->frames_bad, refused);
    free(st);
    free(buf);
    return 0;
}
