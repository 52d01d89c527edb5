"""Thesis-style figures (PNG) from a ground-station recording (MCAP) or a flight log (JSONL):
3-D track vs reference, position per axis vs reference (Fig. 5.8-5.16 style), tracking errors,
attitude vs virtual attitude with thrust, disturbance estimates vs truth (Fig. 5.5-5.7 style),
and loop health. One set per vehicle.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from offboard.app.ground.recorder import read_recording
from offboard.io.telemetry import HealthSample, ObserverSample, SetpointSample, StateSample
from offboard.sim.plots import save_png

AXES = "xyz"
ANGLES = ("phi", "theta", "psi")
COL = ("tab:red", "tab:green", "tab:blue")


@dataclass(slots=True)
class Series:
    """Column lists for one vehicle (converted to arrays by :meth:`arrays`)."""

    st_t: list[float] = field(default_factory=list)
    p: list[tuple[float, float, float]] = field(default_factory=list)
    euler: list[tuple[float, float, float]] = field(default_factory=list)
    sp_t: list[float] = field(default_factory=list)
    p_ref: list[tuple[float, float, float]] = field(default_factory=list)
    euler_r: list[tuple[float, float, float]] = field(default_factory=list)
    thrust: list[float] = field(default_factory=list)
    ob_t: list[float] = field(default_factory=list)
    d_hat: list[tuple[float, float, float]] = field(default_factory=list)
    d_true: list[tuple[float, float, float]] = field(default_factory=list)
    he_t: list[float] = field(default_factory=list)
    loop_hz: list[float] = field(default_factory=list)
    jitter_ms: list[float] = field(default_factory=list)
    link_age: list[float] = field(default_factory=list)
    vision_age: list[float] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for k in self.__slots__:
            v = getattr(self, k)
            out[k] = (
                np.asarray(v, dtype=float).reshape(len(v), -1)
                if v and isinstance(v[0], tuple)
                else np.asarray(v, dtype=float)
            )
        return out


def series_from_recording(path: str | Path) -> dict[str, Series]:
    out: dict[str, Series] = defaultdict(Series)
    for rec in read_recording(path):
        m = rec.message
        s, smp = out[m.vehicle_id], m.sample
        if isinstance(smp, StateSample):
            s.st_t.append(smp.t)
            s.p.append(smp.state.p_L)
            s.euler.append(smp.state.euler)
        elif isinstance(smp, SetpointSample):
            s.sp_t.append(smp.t)
            s.p_ref.append(smp.ref.p)
            s.euler_r.append(smp.cmd.euler_r)
            s.thrust.append(smp.cmd.thrust_n)
        elif isinstance(smp, ObserverSample):
            s.ob_t.append(smp.t)
            s.d_hat.append(smp.estimate.d_p)
            nan3 = (math.nan, math.nan, math.nan)
            s.d_true.append(smp.truth.d_p if smp.truth else nan3)
        elif isinstance(smp, HealthSample):
            s.he_t.append(smp.t)
            s.loop_hz.append(smp.loop_rate_hz)
            s.jitter_ms.append(smp.jitter_p99_s * 1e3)
            s.link_age.append(smp.link_age_s)
            s.vision_age.append(smp.vision_age_s)
    return dict(out)


def series_from_flight_log(path: str | Path) -> dict[str, Series]:
    """A flight log (``offboard.io.flightlog``) as one vehicle's series."""
    from offboard.io.flightlog import read_flight_log

    meta, records = read_flight_log(path)
    s = Series()
    nan3 = (math.nan, math.nan, math.nan)

    def v3(x: Any) -> tuple[float, float, float]:
        if not isinstance(x, list) or len(x) != 3:
            return nan3
        return tuple(math.nan if e is None else float(e) for e in x)  # type: ignore[return-value]

    last_truth = nan3
    for r in records:
        typ = r.get("type")
        if typ == "truth":
            last_truth = v3(r.get("d_p"))
        elif typ == "tick":
            t = float(r["t"])
            st, ref, cmd = r.get("state", {}), r.get("ref", {}), r.get("cmd", {})
            s.st_t.append(t)
            s.p.append(v3(st.get("p_L")))
            s.euler.append(v3(st.get("euler")))
            s.sp_t.append(t)
            s.p_ref.append(v3(ref.get("p")))
            s.euler_r.append(v3(cmd.get("euler_r")))
            s.thrust.append(float(cmd.get("thrust_n") or math.nan))
            s.ob_t.append(t)
            s.d_hat.append(v3(r.get("d_hat_p")))
            s.d_true.append(last_truth)
    name = str(meta.get("vehicle_id") or Path(path).stem)
    return {name: s}


def load_series(path: str | Path) -> dict[str, Series]:
    p = Path(path)
    if p.suffix == ".jsonl":
        return series_from_flight_log(p)
    return series_from_recording(p)


def _style() -> None:
    plt.rcParams.update(
        {
            "font.family": "serif",
            "font.size": 10,
            "axes.grid": True,
            "grid.alpha": 0.3,
            "axes.spines.top": False,
            "axes.spines.right": False,
            "legend.fontsize": 8,
        }
    )


def _interp(t: np.ndarray, tq: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(tq, t, y[:, i]) for i in range(y.shape[1])])


Arrays = dict[str, np.ndarray]


def _titled(axes: Any, title: str, legend: bool = True) -> Any:
    """A column of time plots finished: the legend (top), the title, the time axis; its figure."""
    if legend:
        axes[0].legend(loc="best")
    axes[0].set_title(title)
    axes[-1].set_xlabel("t (s)")
    return axes[0].figure


