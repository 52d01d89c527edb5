"""The terminal live view: one block per vehicle, redrawn in place (ANSI cursor home)."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

HOME_CLEAR = "\x1b[H"
EOL = "\x1b[K"
EOS = "\x1b[J"


def _f(x: Any, fmt: str = "+.3f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "  n/a "
    return format(float(x), fmt)


def _v(v: Sequence[Any] | None, fmt: str = "+.3f") -> str:
    if v is None:
        return " ".join(["  n/a "] * 3)
    return " ".join(_f(x, fmt) for x in v)


def render(snapshot: dict[str, Any], header: str = "") -> list[str]:
    """Lines of the view for a :meth:`GroundStation.snapshot`."""
    vehicles = snapshot.get("vehicles", {})
    lines = [
        f"offboard ground  {time.strftime('%H:%M:%S')}  vehicles: {len(vehicles)}  {header}",
        "",
    ]
    if not vehicles:
        lines.append("waiting for telemetry (offboard/<id>/state) ...")
    for vid, d in vehicles.items():
        st = d.get("state") or {}
        sp = d.get("setpoint") or {}
        ob = d.get("observer") or {}
        he = d.get("health") or {}
        err = d.get("error")
        enorm = None if not err or None in err else math.sqrt(sum(e * e for e in err))
        armed = "ARMED" if st.get("armed", he.get("armed")) else "disarmed"
        mode = st.get("mode") or he.get("mode") or "?"
        age = d.get("age_s", {}).get("state")
        lost = sum(d.get("lost", {}).values())
        stale = "  LINK STALE" if age is not None and age > 0.5 else ""
        lines += [
            f"[{vid}]  mode {mode:<10} {armed:<8}  state {d.get('state_rate_hz', 0):6.1f} Hz"
            f"  age {_f(age, '.2f')} s  latency {_f(d.get('latency_ms'), '.2f')} ms  lost {lost}"
            f"{stale}",
            f"  pos    {_v(st.get('p_L'))}   ref {_v(sp.get('ref_p'))}  m",
            f"  error  {_v(err)}   |e| {_f(enorm, '.3f')} m",
            f"  d_hat  p {_v(ob.get('d_p'), '+.2f')} m/s2   euler {_v(ob.get('d_euler'), '+.2f')}"
            " rad/s2",
            f"  att    {_v(st.get('euler'), '+.3f')}   cmd {_v(sp.get('euler_r'), '+.3f')} rad"
            f"   thrust {_f(sp.get('thrust_n'), '.2f')} N",
            f"  loop   {_f(he.get('loop_rate_hz'), '.1f')} Hz  jitter p99 "
            f"{_f(_ms(he.get('jitter_p99_s')), '.2f')} ms  max "
            f"{_f(_ms(he.get('jitter_max_s')), '.2f')} ms  overruns {he.get('overruns', 'n/a')}"
            f"  link {_f(he.get('link_age_s'), '.2f')} s"
            f"  vision {_f(he.get('vision_age_s'), '.2f')} s  tel dropped "
            f"{he.get('telemetry_dropped', 'n/a')}",
        ]
        evs = d.get("events", [])[-3:]
        for e in evs:
            ts = time.strftime("%H:%M:%S", time.localtime(e.get("t_wall", 0)))
            lines.append(f"  event  {ts} [{e.get('level')}] {e.get('name')} {e.get('detail')}")
        lines.append("")
    return lines


def _ms(x: Any) -> float | None:
    return None if x is None else float(x) * 1e3


def frame(lines: list[str]) -> str:
    """The escape sequence that redraws ``lines`` in place."""
    return HOME_CLEAR + "".join(line + EOL + "\n" for line in lines) + EOS
