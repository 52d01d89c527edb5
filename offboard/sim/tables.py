"""The observer comparison of thesis section 5.8: Tables 5.1-5.4 regenerated beside the thesis.

Each table flies the chapter-5 path (SMC) under one disturbance (Chaotic 1, Chaotic 2, Linear,
Constant; eq. 5.109-5.114) once per observer, with every estimate initialised at 0.45. Figures
per channel (from ``offboard.sim.metrics.observer_figures``): convergence time = last exit of the
estimation error from +-0.1; the maximum error after convergence and after 5 s.

The thesis' values are copied from its text (section 5.8, Tables 5.1-5.4; "max error (m)" is
printed for every channel, although the disturbances are accelerations). docs/design/control.md: the
thesis' convergence times cannot be reproduced with its published gains (they need gains about
100x smaller), so ours are printed beside them, not fitted to them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from offboard.config.scenario import load_scenario
from offboard.core.gains import Gains
from offboard.core.types import SensingSpec
from offboard.sim import closed_loop

CHANNELS = ("dx", "dy", "dz", "droll", "dpitch", "dyaw")
OBSERVERS = ("ndo", "sto", "kdo")


@dataclass(frozen=True)
class TableSpec:
    number: str
    disturbance: str
    scenario: str


TABLES: tuple[TableSpec, ...] = (
    TableSpec("5.1", "Chaotic 1", "ch5-path-chaotic1"),
    TableSpec("5.2", "Chaotic 2", "ch5-path-chaotic2"),
    TableSpec("5.3", "Linear", "ch5-path-linear"),
    TableSpec("5.4", "Constant", "ch5-path-constant"),
)

# Thesis section 5.8: table -> channel -> observer -> (convergence time s, max error).
# Rows in the thesis' order d_z, d_x, d_y, d_phi, d_theta, d_psi.
_THESIS_RAW: dict[str, list[tuple[str, float, float, float, float, float, float]]] = {
    "5.1": [
        ("dz", 7.266, 0.112, 1.721, 0.096, 0.0, 8.906e-5),
        ("dx", 8.201, 0.147, 1.659, 0.090, 0.0, 1.487e-4),
        ("dy", 4.306, 0.361, 3.611, 0.141, 0.0, 2.401e-4),
        ("droll", 34.08, 0.110, 1.902, 0.041, 0.0, 9.453e-5),
        ("dpitch", 24.52, 0.183, 0.650, 0.089, 0.0, 2.073e-4),
        ("dyaw", 20.47, 0.260, 0.951, 0.091, 0.0, 1.955e-4),
    ],
    "5.2": [
        ("dz", 6.03, 0.136, 3.075, 0.551, 0.0, 1.422e-4),
        ("dx", 6.55, 0.180, 3.642, 0.116, 0.0, 3.446e-4),
        ("dy", 3.12, 0.388, 2.289, 0.136, 0.0, 4.137e-4),
        ("droll", 26.58, 0.155, 1.204, 0.025, 0.0, 1.034e-4),
        ("dpitch", 15.82, 0.194, 1.328, 0.072, 0.0, 3.575e-4),
        ("dyaw", 12.34, 0.396, 2.157, 0.086, 0.0, 4.893e-4),
    ],
    "5.3": [
        ("dz", 22.757, 0.005, 3.549, 0.0005, 0.0, 1.002e-6),
        ("dx", 20.254, 0.015, 5.204, 0.0013, 0.0, 3.142e-6),
        ("dy", 19.584, 0.001, 3.420, 0.0002, 0.0, 2.435e-6),
        ("droll", 55.234, 0.019, 2.845, 0.0006, 0.0, 1.534e-6),
        ("dpitch", 46.565, 0.045, 2.594, 0.0006, 0.0, 2.532e-6),
        ("dyaw", 41.543, 0.052, 2.487, 0.0005, 0.0, 2.504e-6),
    ],
    "5.4": [
        ("dz", 10.354, 0.359, 3.259, 0.359, 0.0, 3.553e-7),
        ("dx", 10.353, 0.153, 2.663, 0.148, 0.0, 1.735e-7),
        ("dy", 15.945, 0.642, 5.293, 0.669, 0.0, 2.460e-7),
        ("droll", 25.394, 0.549, 3.499, 0.530, 0.0, 4.163e-7),
        ("dpitch", 26.903, 0.749, 5.995, 0.719, 0.0, 9.702e-7),
        ("dyaw", 24.959, 0.392, 1.639, 0.344, 0.0, 2.345e-7),
    ],
}


def thesis_value(table: str, channel: str, observer: str) -> tuple[float, float] | None:
    """(convergence time s, max error) printed in the thesis, or None (not an observer it ran)."""
    col = {"ndo": 0, "sto": 1, "kdo": 2}.get(observer)
    if col is None:
        return None
    for row in _THESIS_RAW[table]:
        if row[0] == channel:
            return (float(row[1 + 2 * col]), float(row[2 + 2 * col]))
    return None


@dataclass
class TableRun:
    """One (table, observer) simulation: its metrics and the series needed for the plots."""

    table: TableSpec
    observer: str
    metrics: dict[str, Any]
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    d_true: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    d_hat: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))


def run_one(
    spec: TableSpec,
    observer: str,
    rate_hz: float,
    sensing: SensingSpec | None = None,
    gains: Gains | None = None,
    duration_s: float | None = None,
    keep_series: bool = True,
    seed: int | None = None,
    kdo_overrides: dict[str, Any] | None = None,
) -> TableRun:
    """Fly one table's scenario with SMC and ``observer`` (estimates initialised at 0.45);
    ``kdo_overrides`` replace KDOGains fields on top of the scenario's (or the given) gains."""
    sc = load_scenario(spec.scenario)
    if sensing is not None:
        sc = replace(sc, sensing=sensing)
    if kdo_overrides:
        base = gains or sc.gains
        kdo = replace(base.observer.kdo, **kdo_overrides)
        gains = replace(base, observer=replace(base.observer, kdo=kdo))
    res = closed_loop.run(
        sc,
        controller="smc",
        observer=observer,
        rate_hz=rate_hz,
        inner_rate_hz=rate_hz,
        duration_s=duration_s,
        gains=gains,
        observer_d0=0.45,
        seed=seed,
        keep_series=keep_series,
    )
    run = TableRun(spec, observer, res.metrics)
    if keep_series and res.series:
        step = max(1, int(round(res.metrics["plant_rate_hz"] / 200.0)))  # 200 Hz for plots
        run.t = res.series["t"][::step]
        run.d_true = res.series["d_true"][::step]
        run.d_hat = res.series["d_hat"][::step]
    return run


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else None


