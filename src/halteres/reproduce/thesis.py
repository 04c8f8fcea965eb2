"""The thesis's own numbers, transcribed from its text (``../shared/seed/000_7f894c4ab04dcd45.txt``):
Table 3.1 (section 3.4), Tables 4.1 and 4.2 (section 4.6), the correlations of sections 3.3 and
4.4, and the few numbers the text of sections 4.2 and 4.3 gives.

Each value is ``(mean, std)`` as printed; the approach angles are the thesis's alpha column (the
same tuples as :data:`halteres.sim.THESIS_APPROACH_ANGLES_DEG`).
"""

from __future__ import annotations

__all__ = [
    "CORRELATION_3_3",
    "CORRELATION_4_4",
    "EDGE_SPEED_4_2",
    "EMD_LIMIT_DEG_S",
    "TABLE_3_1",
    "TABLE_3_1_MEAN",
    "TABLE_4_1",
    "TABLE_4_2",
    "LoomingRow",
]

MeanStd = tuple[float, float]
# alpha (deg), omega_z (rad/s), u_int, u_int derotated, u_int of the smooth simulation
LoomingRow = tuple[float, MeanStd, MeanStd, MeanStd, MeanStd]

# Table 4.1: looming on the VelociRoACH (thesis section 4.6)
TABLE_4_1: tuple[LoomingRow, ...] = (
    (-135.37, (-0.08, 0.65), (-0.09, 2.34), (-0.05, 0.47), (0.20, 0.40)),
    (-132.99, (-0.05, 0.65), (0.03, 2.14), (-0.05, 0.69), (0.48, 0.30)),
    (-141.94, (-0.08, 0.67), (-0.19, 2.07), (-0.13, 0.55), (-1.28, 0.31)),
    (-124.43, (-0.07, 0.70), (0.04, 2.47), (-0.06, 0.39), (1.94, 0.35)),
    (-133.14, (-0.07, 0.53), (0.16, 1.84), (-0.07, 0.30), (1.14, 0.45)),
    (-131.64, (-0.09, 0.70), (-0.31, 2.57), (-0.05, 0.43), (1.14, 0.44)),
    (-129.43, (-0.09, 0.44), (-0.10, 1.95), (-0.06, 0.33), (1.72, 0.49)),
    (-122.98, (-0.06, 0.41), (-0.06, 1.54), (-0.08, 0.28), (1.42, 0.40)),
    (-106.80, (-0.08, 0.61), (-0.18, 1.69), (-0.03, 0.36), (1.21, 0.32)),
    (-83.15, (0.12, 1.01), (0.29, 1.59), (0.02, 0.17), (-0.70, 0.31)),
)

# Table 4.2: looming on the camera dolly (thesis section 4.6)
TABLE_4_2: tuple[LoomingRow, ...] = (
    (-127.51, (0.03, 0.02), (0.65, 0.51), (-0.09, 0.09), (1.53, 0.42)),
    (-127.42, (0.03, 0.01), (0.72, 0.27), (-0.03, 0.11), (1.39, 0.52)),
    (-122.87, (0.03, 0.01), (0.94, 0.26), (0.06, 0.10), (1.68, 0.42)),
    (-113.58, (0.04, 0.02), (1.36, 0.88), (-0.08, 0.35), (1.47, 0.29)),
    (-113.86, (0.04, 0.02), (1.24, 0.75), (-0.16, 0.74), (1.33, 0.39)),
    (-103.97, (0.04, 0.02), (0.02, 0.71), (-0.26, 0.40), (0.72, 0.54)),
    (-82.98, (0.03, 0.02), (0.41, 0.83), (-0.49, 0.41), (-0.57, 0.44)),
    (-82.35, (0.03, 0.02), (0.46, 0.49), (-0.20, 0.21), (-0.69, 0.30)),
    (-81.90, (0.03, 0.01), (0.92, 0.47), (-0.09, 0.19), (-0.72, 0.41)),
    (-50.59, (0.03, 0.01), (0.61, 0.77), (-0.50, 0.21), (-0.41, 0.38)),
)

# Table 3.1 (section 3.4): per experiment s_u, its three RMSE columns (unscaled, scaled by the
# run's own s_u, scaled by the mean), then the same for s_v. The thesis's convention: s is
# integrated flow per rad/s (u_int ~ s_u w_z), the reciprocal of halteres's Calibration.scale_u.
TABLE_3_1: tuple[tuple[float, float, float, float, float, float, float, float], ...] = (
    (30.35, 12.00, 0.58, 1.14, 80.75, 15.39, 0.70, 0.98),
    (11.06, 4.60, 0.44, 0.46, 147.13, 64.75, 0.72, 3.33),
    (9.30, 3.47, 0.50, 0.50, 161.33, 67.42, 0.71, 3.50),
    (8.07, 2.91, 0.50, 0.50, 134.00, 54.73, 0.69, 2.80),
    (9.04, 3.25, 0.47, 0.47, 126.65, 53.43, 0.68, 2.71),
    (5.10, 2.41, 0.45, 0.52, 86.90, 52.26, 0.71, 2.49),
    (19.75, 7.33, 0.51, 0.69, 81.83, 39.79, 0.64, 1.90),
    (21.55, 9.23, 0.61, 0.88, 35.01, 19.67, 0.68, 0.88),
    (7.38, 3.79, 0.97, 0.98, 22.39, 13.60, 0.94, 0.96),
)
TABLE_3_1_MEAN: tuple[MeanStd, MeanStd] = ((13.51, 7.95), (97.33, 45.83))  # mu_u, mu_v

# section 3.3: correlation of u_int with the yaw gyro and of v_int with the pitch gyro (Fig. 3.4)
CORRELATION_3_3: tuple[float, float] = (0.655, 0.593)

# section 4.4: correlation of u_int with the yaw gyro and of v_int with the pitch gyro (Fig. 4.9, rho_u, rho_v)
CORRELATION_4_4: tuple[float, float] = (0.58, 0.26)

# section 4.2: how fast row 10's edges move over frames 37-40 (Fig. 4.2), as the text puts it
EDGE_SPEED_4_2: dict[str, str] = {"dolly": "about 1 px/frame", "legged": "upward of 1 px/frame"}

# section 4.3: the largest rotational rate the EMD can estimate from neighbouring pixels,
# one horizontal pixel (0.005192 rad) per frame at 25 Hz
EMD_LIMIT_DEG_S = 7.437
