"""The figure (PNG, matplotlib) and the MCAP (Foxglove) of ``offboard compare``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from offboard.app.compare.data import Ours, Px4
from offboard.app.ground.recorder import _POSE_SCHEMA, _pose, schema_of
from offboard.core.frames import quat_from_euler


def figure(ours: Ours, px4: Px4, report: dict[str, Any], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(5, 1, figsize=(11, 13), sharex=True)
    d = report["setpoint_to_px4_setpoint"]["delay_s"]
    for i, name in enumerate(("roll", "pitch")):
        a = ax[i]
        a.plot(ours.t, np.degrees(ours.euler_r[:, i]), lw=0.8, label="our setpoint")
        a.plot(px4.sp_t, np.degrees(px4.sp_euler[:, i]), ".", ms=2,
               label=f"PX4 vehicle_attitude_setpoint (delay {1e3 * d:.0f} ms)")
        a.plot(px4.att_t, np.degrees(px4.att_euler[:, i]), lw=0.6, label="PX4 attitude")
        a.set_ylabel(f"{name} (deg)")
        a.legend(fontsize=7, loc="upper right")
    e = report["estimate_vs_ekf2"]
    for i, name in ((0, "x"), (2, "z")):
        a = ax[2 if i == 0 else 3]
        a.plot(ours.t, ours.p_L[:, i], lw=0.8, label="our estimate")
        a.plot(px4.pos_t, px4.pos_L[:, i], lw=0.8, label=f"EKF2 (RMS {100 * e['rms_m']:.1f} cm)")
        if px4.truth_t is not None and px4.truth_L is not None:
            a.plot(px4.truth_t, px4.truth_L[:, i], lw=0.8, label="SIH ground truth")
        a.plot(ours.t, ours.ref_p[:, i], "--", lw=0.6, label="reference")
        a.set_ylabel(f"{name}_L (m)")
        a.legend(fontsize=7, loc="upper right")
    a = ax[4]
    for row, items in enumerate((ours.modes, px4.modes, px4.failsafe)):
        for k, (t0, v) in enumerate(items):
            t1 = items[k + 1][0] if k + 1 < len(items) else float(max(ours.t[-1], px4.pos_t[-1]))
            a.barh(row, t1 - t0, left=t0, height=0.6, alpha=0.5)
            a.text(t0, row, " " + v, fontsize=7, va="center")
    a.set_yticks(range(3), ["ours", "PX4 nav_state", "PX4 failsafe"])
    a.set_xlabel("PX4 time since boot (s)")
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.suptitle("Our flight log beside PX4's ULog (one clock: PX4's)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _f(x: Any) -> list[float]:
    return [float(v) for v in x]


def _v3(x: Any) -> tuple[float, float, float]:
    return (float(x[0]), float(x[1]), float(x[2]))


def mcap(ours: Ours, px4: Px4, path: Path) -> Path:
    """Both sides in the ground station's schemas: vehicles ``ours``, ``px4``, ``truth``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="offboard", library="offboard compare")
        sids: dict[str, int] = {}
        chans: dict[tuple[str, str], int] = {}

        def chan(vid: str, stream: str) -> int:
            if (vid, stream) not in chans:
                kind = "pose" if stream in ("pose", "pose_ref") else stream
                if kind not in sids:
                    sids[kind] = w.register_schema(
                        name="foxglove.PoseInFrame" if kind == "pose" else f"offboard.{kind}",
                        encoding="jsonschema",
                        data=json.dumps(_POSE_SCHEMA if kind == "pose" else schema_of(kind))
                        .encode(),
                    )
                chans[(vid, stream)] = w.register_channel(
                    topic=f"/offboard/{vid}/{stream}", message_encoding="json",
                    schema_id=sids[kind], metadata={"vehicle_id": vid, "stream": stream},
                )
            return chans[(vid, stream)]

        def put(vid: str, stream: str, t: float, seq: int, doc: dict[str, Any]) -> None:
            ns = max(0, int(round(t * 1e9)))
            body = {"vehicle_id": vid, "seq": seq, "t_send_ns": ns, "t": t, **doc}
            w.add_message(chan(vid, stream), log_time=ns, publish_time=ns, sequence=seq,
                          data=json.dumps(body, separators=(",", ":")).encode())

        def pose(vid: str, stream: str, t: float, seq: int, p: Any, euler: Any) -> None:
            ns = max(0, int(round(t * 1e9)))
            w.add_message(chan(vid, stream), log_time=ns, publish_time=ns, sequence=seq,
                          data=_pose(ns, _v3(p), quat_from_euler(_v3(euler))))

        for k, t in enumerate(ours.t):
            tf = float(t)
            put("ours", "state", tf, k, {"p_L": _f(ours.p_L[k]), "euler": _f(ours.euler[k])})
            put("ours", "setpoint", tf, k, {"ref_p": _f(ours.ref_p[k]),
                                            "euler_r": _f(ours.euler_r[k]),
                                            "thrust_n": float(ours.thrust_n[k])})
            pose("ours", "pose", tf, k, ours.p_L[k], ours.euler[k])
        att_i = np.clip(np.searchsorted(px4.att_t, px4.pos_t), 0, px4.att_t.size - 1)
        for k, t in enumerate(px4.pos_t):
            e = px4.att_euler[att_i[k]]
            put("px4", "state", float(t), k, {"p_L": _f(px4.pos_L[k]), "euler": _f(e)})
            pose("px4", "pose", float(t), k, px4.pos_L[k], e)
        for k, t in enumerate(px4.sp_t):
            put("px4", "setpoint", float(t), k, {"euler_r": _f(px4.sp_euler[k])})
        if px4.truth_t is not None and px4.truth_L is not None:
            for k, t in enumerate(px4.truth_t):
                put("truth", "state", float(t), k, {"p_L": _f(px4.truth_L[k])})
        seq = 0
        for vid, items in (("ours", ours.modes + ours.events), ("px4", px4.modes + px4.failsafe)):
            for t, v in sorted(items):
                put(vid, "events", t, seq, {"name": "mode", "detail": v, "level": "info"})
                seq += 1
        w.finish()  # type: ignore[no-untyped-call]
    return path
