"""The paper's published numbers (Karasinski, Lorenzen, Stich), as the paper prints them.

The paper truncates rather than rounds: a printed 2.53 means a value in [2.53, 2.54).
"""

from __future__ import annotations

GRID_X_CM = (254.0, 762.0, 1270.0)
GRID_Y_CM = (0.0, 127.0, -127.0)
GRID_Z_CM = (0.0, 94.0, -94.0)

TABLE_I = {
    # (x, y, z) cm: (deliberative time s, deliberative fuel cm/s, reactive time s, reactive fuel cm/s)
    (254.0, 0.0, 0.0): (94.6, 2.55, 104.5, 4.95),
    (254.0, 127.0, 94.0): (181.7, 2.55, 191.7, 9.74),
    (762.0, 0.0, 0.0): (294.8, 2.56, 304.6, 5.01),
    (762.0, 127.0, 94.0): (381.6, 2.61, 391.7, 9.64),
    (1270.0, 0.0, 0.0): (495.0, 2.57, 504.7, 5.05),
    (1270.0, 127.0, 94.0): (581.6, 2.58, 591.7, 9.42),
}

TABLES_IC_CM = (1270.0, 127.0, 94.0)
TABLE_COLUMNS = ("time_s", "fuel_l1_cm_s", "miss_yz_l1_cm", "contact_speed_l1_cm_s")
"""Tables II-III columns: Time (s), Fuel (cm/s), Distance |y|+|z| (cm), Rate L1 (cm/s)."""

TABLE_II = {  # deliberative; (sensor, filter): (time, fuel, distance, rate)
    ("exact", "none"): (581.6, 2.58, 0.17, 2.53),
    ("laser", "none"): (581.6, 2.74, 0.15, 2.53),
    ("laser", "kalman"): (581.6, 2.59, 0.16, 2.53),
    ("camera", "none"): (581.6, 2.65, 0.16, 2.53),
    ("camera", "kalman"): (581.6, 2.60, 0.16, 2.54),
}

TABLE_III = {  # reactive
    ("exact", "none"): (591.7, 9.42, 0.00, 0.15),
    ("laser", "none"): (591.5, 396.00, 0.02, 0.43),
    ("laser", "kalman"): (590.0, 50.54, 0.02, 0.21),
    ("camera", "none"): (599.6, 116.65, 0.23, 0.16),
    ("camera", "kalman"): (592.7, 26.44, 0.20, 0.70),
}

PRINTED_STEP = {"time_s": 0.1, "fuel_l1_cm_s": 0.01, "miss_yz_l1_cm": 0.01, "contact_speed_l1_cm_s": 0.01}
"""The last printed digit of each column: a truncated value v stands for [v, v + step)."""
