"""A simulated flight that feeds a TelemetryPublisher: for tests, benchmarks and trying the
ground station without the flight service (``offboard ground feed``).

The vehicle tracks a horizontal circle (radius 0.5 m, 1 m up, period 8 s) through a first-order
lag, pushed by a gust ``d_p`` that the "observer" estimates with a lag. The loop runs on
absolute deadlines like the flight service's and measures its own jitter, which is what the
stalled-subscriber benchmark compares.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

from offboard.core.types import AttitudeCommand, DisturbanceEstimate, State, TrajectoryPoint, Vec3
from offboard.io.telemetry import HealthSample
from offboard.io.telemetry_pub import TelemetryPublisher


@dataclass(slots=True)
class SimulatedFlight:
    """Deterministic synthetic flight; ``step(t)`` gives (state, ref, cmd, d_hat, d_true)."""

    radius_m: float = 0.5
    height_m: float = 1.0
    period_s: float = 8.0
    phase: float = 0.0
    centre: Vec3 = (0.0, 0.0, 0.0)
    gust_m_s2: float = 0.4
    _p: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _d_hat: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _t_last: float | None = None

    def reference(self, t: float) -> TrajectoryPoint:
        w = 2.0 * math.pi / self.period_s
        a = w * t + self.phase
        r, c = self.radius_m, self.centre
        return TrajectoryPoint(
            (c[0] + r * math.cos(a), c[1] + r * math.sin(a), c[2] + self.height_m),
            (-r * w * math.sin(a), r * w * math.cos(a), 0.0),
            (-r * w * w * math.cos(a), -r * w * w * math.sin(a), 0.0),
            yaw=0.0,
        )

    def gust(self, t: float) -> Vec3:
        g = self.gust_m_s2
        return (g * math.sin(0.7 * t), g * 0.5 * math.cos(0.3 * t), -g * 0.3 * math.sin(0.5 * t))

    def step(self, t: float) -> tuple[State, TrajectoryPoint, AttitudeCommand, Vec3, Vec3]:
        ref = self.reference(t)
        d = self.gust(t)
        dt = 0.0 if self._t_last is None else max(0.0, t - self._t_last)
        if self._t_last is None:
            self._p = list(ref.p)
        self._t_last = t
        k = 1.0 - math.exp(-dt / 0.15)  # position lag 0.15 s
        kd = 1.0 - math.exp(-dt / 0.3)  # observer lag 0.3 s
        for i in range(3):
            self._p[i] += k * (ref.p[i] + 0.02 * d[i] - self._p[i])
            self._d_hat[i] += kd * (d[i] - self._d_hat[i])
        p = (self._p[0], self._p[1], self._p[2])
        theta = math.atan2(ref.a[0] - self._d_hat[0], 9.81)
        phi = -math.atan2(ref.a[1] - self._d_hat[1], 9.81)
        st = State(p, ref.v, (phi * 0.9, theta * 0.9, 0.0), (0.0, 0.0, 0.0))
        cmd = AttitudeCommand((phi, theta, 0.0), 1.354 * (9.81 + ref.a[2] - self._d_hat[2]), 9.81)
        d_hat = (self._d_hat[0], self._d_hat[1], self._d_hat[2])
        return st, ref, cmd, d_hat, d


def percentile(xs: list[float], q: float) -> float:
    if not xs:
        return math.nan
    s = sorted(xs)
    i = min(len(s) - 1, max(0, math.ceil(q / 100.0 * len(s)) - 1))
    return s[i]


def feed(
    pub: TelemetryPublisher,
    duration_s: float,
    rate_hz: float = 100.0,
    flight: SimulatedFlight | None = None,
    stop: threading.Event | None = None,
    mode: str = "offboard",
    offer_times: list[float] | None = None,
) -> list[float]:
    """Run the simulated vehicle's loop for ``duration_s`` on absolute deadlines, offering
    state, setpoint, observer and health each tick; returns the per-tick jitter (s).
    ``offer_times`` (if given) receives the time (s) each tick spent in the ``offer_*`` calls."""
    fl = flight or SimulatedFlight()
    period = 1.0 / rate_hz
    t0 = time.monotonic()
    n_ticks = int(round(duration_s * rate_hz))
    jit: list[float] = []
    window: list[float] = []
    overruns = 0
    pub.event("mode", f"-> {mode}", t=0.0)
    for k in range(n_ticks):
        if stop is not None and stop.is_set():
            break
        deadline = t0 + k * period
        now = time.monotonic()
        if deadline > now:
            time.sleep(deadline - now)
        woke = time.monotonic()
        j = woke - deadline
        if j > period:
            overruns += 1
        jit.append(j)
        window.append(j)
        t = deadline - t0
        st, ref, cmd, d_hat, d_true = fl.step(t)
        t_offer = time.perf_counter()
        pub.offer_state(t, st, armed=True, mode=mode)
        pub.offer_setpoint(t, ref, cmd, thrust_norm=0.5)
        pub.offer_observer(
            t, DisturbanceEstimate(d_hat, (0.0, 0.0, 0.0)), DisturbanceEstimate(d_true)
        )
        if len(window) >= rate_hz / 2:
            pub.offer_health(
                HealthSample(
                    t,
                    loop_rate_hz=rate_hz,
                    jitter_p99_s=percentile(window, 99.0),
                    jitter_max_s=max(window),
                    overruns=overruns,
                    link_age_s=0.01,
                    vision_age_s=0.033,
                    armed=True,
                    mode=mode,
                    estimate_ok=True,
                )
            )
            window = []
        if offer_times is not None:
            offer_times.append(time.perf_counter() - t_offer)
    return jit
