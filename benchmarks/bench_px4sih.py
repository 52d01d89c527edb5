"""The ``px4-sih`` profile's calibration: the three recorded PX4 v1.16 SIH flights
(``tests/data/px4-sih``, read with pyulog) against the simulated vehicle flown in process the
same way, figure by figure, each simulated figure within 30 % of the recorded one.

    python -m benchmarks px4sih
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from offboard.core import px4sih
from offboard.io import px4sih_ulog as ul
from offboard.sim import px4sih_sim

SEEDS = (1, 2, 3)


def recorded() -> dict[str, float]:
    flights = [ul.flight_figures(ul.DATA_DIR / f"{n}.ulg.xz", n == "service-nogust")
               for n in ul.FLIGHTS]
    return ul.recorded_table(flights)


def simulated(hold_s: float = 80.0) -> dict[str, float]:
    """Means over SEEDS of the simulated hover flight; the step model from a replay of the
    no-gust flight's attitude set-points."""
    figs = [px4sih_sim.hover_flight(s, 10.0, hold_s) for s in SEEDS]

    def mean(vals: list[float]) -> float:
        return float(np.mean(vals))

    out: dict[str, float] = {}
    for i, a in enumerate("xyz"):
        out[f"accel_noise_{a}"] = mean([f.accel_armed[i] for f in figs])
    # lab (ENU) axes x, y are NED y, x: the table is in PX4's NED axes
    ned = (1, 0, 2)
    for i, a in enumerate("xyz"):
        out[f"ekf_rms_{a}"] = mean([f.error.rms_m[ned[i]] for f in figs])
    out["ekf_rms_norm"] = mean([f.error.rms_norm_m for f in figs])
    out["ekf_drift_xy"] = mean([0.5 * (f.error.drift_s[0] + f.error.drift_s[1]) for f in figs])
    out["ekf_drift_z"] = mean([f.error.drift_s[2] for f in figs])
    out["ground_z_ned"] = mean([f.ground_z_ned_m for f in figs])
    t, r, p, th = ul.attitude_setpoints(ul.DATA_DIR / "service-nogust.ulg.xz")
    step = px4sih_sim.replay_attitude(t, r, p, th)
    out["att_rise"] = step.rise_s
    out["att_dead"] = step.delay_s
    out["hover_thrust"] = mean([f.hover_thrust for f in figs])
    return out


def table() -> list[px4sih.Row]:
    return px4sih.compare(recorded(), simulated(), ul.UNITS)


def run() -> list[dict[str, Any]]:
    rows = table()
    print(px4sih.format_table(rows), flush=True)
    out: list[dict[str, Any]] = []
    for r in rows:
        out.append(
            {
                "name": f"px4-sih {r.name}: recorded {r.recorded:.3g}, simulated",
                "value": r.simulated if math.isfinite(r.simulated) else float("nan"),
                "unit": r.unit,
                "budget": f"within 30 % of {r.recorded:.3g} ({'met' if r.ok else 'NOT met'}:"
                f" {100 * r.rel_error:.0f} %)",
                "command": "python -m benchmarks px4sih",
            }
        )
    return out


if __name__ == "__main__":
    print(px4sih.format_table(table()))
