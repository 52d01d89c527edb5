"""The simulated vehicle's true pose as UDP datagrams on loopback (``--truth-port``): what a motion
capture system would see, for ``offboard mocap replay sitl:PORT`` to turn into mocap fixes with
the noise and latency it is told.

One JSON datagram per period of simulated time: ``{"t": t_sim, "p_L": [x, y, z], "euler":
[phi, theta, psi]}`` (lab frame L, ZYX Euler angles of B in L). Sending never blocks and never
fails the vehicle: a datagram nobody reads is lost.
"""

from __future__ import annotations

import contextlib
import json
import socket
from typing import Any

from offboard.core.types import State


class TruthSender:
    """Plugs into the runner's per-tick camera hook (forwarding to ``inner`` if given)."""

    def __init__(
        self, port: int, rate_hz: float = 200.0, inner: Any = None, host: str = "127.0.0.1"
    ) -> None:
        if not 0 < port < 65536:
            raise ValueError(f"truth port {port}: expected 1..65535")
        self.addr = (host, port)
        self.period = 1.0 / rate_hz
        self.inner = inner
        self.next_t = 0.0
        self.sent = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)

    def maybe_render(self, t: float, state: State) -> None:
        if self.inner is not None:
            self.inner.maybe_render(t, state)
        if t + 1e-9 < self.next_t:
            return
        self.next_t = max(self.next_t + self.period, t)
        msg = {"t": t, "p_L": list(state.p_L), "euler": list(state.euler)}
        with contextlib.suppress(OSError):  # nobody listening yet, or a full buffer
            self._sock.sendto(json.dumps(msg).encode(), self.addr)
            self.sent += 1

    def close(self) -> None:
        if self.inner is not None:
            close = getattr(self.inner, "close", None)
            if close is not None:
                close()
        self._sock.close()
