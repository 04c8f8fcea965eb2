"""The Python model of the fixed-point core: the same integers as ``_core/fixed/ht_fixed.c``.

Every operation mirrors one in the C (same order, same rounding: C's truncating division where
the C divides signed numbers, floor shifts where it shifts through ``asr64``). The per-pixel work
(derotation, EMD) is vectorised with numpy int64, where no intermediate comes near overflow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import RangeError
from ._config import FixedConfig

__all__ = ["RESULT_FIELDS", "FixedModel", "check_config", "isqrt64", "sincos_q16"]

RESULT_FIELDS = (
    "frame", "u_sum", "v_sum", "u_left", "u_right", "v_left", "v_right",
    "u_sq", "v_sq", "u_l2_q16", "v_l2_q16", "n_u", "n_v", "u_px_q16", "u_csum", "u_ra", "u_rb",
)  # fmt: skip
NOT_MEASURED = -(2**31)  # u_px_q16 when not computed or unmeasurable (INT32_MIN)
RING = 20
MAX_GAP_US = 32767
MAX_SPAN_US = 16777216
LIM_POS = 1 << 29
ONE = 1 << 30
M32 = 0xFFFFFFFF
M64 = 0xFFFFFFFFFFFFFFFF
EMPTY, RECEIVING, COMPLETE, READY, BAD = range(5)
OK, RESULT, EROW, ETIME = 0, 1, -1, -2


def _s32(x: int) -> int:
    return ((x & M32) ^ 0x80000000) - 0x80000000


def _tdiv(a: int, b: int) -> int:
    """C's division of signed integers (truncation toward zero)."""
    q = abs(a) // abs(b)
    return q if (a < 0) == (b < 0) else -q


def _clamp(x: int) -> int:
    return max(-LIM_POS, min(LIM_POS, x))


def sincos_q16(bam: int) -> tuple[int, int]:
    """``ht_fx_sincos``: sine and cosine (Q16) of a binary angle (``2**32`` per turn)."""
    bam &= M32
    q = ((bam + 0x20000000) & M32) >> 30
    rem = _s32(bam - (q << 30))
    x = (rem * 1686629713) >> 30
    x2 = (x * x) >> 30
    t = ONE - _tdiv(x2, 42)
    t = ONE - _tdiv((x2 * t) >> 30, 20)
    t = ONE - _tdiv((x2 * t) >> 30, 6)
    s = (x * t) >> 30
    c = ONE - _tdiv(x2, 56)
    c = ONE - _tdiv((x2 * c) >> 30, 30)
    c = ONE - _tdiv((x2 * c) >> 30, 12)
    c = ONE - _tdiv((x2 * c) >> 30, 2)
    sq, cq = (s + 8192) >> 14, (c + 8192) >> 14
    return ((sq, cq), (cq, -sq), (-sq, -cq), (-cq, sq))[q & 3]


def isqrt64(x: int) -> int:
    """``ht_fx_isqrt64``: floor of the square root."""
    return math.isqrt(x)


