"""The figures of one ``offboard demo`` flight: tracking of the scored segment from the flight
log against the vehicle's true position, and the plots (``demo_xy.png``, ``demo_errors.png``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np


def load_trace(path: Path) -> dict[str, np.ndarray]:
    """The vehicle's truth trace (``truth.jsonl``): time, true position, armed; a line cut short
    by the vehicle's exit is skipped."""
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return {
        "t": np.array([r["t"] for r in rows]),
        "p": np.array([r["p_L"] for r in rows]),
        "armed": np.array([r["armed"] for r in rows]),
    }


def figures(log: Path, trace: dict[str, np.ndarray], from_s: float = 5.0) -> dict[str, Any]:
    """Tracking of the scored segment: the vehicle's TRUE position (interpolated at each tick's
    PX4 time) against the reference; the estimate against the truth."""
    from offboard.io.flightlog import read_flight_log
    from offboard.sim.metrics import tracking_figures

    _meta, recs = read_flight_log(log)
    t, ref, est, tp = [], [], [], []
    for r in recs:
        if r["type"] == "tick" and r.get("ctl") and r.get("scored") and "t_px4" in r:
            t.append(r["t"])
            tp.append(r["t_px4"])
            ref.append(r["ref"]["p"])
            est.append(r["state"]["p_L"])
    if not t:
        return {
            "pos_rms_m": None,
            "pos_max_m": None,
            "est_pos_rms_m": None,
            "own_pos_rms_m": None,
            "scored_s": 0.0,
        }
    T = np.asarray(t) - t[0]
    TP = np.asarray(tp)
    truth = np.stack([np.interp(TP, trace["t"], trace["p"][:, i]) for i in range(3)], axis=1)
    err = truth - np.asarray(ref)
    out = tracking_figures(T, err, from_s)
    sel = from_s <= T
    e_est = np.linalg.norm(np.asarray(est)[sel] - truth[sel], axis=1)
    out["est_pos_rms_m"] = float(np.sqrt(np.mean(e_est**2))) if len(e_est) else None
    # the service's own view: its estimate against the reference (what it can correct)
    e_own = np.linalg.norm(np.asarray(est)[sel] - np.asarray(ref)[sel], axis=1)
    out["own_pos_rms_m"] = float(np.sqrt(np.mean(e_own**2))) if len(e_own) else None
    out["scored_s"] = float(T[-1])
    out["_series"] = {"t": T, "truth": truth, "ref": np.asarray(ref), "est": np.asarray(est)}
    return out


def plot_flight(out_dir: Path, fig: dict[str, Any]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = fig.get("_series")
    if s is None:
        return []
    paths = []
    f, ax = plt.subplots(figsize=(5, 5))
    ax.plot(s["ref"][:, 0], s["ref"][:, 1], "k--", label="reference (eq. 3.83)")
    ax.plot(s["truth"][:, 0], s["truth"][:, 1], label="vehicle (truth)")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.legend()
    ax.set_title("offboard demo: chapter-3 circle under the gust")
    p = out_dir / "demo_xy.png"
    f.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(f)
    paths.append(p)
    f, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for i, a in enumerate("xyz"):
        axs[i].plot(s["t"], s["truth"][:, i] - s["ref"][:, i], label="truth - ref")
        axs[i].plot(s["t"], s["est"][:, i] - s["truth"][:, i], label="estimate - truth", lw=0.8)
        axs[i].set_ylabel(f"e_{a} (m)")
    axs[0].legend(loc="upper right")
    axs[-1].set_xlabel("t in the circle (s)")
    p = out_dir / "demo_errors.png"
    f.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(f)
    paths.append(p)
    return paths