def rows_of(run: TableRun) -> list[dict[str, Any]]:
    """The six rows (one per channel) of one (table, observer) run, thesis values beside."""
    errs = run.metrics.get("observer_error") or {}
    out = []
    for ch in CHANNELS:
        fig = errs.get(ch) or {}
        th = thesis_value(run.table.number, ch, run.observer)
        out.append(
            {
                "table": run.table.number,
                "disturbance": run.table.disturbance,
                "observer": run.observer,
                "channel": ch,
                "convergence_s": _num(fig.get("convergence_s")),
                "max_abs_after_convergence": _num(fig.get("max_abs_after_convergence")),
                "max_abs_after_5s": _num(fig.get("max_abs_after_5s")),
                "thesis_convergence_s": None if th is None else th[0],
                "thesis_max_error": None if th is None else th[1],
            }
        )
    return out


def run_tables(
    observers: Sequence[str] = OBSERVERS,
    rate_hz: float = 1000.0,
    sensing: SensingSpec | None = None,
    gains: Gains | None = None,
    duration_s: float | None = None,
    tables: Sequence[TableSpec] = TABLES,
    keep_series: bool = True,
    seed: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[TableRun]:
    """Every (table, observer) run, in table order."""
    runs = []
    for spec in tables:
        for obs in observers:
            if progress is not None:
                progress(f"Table {spec.number} ({spec.disturbance}), {obs}")
            runs.append(run_one(spec, obs, rate_hz, sensing, gains, duration_s, keep_series, seed))
    return runs


def tables_json(runs: Sequence[TableRun], rate_hz: float, sensing: str) -> dict[str, Any]:
    """The JSON document of ``offboard tables --json``."""
    tables: list[dict[str, Any]] = []
    for spec in TABLES:
        mine = [r for r in runs if r.table.number == spec.number]
        if not mine:
            continue
        rows = [row for r in mine for row in rows_of(r)]
        tables.append(
            {
                "table": spec.number,
                "disturbance": spec.disturbance,
                "scenario": spec.scenario,
                "rows": rows,
                "pos_max_m": {r.observer: r.metrics.get("pos_max_m", {}).get("norm") for r in mine},
            }
        )
    per_obs: dict[str, int] = {}
    for t in tables:
        for row in t["rows"]:
            per_obs[row["observer"]] = per_obs.get(row["observer"], 0) + 1
    return {
        "rate_hz": rate_hz,
        "sensing": sensing,
        "controller": "smc",
        "observer_d0": 0.45,
        "tables": tables,
        "rows_per_observer": per_obs,
        "note": (
            "convergence_s: last exit of the error from +-0.1; thesis values from section 5.8. "
            "The thesis' times cannot be reproduced with its published gains "
            "(docs/design/control.md)."
        ),
    }


def _fmt(v: float | None, sci: bool = False) -> str:
    if v is None:
        return "-"
    return f"{v:.3e}" if sci else f"{v:.3f}"


def tables_text(doc: dict[str, Any]) -> str:
    """Readable tables: ours beside the thesis' for each observer."""
    lines: list[str] = []
    for t in doc["tables"]:
        obs = list(dict.fromkeys(r["observer"] for r in t["rows"]))
        lines.append(f"Table {t['table']}: {t['disturbance']} ({t['scenario']}, {doc['sensing']})")
        head = f"{'':7}" + "".join(f"| {o.upper():^43}" for o in obs)
        sub = f"{'':7}" + "".join(
            f"| {'t_conv':>7} {'max(conv)':>10} {'max(>5s)':>10} {'thesis t/max':>13}" for _ in obs
        )
        lines += [head, sub]
        for ch in CHANNELS:
            cells = []
            for o in obs:
                r = next(x for x in t["rows"] if x["observer"] == o and x["channel"] == ch)
                th = (
                    "-"
                    if r["thesis_convergence_s"] is None
                    else f"{r['thesis_convergence_s']:g}/{r['thesis_max_error']:.2g}"
                )
                conv = _fmt(r["convergence_s"])
                m_c = _fmt(r["max_abs_after_convergence"], True)
                m_5 = _fmt(r["max_abs_after_5s"], True)
                cells.append(f"| {conv:>7} {m_c:>10} {m_5:>10} {th:>13}")
            lines.append(f"{ch:7}" + "".join(cells))
        pm = ", ".join(f"{o} {_fmt(v)}" for o, v in t["pos_max_m"].items())
        lines += [f"pos_max_m (norm, t >= 5 s): {pm}", ""]
    lines.append(doc["note"])
    return "\n".join(lines)


def worst_channel(run: TableRun) -> int:
    """Index of the channel with the largest error after 5 s (the thesis' "worst case")."""
    errs = run.metrics.get("observer_error") or {}
    vals = [_num((errs.get(ch) or {}).get("max_abs_after_5s")) for ch in CHANNELS]
    return int(np.argmax([(-1.0 if v is None else v) for v in vals]))


def plot_worst(runs: Sequence[TableRun], out_dir: str | Path, table: str = "5.1") -> list[Path]:
    """Figs. 5.5-5.7 style: each observer's estimate vs truth for its worst component."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for run in runs:
        if run.table.number != table or run.t.size == 0:
            continue
        i = worst_channel(run)
        fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        ax.plot(run.t, run.d_true[:, i], "k-", lw=1.2, label="disturbance")
        ax.plot(run.t, run.d_hat[:, i], "r--", lw=1.0, label=f"{run.observer.upper()} estimate")
        ax.set_ylabel(CHANNELS[i])
        ax.legend(loc="best")
        ax.set_title(
            f"Table {table} ({run.table.disturbance}): {run.observer.upper()}, worst component"
        )
        ax2.semilogy(run.t, np.abs(run.d_hat[:, i] - run.d_true[:, i]) + 1e-12, "b-", lw=0.8)
        ax2.axhline(0.1, color="grey", ls=":")
        ax2.set_ylabel("|error|")
        ax2.set_xlabel("t (s)")
        fig.tight_layout()
        p = out / f"table{table.replace('.', '_')}_{run.observer}_{CHANNELS[i]}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


# --- noise study: the KDO on noisy copies of a clean flight's outputs ----------------------------


def replay_kdo(
    series: dict[str, np.ndarray],
    gains: Gains,
    params: Any,
    camera_hz: float = 30.0,
    pos_sigma_m: float = 0.01,
    att_sigma_rad: float = 0.002,
    seed: int = 1,
) -> dict[str, dict[str, float | None]]:
    """Run the position and attitude KDOs open loop on a logged clean flight with Kinect-like
    noise injected: positions only at the camera rate (``camera_hz``, white ``pos_sigma_m``),
    angles at every plant step with white ``att_sigma_rad``; the input of each interval is the
    mean of the logged rotor forces over it (as the simulator gives it). Returns the observer
    figures per channel (convergence, max after convergence, max after 5 s)."""
    from offboard.core.observers.kdo import KDO
    from offboard.core.types import AppliedInput, Measurement, State
    from offboard.sim.metrics import observer_figures
    from offboard.sim.plant import Plant

    rng = np.random.default_rng(seed)
    t, p, e, f, d = (series[k] for k in ("t", "p", "euler", "forces", "d_true"))
    h = float(t[1] - t[0])
    plant = Plant(params)
    f_mean = 0.5 * (f[:-1] + f[1:])  # mean force over each plant step
    cum = np.vstack([np.zeros((1, 4)), np.cumsum(f_mean, axis=0)])

    def applied(i0: int, i1: int) -> AppliedInput:
        m = f[i1] if i1 <= i0 else (cum[i1] - cum[i0]) / (i1 - i0)
        return AppliedInput(*plant.wrench((float(m[0]), float(m[1]), float(m[2]), float(m[3]))))

    e_noisy = e + rng.normal(0.0, att_sigma_rad, e.shape)
    kp = KDO(params, gains.observer, "position")
    ka = KDO(params, gains.observer, "attitude")
    kp.reset(0.45)
    ka.reset(0.45)
    cam = np.unique(np.round(np.arange(0.0, t[-1], 1.0 / camera_hz) / h).astype(int))
    cam = cam[cam < t.size]
    dp = []
    prev = 0
    for i in cam.tolist():
        pm = p[i] + rng.normal(0.0, pos_sigma_m, 3)
        st = State(
            p_L=(float(pm[0]), float(pm[1]), float(pm[2])),
            euler=(float(e_noisy[i, 0]), float(e_noisy[i, 1]), float(e_noisy[i, 2])),
        )
        dp.append(kp.update(t[i] - t[prev], Measurement(float(t[i]), st), applied(prev, i)))
        prev = i
    da = []
    for i in range(t.size):
        st = State(euler=(float(e_noisy[i, 0]), float(e_noisy[i, 1]), float(e_noisy[i, 2])))
        da.append(
            ka.update(h, Measurement(float(t[i]), st), applied(i - 1, i) if i else applied(0, 0))
        )
    zeros_p = np.zeros((cam.size, 3))
    zeros_a = np.zeros((t.size, 3))
    fp = observer_figures(
        t[cam], np.hstack([np.asarray(dp), zeros_p]), np.hstack([d[cam, :3], zeros_p])
    )
    fa = observer_figures(t, np.hstack([zeros_a, np.asarray(da)]), np.hstack([zeros_a, d[:, 3:]]))
    return {**{k: fp[k] for k in CHANNELS[:3]}, **{k: fa[k] for k in CHANNELS[3:]}}
