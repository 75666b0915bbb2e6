"""Query a finished comparison study with DuckDB: paired fuel and time differences on common trials.

    python examples/comparison/query.py runs/comparison

Every architecture ran the same drawn states with the same noise (rows with equal
`draw_id`), so the differences below are paired, not between two noisy samples.
"""

import sys

from proxops.study import store

PAIRED = """
    SELECT b.label,
           count(*) FILTER (WHERE a.outcome_name = 'docked' AND b.outcome_name = 'docked') AS pairs,
           avg(b.fuel_l1_mps - a.fuel_l1_mps) FILTER (WHERE a.outcome_name = 'docked' AND b.outcome_name = 'docked')
               * 100 AS extra_fuel_l1_cm_s,
           avg(b.time_s - a.time_s) FILTER (WHERE a.outcome_name = 'docked' AND b.outcome_name = 'docked') AS extra_time_s,
           avg((b.outcome_name = 'docked')::INT) AS capture_rate
    FROM trials a JOIN trials b USING (profile, sensor, filter, draw_id)
    WHERE a.label = 'deliberative' AND b.label <> 'deliberative'
    GROUP BY b.label ORDER BY b.label
"""


def paired_differences(folder: str) -> list[tuple]:
    """Each architecture against deliberative on common trials: (label, pairs where both docked, mean extra fuel L1
    cm/s and extra time s over those pairs, the architecture's own capture rate over all its trials)."""
    return store.connect(folder).execute(PAIRED).fetchall()


if __name__ == "__main__":
    folder = sys.argv[1] if len(sys.argv) > 1 else "runs/comparison"
    print("against deliberative, on trials both docked:")
    print(f"{'label':<22}{'pairs':>6}{'extra fuel (cm/s)':>19}{'extra time (s)':>16}{'capture':>9}")
    for label, pairs, fuel, t, cap in paired_differences(folder):
        print(f"{label:<22}{pairs:>6}{fuel:>19.2f}{t:>16.1f}{cap:>9.0%}")
