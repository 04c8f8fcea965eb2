/* halteres fixed-point on-board core: gyro integration, per-row derotation (the thesis method,
 * the pair's own reference), the Reichardt EMD and its integration, in integers only.
 *
 * Portable C99: <stdint.h> (and memcpy), no float, no libm, no heap, no global state (with Thumb-2 loops
 * where GCC optimises for a Cortex-M4, computing the same integers). All state lives in
 * a caller-owned ht_fx_state. A firmware loop calls ht_fx_gyro() with every gyro sample and
 * ht_fx_row() with every camera row as it arrives; a call that returns 1 has just produced the
 * result of one frame pair in state->result. Q formats, the budget and the memory map:
 * docs/embedded.md. The Python model halteres.fixed computes the same integers.
 *
 * Formats (Qn: n fractional bits):
 *   gyro rate        Q4 LSB            r = 16 * raw - bias_q4            (|r| < 2^20)
 *   gyro angle       Q5 LSB*us, uint64 modular (trapezoid: acc += (r0 + r1) * dt_us)
 *   row angle (AU)   8 LSB*us, uint32 modular: bits 8..39 of the angle accumulator
 *   positions        Q16 pixels (columns, kept rows); weights Q8; roll as a binary angle (2^32/turn)
 *   warped pixel     Q4 intensity, 0..4080, uint16
 *   EMD entry        Q8 intensity^2, |u| <= 4080^2 < 2^24
 *   sums             int64 Q8; squares uint64 Q16; L2-normalised sums Q16 (sum / sqrt(squares))
 * A pair's reference (HT_FX_REF_ROW, the default): each row of the second frame in the orientation of
 * the same row of the first; or (HT_FX_REF_MEAN) the orientation at the mean row time of the first
 * frame, its angle interpolated between the two row angles around that time. */
#ifndef HT_FIXED_H
#define HT_FIXED_H
#include <stdint.h>

#ifndef HT_FX_W
#define HT_FX_W 152 /* pixels per kept row */
#endif
#ifndef HT_FX_H
#define HT_FX_H 30 /* kept rows per frame */
#endif
#ifndef HT_FX_RING
#define HT_FX_RING 20 /* gyro samples kept (20 ms at 1 kHz): a row may arrive up to 19 ms after its capture */
#endif
#define HT_FX_HALF ((HT_FX_W - 1) / 2) /* field columns in the left half (integrate_halves) */
#define HT_FX_MAX_GAP_US 32767         /* a longer gap between gyro samples restarts the gyro history */
#define HT_FX_MAX_SPAN_US 16777216     /* a frame whose rows span longer is refused */

/* Return codes. */
#define HT_FX_OK 0
#define HT_FX_RESULT 1        /* a frame pair's result is in state->result */
#define HT_FX_EROW (-1)       /* row index outside 0 .. HT_FX_H - 1 */
#define HT_FX_ETIME (-2)      /* gyro stamp not after the previous one: sample ignored */
#define HT_FX_ECONFIG (-3)    /* configuration out of range */

/* Camera and gyro constants, as integers (halteres.fixed computes them from a Camera). */
typedef struct {
    int32_t bias_q4[3];    /* gyro bias in 1/16 LSB, camera axes: roll (x), pitch (y), yaw (z) */
    int32_t yaw_k;         /* AU -> Q16 columns: (d * yaw_k) >> 24 */
    int32_t pitch_k;       /* AU -> Q16 sensor rows: (d * pitch_k) >> 24 */
    int32_t roll_k;        /* AU -> binary angle: (d * roll_k) >> 16 */
    int32_t ratio_yx_q16;  /* ifov_y / ifov_x */
    int32_t ratio_xy_q16;  /* ifov_x / ifov_y */
    int32_t cx_q16;        /* principal point column */
    int32_t cy_q16;        /* principal point sensor row */
    int32_t row0_q16;      /* sensor row of kept row 0 */
    int32_t pitch_q16;     /* sensor rows between kept rows */
    int32_t inv_pitch_q16; /* kept rows per sensor row */
    int32_t reference;     /* HT_FX_REF_MEAN or HT_FX_REF_ROW */
    int32_t contrast;      /* 1: also the contrast-normalised u (u_px_q16), 0: not */
} ht_fx_config;

#define HT_FX_CONFIG_WORDS 15
/* References. MEAN: both frames of a pair in the orientation at the mean row time of the first
 * (halteres.derotated_flow's reference="pair"); two warps per pair. ROW: row j of the second frame
 * in the orientation of row j of the first, which is left as captured; one warp per pair. */
