"""The two sides of ``offboard compare`` as arrays on PX4's clock, in the lab frame (ENU/FLU)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from offboard.core import frames
from offboard.core.ident import align
from offboard.io.flightlog import read_flight_log
from offboard.io.ulog import Topic, Ulog, read_ulog

FloatArray = npt.NDArray[np.float64]

TOPICS = (
    "vehicle_attitude_setpoint",
    "vehicle_attitude",
    "vehicle_local_position",
    "vehicle_local_position_groundtruth",
    "vehicle_status",
)

# PX4 v1.16 vehicle_status.nav_state
NAV_STATES = {
    0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO_MISSION", 4: "AUTO_LOITER", 5: "AUTO_RTL",
    10: "ACRO", 12: "DESCEND", 13: "TERMINATION", 14: "OFFBOARD", 15: "STAB", 17: "AUTO_TAKEOFF",
    18: "AUTO_LAND", 19: "AUTO_FOLLOW_TARGET", 20: "AUTO_PRECLAND", 21: "ORBIT",
    22: "AUTO_VTOL_TAKEOFF",
}


@dataclass(frozen=True, slots=True)
class Ours:
    t: FloatArray  # PX4 clock (s)
    p_L: FloatArray  # (n, 3) our estimate
    euler: FloatArray  # (n, 3) our estimate's attitude (FLU/ENU, ZYX)
    euler_r: FloatArray  # (n, 3) the attitude we commanded
    thrust_n: FloatArray
    ref_p: FloatArray
    modes: list[tuple[float, str]]
    events: list[tuple[float, str]]
    clock: align.ClockFit


@dataclass(frozen=True, slots=True)
class Px4:
    sp_t: FloatArray
    sp_euler: FloatArray  # vehicle_attitude_setpoint in the lab convention
    att_t: FloatArray
    att_euler: FloatArray
    pos_t: FloatArray
    pos_L: FloatArray  # EKF2
    truth_t: FloatArray | None
    truth_L: FloatArray | None
    modes: list[tuple[float, str]]
    failsafe: list[tuple[float, str]]
    messages: list[tuple[float, str]] = field(default_factory=list)


def _euler_lab(q_wxyz: FloatArray) -> FloatArray:
    return np.array(
        [frames.euler_from_quat(frames.quat_ned_to_lab((float(a), float(b), float(c), float(d))))
         for a, b, c, d in q_wxyz]
    )


def _ned_to_lab(x: FloatArray) -> FloatArray:
    return np.column_stack([x[:, 1], x[:, 0], -x[:, 2]])


def read_ours(path: Path) -> Ours:
    meta, records = read_flight_log(path)
    del meta
    rows: list[list[float]] = []
    tk: list[tuple[float, float]] = []
    mode_t: list[float] = []
    mode_v: list[str] = []
    events: list[tuple[float, str]] = []
    for r in records:
        kind, t = r.get("type"), r.get("t")
        if not isinstance(t, int | float):
            continue
        if kind == "event":
            events.append((float(t), f"{r.get('name')}: {r.get('detail')}"))
            continue
        if kind != "tick":
            continue
        tp = r.get("t_px4")
        tk.append((float(t), float(tp) if isinstance(tp, int | float) else math.nan))
        st, cmd, ref = r.get("state") or {}, r.get("cmd") or {}, r.get("ref") or {}
        try:
            rows.append([float(t), *st["p_L"], *st["euler"], *cmd["euler_r"],
                         float(cmd["thrust_n"]), *ref["p"]])
        except (KeyError, TypeError, ValueError):
            continue
        mode_t.append(float(t))
        mode_v.append(f"{r.get('mode')}/{r.get('phase')}")
    if not rows:
        raise align.AlignError(f"{path}: no tick records")
    T = np.asarray(rows, dtype=np.float64)
    clk = align.fit_clock(np.array([a for a, _ in tk]), np.array([b for _, b in tk]))
    return Ours(
        t=clk.to_px4(T[:, 0]), p_L=T[:, 1:4], euler=T[:, 4:7], euler_r=T[:, 7:10],
        thrust_n=T[:, 10], ref_p=T[:, 11:14],
        modes=[(float(clk.to_px4(np.array(a))), v)
               for a, v in align.changes(np.array(mode_t), mode_v)],
        events=[(float(clk.to_px4(np.array(a))), v) for a, v in events], clock=clk,
    )


def _vec(tp: Topic, fmt: str, n: int) -> FloatArray:
    return tp.vec(fmt, n)


def read_px4(log: Ulog) -> Px4:
    sp = log.topic("vehicle_attitude_setpoint")
    att = log.topic("vehicle_attitude")
    lp = log.topic("vehicle_local_position")
    truth_t = truth = None
    if log.has("vehicle_local_position_groundtruth"):
        gt = log.topic("vehicle_local_position_groundtruth")
        truth_t = gt.t_sample()
        truth = _ned_to_lab(np.column_stack([gt.get("x"), gt.get("y"), gt.get("z")]))
    vs = log.topic("vehicle_status")
    nav = [NAV_STATES.get(int(v), str(int(v))) for v in vs.get("nav_state")]
    arm = ["armed" if int(a) == 2 else "disarmed" for a in vs.get("arming_state")]
    fs = ["failsafe" if int(v) else "ok" for v in vs.get("failsafe")]
    # attitude at 250 Hz: every fifth sample is plenty for the comparison and the figure
    a_sel = slice(None, None, 5)
    return Px4(
        sp_t=sp.t, sp_euler=_euler_lab(_vec(sp, "q_d[{}]", 4)),
        att_t=att.t_sample()[a_sel], att_euler=_euler_lab(_vec(att, "q[{}]", 4)[a_sel]),
        pos_t=lp.t_sample(),
        pos_L=_ned_to_lab(np.column_stack([lp.get("x"), lp.get("y"), lp.get("z")])),
        truth_t=truth_t, truth_L=truth,
        modes=align.changes(vs.t, [f"{n} ({a})" for n, a in zip(nav, arm)]),
        failsafe=align.changes(vs.t, fs),
        messages=list(log.messages),
    )


def load(flight_log: Path, ulog_path: Path) -> tuple[Ours, Px4]:
    return read_ours(flight_log), read_px4(read_ulog(ulog_path, TOPICS))


def measure(ours: Ours, px4: Px4, max_delay_s: float) -> dict[str, Any]:
    """The latencies and errors ``--json`` reports (see docs/tools/ulog.md)."""
    # roll and pitch only: yaw is a heading convention, not a response
    d = align.estimate_delay(ours.t, ours.euler_r[:, :2], px4.sp_t, px4.sp_euler[:, :2],
                             max_delay_s=max_delay_s)
    # PX4's attitude setpoint in offboard is a copy of ours; its attitude a response to it
    tr = align.estimate_delay(px4.sp_t, px4.sp_euler[:, :2], px4.att_t, px4.att_euler[:, :2],
                              max_delay_s=max_delay_s)
    per, tot, n = align.rms_error(ours.t, ours.p_L, px4.pos_t, px4.pos_L)
    out: dict[str, Any] = {
        "clock": {"offset_s": ours.clock.offset_s, "rate": ours.clock.rate,
                  "spread_s": ours.clock.spread_s,
                  "ticks": ours.clock.samples},
        "setpoint_to_px4_setpoint": {"delay_s": d.delay_s, "rms_rad": d.rms_at_delay,
                                     "rms_at_zero_rad": d.rms_at_zero, "samples": d.samples},
        "px4_setpoint_to_attitude": {"delay_s": tr.delay_s, "rms_rad": tr.rms_at_delay,
                                     "samples": tr.samples},
        "estimate_vs_ekf2": {"rms_m": tot, "rms_xyz_m": per.tolist(), "samples": n},
    }
    if px4.truth_t is not None and px4.truth_L is not None:
        per_t, tot_t, nt = align.rms_error(ours.t, ours.p_L, px4.truth_t, px4.truth_L)
        per_e, tot_e, ne = align.rms_error(px4.pos_t, px4.pos_L, px4.truth_t, px4.truth_L)
        out["estimate_vs_truth"] = {"rms_m": tot_t, "rms_xyz_m": per_t.tolist(), "samples": nt}
        out["ekf2_vs_truth"] = {"rms_m": tot_e, "rms_xyz_m": per_e.tolist(), "samples": ne}
    out["timeline"] = {
        "ours": [{"t": t, "mode": v} for t, v in ours.modes],
        "px4": [{"t": t, "mode": v} for t, v in px4.modes],
        "px4_failsafe": [{"t": t, "state": v} for t, v in px4.failsafe],
    }
    return out