def check_config(c: FixedConfig) -> None:
    """``cfg_ok`` of the C: the ranges its overflow bounds assume; raises :class:`RangeError`."""
    big, b20 = 1 << 24, 1 << 20
    limits = {
        "bias_q4[0]": (c.bias_q4[0], -b20, b20), "bias_q4[1]": (c.bias_q4[1], -b20, b20),
        "bias_q4[2]": (c.bias_q4[2], -b20, b20), "yaw_k": (c.yaw_k, -big, big), "pitch_k": (c.pitch_k, -big, big),
        "roll_k": (c.roll_k, -big, big), "ratio_yx_q16": (c.ratio_yx_q16, 1, 4 * 65536),
        "ratio_xy_q16": (c.ratio_xy_q16, 1, 4 * 65536), "cx_q16": (c.cx_q16, -big, big),
        "cy_q16": (c.cy_q16, -big, big), "row0_q16": (c.row0_q16, -big, big),
        "pitch_q16": (c.pitch_q16, 1, big // c.height), "inv_pitch_q16": (c.inv_pitch_q16, 1, 65536),
        "reference": (c.reference, 0, 1), "contrast": (c.contrast, 0, 1),
    }  # fmt: skip
    for name, (v, lo, hi) in limits.items():
        if not lo <= v <= hi:
            raise RangeError(f"config.{name} must lie in [{lo}, {hi}]; got {v}")


def _span(a0: int, ac: int, lim: int, width: int) -> tuple[int, int]:
    if ac == 0:
        inside = 0 <= a0 <= lim
        lo, hi = (0, width - 1) if inside else (width, -1)
    elif ac > 0:
        lo, hi = -(a0 // ac), (lim - a0) // ac
    else:
        lo, hi = -((a0 - lim) // ac), (-a0) // ac
    return max(lo, 0), min(hi, width - 1)


@dataclass
class _Slot:
    seq: int = 0
    received: int = 0
    resolved: int = 0
    status: int = EMPTY
    pixels: NDArray[np.uint8] | None = None
    row_t: list[int] | None = None
    row_au: list[tuple[int, int, int]] | None = None
    ref_au: tuple[int, int, int] = (0, 0, 0)


class FixedModel:
    """The core's state machine: feed it :meth:`gyro` samples and :meth:`row` rows, as the C.

    A call that returns 1 has produced one frame pair's result in :attr:`result`, a dict with
    the :data:`RESULT_FIELDS`. ``keep_warped=True`` keeps the last pair's derotated frames (Q4)
    and valid masks in :attr:`warped` (for viewing the effect of the fixed point).
    """

    def __init__(self, config: FixedConfig, *, keep_warped: bool = False) -> None:
        if not isinstance(config, FixedConfig):
            raise TypeError(f"config must be a FixedConfig; got {type(config).__name__}")
        check_config(config)
        self.cfg = config
        self.W, self.H = config.width, config.height
        self.half = (self.W - 1) // 2
        self.keep_warped = keep_warped
        self.slots = [_Slot() for _ in range(3)]
        self.ring: list[tuple[int, tuple[int, int, int], tuple[int, int, int]]] = []
        self.acc = [0, 0, 0]
        self.last_rate = [0, 0, 0]
        self.last_t = 0
        self.gyro_n = 0
        self.seq_next = 0
        self.pair_next = 0
        self.cur = -1
        self.last_row = -1
        self.maybe_pair = False
        self.frames_bad = 0
        self.pairs_done = 0
        self.result: dict[str, int] = {}
        self.warped: tuple[NDArray[np.int64], NDArray[np.bool_], NDArray[np.int64], NDArray[np.bool_]] | None = None

    # -- gyro ------------------------------------------------------------------------------
    def gyro(self, t_us: int, raw: tuple[int, int, int] | NDArray[np.int16]) -> int:
        """``ht_fx_gyro``: one sample (stamp in us, raw LSB in camera axes)."""
        r = tuple(int(raw[a]) * 16 - self.cfg.bias_q4[a] for a in range(3))
        t_us &= M32
        if self.gyro_n > 0:
            dt = _s32(t_us - self.last_t)
            if dt <= 0:
                return ETIME
            if dt > MAX_GAP_US:
                self.ring = []
            else:
                self.acc = [(self.acc[a] + (self.last_rate[a] + r[a]) * dt) & M64 for a in range(3)]
        self.ring.append((t_us, (r[0], r[1], r[2]), (self.acc[0], self.acc[1], self.acc[2])))
        if len(self.ring) > RING:
            del self.ring[0]
        self.last_rate = list(r)
        self.last_t = t_us
        self.gyro_n += 1
        return self._resolve()

    def _angle_at(self, t: int) -> tuple[int, tuple[int, int, int]]:
        if not self.ring:
            return 1, (0, 0, 0)
        i = len(self.ring) - 1
        d = _s32(t - self.ring[i][0])
        if d > 0:
            return 1, (0, 0, 0)
        while d < 0:
            i -= 1
            if i < 0:
                return -1, (0, 0, 0)
            d = _s32(t - self.ring[i][0])
        te, re, ae = self.ring[i]
        if d == 0 or i == len(self.ring) - 1:
            return 0, tuple(((ae[a] >> 8) & M32) for a in range(3))  # type: ignore[return-value]
        tn, rn, _an = self.ring[i + 1]
        dt = _s32(tn - te)
        w = (d << 16) // dt
        au = []
        for a in range(3):
            inc = 2 * re[a] * d + (((rn[a] - re[a]) * d * w) >> 16)
            au.append((((ae[a] + inc) & M64) >> 8) & M32)
        return 0, (au[0], au[1], au[2])

    # -- rows ------------------------------------------------------------------------------
    def row(self, row: int, t_us: int, pixels: NDArray[np.uint8]) -> int:
        """``ht_fx_row``: one camera row (kept-row index, capture stamp in us, W pixels)."""
        if not 0 <= row < self.H:
            return EROW
        t_us &= M32
        if self.cur < 0 or row <= self.last_row:
            if self.cur >= 0 and self.slots[self.cur].status == RECEIVING:
                self._bad(self.slots[self.cur])
            self.cur = 0 if self.cur < 0 else (self.cur + 1) % 3
            self.slots[self.cur] = _Slot(
                seq=self.seq_next & M32,
                status=RECEIVING,
                pixels=np.zeros((self.H, self.W), np.uint8),
                row_t=[0] * self.H,
                row_au=[(0, 0, 0)] * self.H,
            )
            self.seq_next += 1
        self.last_row = row
        s = self.slots[self.cur]
        if s.status == RECEIVING:
            assert s.row_t is not None and s.pixels is not None
            if row != s.received or (row > 0 and _s32(t_us - s.row_t[row - 1]) <= 0):
                self._bad(s)
            else:
                s.pixels[row] = pixels
                s.row_t[row] = t_us
                s.received += 1
                if s.received == self.H:
                    if _s32(t_us - s.row_t[0]) >= MAX_SPAN_US:
                        self._bad(s)
                    else:
                        s.status = COMPLETE
        return self._resolve()

    def _bad(self, s: _Slot) -> None:
        s.status = BAD
        self.frames_bad += 1

    def _resolve(self) -> int:
        for s in self.slots:
            if s.status not in (RECEIVING, COMPLETE):
                continue
            assert s.row_t is not None and s.row_au is not None
            while s.resolved < s.received:
                r, au = self._angle_at(s.row_t[s.resolved])
                if r > 0:
                    break
                if r < 0:
                    self._bad(s)
                    break
                s.row_au[s.resolved] = au
                s.resolved += 1
            if s.status == COMPLETE and s.resolved == self.H:
                rt, ra = s.row_t, s.row_au
                off = (sum((rt[j] - rt[0]) & M32 for j in range(1, self.H)) & M32) // self.H
                j = 0
                while j < self.H - 2 and ((rt[j + 1] - rt[0]) & M32) <= off:
                    j += 1
                part, dt = off - ((rt[j] - rt[0]) & M32), (rt[j + 1] - rt[j]) & M32
                w = (part << 16) // dt
                ref = [(ra[j][a] + ((_s32(ra[j + 1][a] - ra[j][a]) * w) >> 16)) & M32 for a in range(3)]
                s.ref_au = (ref[0], ref[1], ref[2])
                s.status = READY
                self.maybe_pair = True
        return self._try_pair() if self.maybe_pair else OK

    def _try_pair(self) -> int:
        best, best_b, best_d = -1, -1, 0
        for i, si in enumerate(self.slots):
            if si.status != READY:
                continue
            d = _s32(si.seq - self.pair_next)
            if d < 0 or (best >= 0 and d >= best_d):
                continue
            for j, sj in enumerate(self.slots):
                if sj.status == READY and sj.seq == (si.seq + 1) & M32:
                    best, best_b, best_d = i, j, d
        if best < 0:
            self.maybe_pair = False
            return OK
        self._process(self.slots[best], self.slots[best_b])
        self.pair_next = (self.slots[best].seq + 1) & M32
        self.pairs_done += 1
        return RESULT

    # -- derotation, EMD, integration --------------------------------------------------------
    def _map_row(self, j: int, au: tuple[int, int, int], ref: tuple[int, int, int]) -> tuple[int, ...]:
        c_ = self.cfg
        d_roll, d_pitch, d_yaw = (_s32(au[a] - ref[a]) for a in range(3))
        s, c = sincos_q16(((d_roll * c_.roll_k) >> 16) & M32)
        yaw = (d_yaw * c_.yaw_k) >> 24
        pit = (d_pitch * c_.pitch_k) >> 24
        y = c_.row0_q16 + j * c_.pitch_q16 - c_.cy_q16
        syx = (s * c_.ratio_yx_q16) >> 16
        sxy = (s * c_.ratio_xy_q16) >> 16
        a0 = _clamp(c_.cx_q16 - ((c * c_.cx_q16) >> 16) + ((syx * y) >> 16) + yaw)
        s0 = c_.cy_q16 + ((sxy * c_.cx_q16) >> 16) + ((c * y) >> 16) - pit
        b0 = _clamp((_clamp(s0 - c_.row0_q16) * c_.inv_pitch_q16) >> 16)
        bc = (-sxy * c_.inv_pitch_q16) >> 16
        lo, hi = _span(a0, c, (self.W - 1) * 65536, self.W)
        lo_r, hi_r = _span(b0, bc, (self.H - 1) * 65536, self.W)
        return a0, c, b0, bc, max(lo, lo_r), min(hi, hi_r)

    def _warp(self, pixels: NDArray[np.uint8], maps: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        W, H = self.W, self.H
        flat = np.zeros(H * W + W + 1, dtype=np.int64)
        flat[: H * W] = pixels.reshape(-1)
        cols = np.arange(W, dtype=np.int64)[None, :]
        a0, ac, b0, bc, lo, hi = (maps[:, k, None] for k in range(6))
        valid = (cols >= lo) & (cols <= hi)
        sc = np.where(valid, a0 + cols * ac, 0)
        sr = np.where(valid, b0 + cols * bc, 0)
        idx = (sr >> 16) * W + (sc >> 16)
        fc, fr = (sc >> 8) & 255, (sr >> 8) & 255
        p00, p01, p10, p11 = flat[idx], flat[idx + 1], flat[idx + W], flat[idx + W + 1]
        top = p00 * 256 + (p01 - p00) * fc
        bot = p10 * 256 + (p11 - p10) * fc
        out = (top * 256 + (bot - top) * fr + 2048) >> 12
        return np.where(valid, out, 0), valid

    def _process(self, A: _Slot, B: _Slot) -> None:
        assert A.row_au is not None and B.row_au is not None and A.pixels is not None and B.pixels is not None
        if self.cfg.reference == 1:  # ROW: the first frame as captured, Q4
            ma = np.tile(np.array([0, 0, 0, 0, 0, self.W - 1], dtype=np.int64), (self.H, 1))
            mb = np.array([self._map_row(j, B.row_au[j], A.row_au[j]) for j in range(self.H)], dtype=np.int64)
            a, va = A.pixels.astype(np.int64) * 16, np.ones((self.H, self.W), bool)
        else:
            ma = np.array([self._map_row(j, A.row_au[j], A.ref_au) for j in range(self.H)], dtype=np.int64)
            mb = np.array([self._map_row(j, B.row_au[j], A.ref_au) for j in range(self.H)], dtype=np.int64)
            a, va = self._warp(A.pixels, ma)
        b, vb = self._warp(B.pixels, mb)
        if self.keep_warped:
            self.warped = (a, va, b, vb)
        W = self.W
        i = np.arange(W - 1, dtype=np.int64)[None, :]
        lo_a, hi_a, lo_b, hi_b = ma[:, 4, None], ma[:, 5, None], mb[:, 4, None], mb[:, 5, None]
        u = b[:-1, 1:] * a[:-1, :-1] - b[:-1, :-1] * a[:-1, 1:]
        uok = (i >= np.maximum(lo_a, lo_b)[:-1]) & (i <= np.minimum(hi_a, hi_b)[:-1] - 1)
        v = b[1:, :-1] * a[:-1, :-1] - b[:-1, :-1] * a[1:, :-1]
        vlo = np.maximum(np.maximum(lo_a[:-1], lo_a[1:]), np.maximum(lo_b[:-1], lo_b[1:]))
        vhi = np.minimum(np.minimum(hi_a[:-1], hi_a[1:]), np.minimum(hi_b[:-1], hi_b[1:]))
        vok = (i >= vlo) & (i <= vhi)
        u = np.where(uok, u, 0)
        v = np.where(vok, v, 0)
        r = {
            "frame": A.seq,
            "u_left": int(u[:, : self.half].sum()),
            "u_right": int(u[:, self.half :].sum()),
            "v_left": int(v[:, : self.half].sum()),
            "v_right": int(v[:, self.half :].sum()),
            "u_sq": int((u * u).sum()),
            "v_sq": int((v * v).sum()),
            "n_u": int(uok.sum()),
            "n_v": int(vok.sum()),
        }
        r["u_sum"] = r["u_left"] + r["u_right"]
        r["v_sum"] = r["v_left"] + r["v_right"]
        for c in ("u", "v"):
            n = isqrt64(r[f"{c}_sq"])
            r[f"{c}_l2_q16"] = _tdiv(r[f"{c}_sum"] * 65536, n) if n else 0
        r.update(self._contrast(a, b, u, np.maximum(lo_a, lo_b)[:-1], np.minimum(hi_a, hi_b)[:-1] - 1))
        self.result = r

    def _contrast(
        self, a: NDArray[np.int64], b: NDArray[np.int64], u: NDArray[np.int64], ulo: NDArray[np.int64],
        uhi: NDArray[np.int64],
    ) -> dict[str, int]:  # fmt: skip
        """``contrast_row`` and its part of ``finish``: u over entries two pixels inside each row's u run."""
        out = {"u_px_q16": NOT_MEASURED, "u_csum": 0, "u_ra": 0, "u_rb": 0}
        if not self.cfg.contrast:
            return out
        W = self.W
        i = np.arange(W - 1, dtype=np.int64)[None, :]
        ok = (i >= ulo + 2) & (i <= uhi - 2)
        for name, x in (("u_ra", a[:-1]), ("u_rb", b[:-1])):
            d = np.zeros_like(x)
            d[:, 2:-2] = 8 * (x[:, 3:-1] - x[:, 1:-3]) - (x[:, 4:] - x[:, :-4])
            resp = d[:, :-1] * x[:, 1:] - d[:, 1:] * x[:, :-1]
            out[name] = int(np.where(ok, resp, 0).sum())
        out["u_csum"] = int(np.where(ok, u, 0).sum())
        ra, rb = out["u_ra"], out["u_rb"]
        if ra > 0 and rb > 0:
            den = isqrt64(ra) * isqrt64(rb)
            if den:
                q = _tdiv(out["u_csum"] * 12 * 65536, den)
                out["u_px_q16"] = max(-(2**31 - 1), min(2**31 - 1, q))
        return out

    def result_row(self) -> list[int]:
        """The last result as the 13 integers of :data:`RESULT_FIELDS`."""
        return [self.result[k] for k in RESULT_FIELDS]