#define HT_FX_REF_MEAN 0
#define HT_FX_REF_ROW 1

/* One frame pair's result: the EMD field of frames `frame` and `frame + 1`, derotated to the pair's
 * reference, integrated. */
typedef struct {
    int64_t u_sum, v_sum;       /* Q8 intensity^2 */
    int64_t u_left, u_right;    /* u_sum over the field's left / right columns */
    int64_t v_left, v_right;
    uint64_t u_sq, v_sq;        /* sums of squares, Q16 */
    uint32_t frame;             /* sequence number of the pair's first frame (0 = first frame seen) */
    int32_t u_l2_q16, v_l2_q16; /* sum / sqrt(sum of squares), 0 for an empty or zero field */
    uint32_t n_u, n_v;          /* valid entries */
    int32_t u_px_q16;           /* contrast-normalised u, px/frame Q16; INT32_MIN: not computed or unmeasurable */
    int64_t u_csum, u_ra, u_rb; /* its field sum (Q8) and the two frames' shift responses (x 12, Q8) */
} ht_fx_result;

typedef struct {
    uint32_t t_us;
    int32_t rate_q4[3];
    uint32_t au[3];    /* the angle accumulator at t_us: bits 8..39 (AU) */
    uint8_t au_lo[3];  /* and bits 0..7 */
    uint8_t pad;
} ht_fx_gyro_entry;

typedef struct {
    uint32_t row_t[HT_FX_H];
    uint32_t row_au[HT_FX_H][3];
    uint32_t ref_au[3];
    uint32_t seq;
    uint8_t received; /* rows received in order */
    uint8_t resolved; /* rows whose angle is known */
    uint8_t status;   /* HT_FX_SLOT_* (internal) */
    uint8_t pad;
} ht_fx_slot;

typedef struct {
    ht_fx_config cfg;
    /* Three frames of pixels, one after the other, and one spare row: a bilinear tap with weight
     * zero may read one pixel past a row or one row past a frame. */
    uint8_t pix[3 * HT_FX_W * HT_FX_H + HT_FX_W + 1];
    ht_fx_slot slot[3];
    ht_fx_gyro_entry ring[HT_FX_RING];
    /* Two derotated rows (j - 1 and j, alternating), the pair's frames interleaved: a_i at 2i, b_i at
     * 2i + 1, so one 32-bit word holds both frames' pixel i (the EMD's dual multiplies read it whole). */
    uint16_t warp[2][2 * HT_FX_W];
    uint64_t acc_q5[3];
    int32_t last_rate_q4[3];
    uint32_t last_t_us;
    uint32_t gyro_n;    /* samples ever accepted */
    uint32_t ring_n;    /* samples in the ring */
    uint32_t ring_head; /* index of the newest */
    uint32_t seq_next;  /* sequence number of the next frame */
    uint32_t pair_next; /* lowest first-frame sequence number of a pair not yet produced */
    int32_t cur;        /* slot receiving rows, -1 before the first row */
    int32_t last_row;
    uint32_t maybe_pair; /* a frame became ready since the last pair search found none */
    uint32_t frames_bad;
    uint32_t pairs_done;
    ht_fx_result result;
} ht_fx_state;

/* Initialise `st` with `cfg` (copied). Returns HT_FX_OK or HT_FX_ECONFIG. */
int ht_fx_init(ht_fx_state *st, const ht_fx_config *cfg);

/* One gyro sample: stamp in us (32-bit, wrapping), raw rates in LSB in camera axes (roll, pitch,
 * yaw; remap the sensor's channels before). Returns HT_FX_OK, HT_FX_RESULT or HT_FX_ETIME. */
int ht_fx_gyro(ht_fx_state *st, uint32_t t_us, const int16_t raw[3]);

/* One camera row: kept-row index 0 .. HT_FX_H - 1, capture stamp in us, HT_FX_W pixels. A row
 * index that does not grow starts a new frame; a frame missing a row is dropped (with its pairs).
 * Returns HT_FX_OK, HT_FX_RESULT or HT_FX_EROW. */
int ht_fx_row(ht_fx_state *st, int32_t row, uint32_t t_us, const uint8_t *pixels);

/* Internal (ht_fixed_frame.c): derotate the frames in slots ia and ib, EMD, integrate into st->result. */
void ht_fx__process(ht_fx_state *st, int ia, int ib);

/* Building blocks, public for tests and for the Python model's checks. */
void ht_fx_sincos(uint32_t bam, int32_t *s_q16, int32_t *c_q16);
uint32_t ht_fx_isqrt64(uint64_t x);
#endif