def _track3d(vid: str, a: Arrays, t0: float) -> Any:
    p, has_ref = a["p"], len(a["sp_t"]) >= 2
    ref = a["p_ref"]
    fig = plt.figure(figsize=(6.5, 5.5))
    ax3 = fig.add_subplot(projection="3d")
    if has_ref:
        ax3.plot(
            ref[:, 0], ref[:, 1], ref[:, 2], "--", color="tab:green", lw=1.5, label="reference"
        )
    ax3.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:red", lw=1, label="actual")
    pts = np.vstack([p, ref]) if has_ref else p
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    half = max(0.25, float(np.nanmax(hi - lo)) / 2.0)
    mid = (lo + hi) / 2.0
    ax3.set_xlim(mid[0] - half, mid[0] + half)
    ax3.set_ylim(mid[1] - half, mid[1] + half)
    ax3.set_zlim(max(0.0, mid[2] - half), max(0.0, mid[2] - half) + 2 * half)
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.set_title(f"{vid}: 3-D trajectory")
    ax3.legend(loc="upper left")
    return fig


def _position(vid: str, a: Arrays, t0: float) -> Any:
    """Position per axis vs reference."""
    _, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, ax in enumerate(axes):
        if len(a["sp_t"]) >= 2:
            ax.plot(a["sp_t"] - t0, a["p_ref"][:, i], color="tab:green", lw=2, label="reference")
        ax.plot(a["st_t"] - t0, a["p"][:, i], color="tab:red", lw=1, label="actual")
        ax.set_ylabel(f"{AXES[i]} (m)")
    return _titled(axes, f"{vid}: position")


def _errors(vid: str, a: Arrays, t0: float) -> Any:
    t = a["st_t"] - t0
    e = a["p"] - _interp(a["sp_t"] - t0, t, a["p_ref"])
    _, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t, e[:, i], color=COL[i], lw=1)
        rms = float(np.sqrt(np.nanmean(e[:, i] ** 2)))
        ax.set_ylabel(f"e_{AXES[i]} (m)")
        ax.text(
            0.99, 0.9, f"RMS {rms * 1e3:.1f} mm", transform=ax.transAxes, ha="right", va="top",
            fontsize=8,
        )
    return _titled(axes, f"{vid}: tracking error p - p_ref", legend=False)


def _attitude(vid: str, a: Arrays, t0: float) -> Any:
    t, ts = a["st_t"] - t0, a["sp_t"] - t0
    _, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
    eu, eur = a["euler"], a["euler_r"]
    for i in range(3):
        axes[i].plot(
            ts, np.degrees(eur[:, i]), color="tab:green", lw=1.5, label="virtual (eq. 5.87-5.88)"
        )
        axes[i].plot(t, np.degrees(eu[:, i]), color="tab:red", lw=1, label="actual")
        axes[i].set_ylabel(f"{ANGLES[i]} (deg)")
    axes[3].plot(ts, a["thrust"], color="tab:blue", lw=1)
    axes[3].set_ylabel("U1 (N)")
    return _titled(axes, f"{vid}: attitude and thrust")


def _disturbance(vid: str, a: Arrays, t0: float) -> Any:
    to = a["ob_t"] - t0
    _, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, ax in enumerate(axes):
        if np.isfinite(a["d_true"][:, i]).any():
            ax.plot(to, a["d_true"][:, i], color="tab:green", lw=2, label="actual")
        ax.plot(to, a["d_hat"][:, i], "--", color="tab:red", lw=1, label="estimate")
        ax.set_ylabel(f"d_{AXES[i]} (m/s$^2$)")
    return _titled(axes, f"{vid}: disturbance estimate")


def _health(vid: str, a: Arrays, t0: float) -> Any:
    th = a["he_t"] - t0
    fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    axes[0].plot(th, a["loop_hz"], color="tab:blue")
    axes[0].set_ylabel("loop (Hz)")
    axes[1].plot(th, a["jitter_ms"], color="tab:orange")
    axes[1].set_ylabel("jitter p99 (ms)")
    axes[2].plot(th, a["link_age"], label="link")
    axes[2].plot(th, a["vision_age"], label="vision")
    axes[2].set_ylabel("age (s)")
    axes[2].legend(loc="best")
    axes[2].set_xlabel("t (s)")
    axes[0].set_title(f"{vid}: loop health")
    return fig


# file stem, the series the figure needs (two samples at least), the figure; in the order written
_FIGURES = (
    ("track3d", "st_t", _track3d),
    ("position", "st_t", _position),
    ("errors", "sp_t", _errors),
    ("attitude", "sp_t", _attitude),
    ("disturbance", "ob_t", _disturbance),
    ("health", "he_t", _health),
)


def write_figures(path: str | Path, out_dir: str | Path, vehicle: str = "all") -> list[Path]:
    """Write the figures of every vehicle (or of ``vehicle``) in ``path`` to ``out_dir``;
    returns the PNG paths."""
    _style()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    all_series = load_series(path)
    if not all_series:
        raise ValueError(f"{path}: no telemetry in this file")
    if vehicle != "all":
        if vehicle not in all_series:
            raise ValueError(
                f"{path}: no vehicle {vehicle!r} (has {', '.join(sorted(all_series))})"
            )
        all_series = {vehicle: all_series[vehicle]}
    for vid, ser in sorted(all_series.items()):
        a = ser.arrays()
        if len(a["st_t"]) < 2:
            continue
        for stem, needs, figure in _FIGURES:
            if len(a[needs]) < 2:
                continue
            written.append(save_png(figure(vid, a, a["st_t"][0]), out / f"{vid}-{stem}.png"))
    return written
