"""Bad input never kills the simulated vehicle: 10,000 random and mutated MAVLink frames over
real UDP, while it hovers; it keeps its heartbeat and still flies a hover afterwards (issue 5,
acceptance). Instance 30."""

from __future__ import annotations

import math
import random
import socket

from pymavlink.dialects.v20 import common as mavlink2

from offboard.core import model
from offboard.io.px4 import MavResult, Px4Mode
from offboard.sim.vehicle import VehicleConfig, start_vehicle
from offboard.sim.vehicle.mavlink import EndpointConfig
from tests.support.pilot import PymavlinkPilot

N_FRAMES = 10_000
INSTANCE = 30
OUR_SYSID = 1 + INSTANCE


def _valid_frames(rng: random.Random, mav: mavlink2.MAVLink) -> list[bytes]:
    """Well-formed frames with hostile content (NaN, inf, huge, wrong targets)."""
    bad_f = [math.nan, math.inf, -math.inf, 1e30, -1e30, 0.0, 1.5, -0.2]

    def f() -> float:
        return rng.choice(bad_f) if rng.random() < 0.5 else rng.uniform(-1e3, 1e3)

    other = rng.choice([s for s in range(1, 255) if s != OUR_SYSID])
    frames = [
        # set-points aimed at us with non-finite or out-of-range content
        mav.set_attitude_target_encode(0, OUR_SYSID, 1, rng.randrange(256),
                                       [f(), f(), f(), f()], f(), f(), f(), f()),
        mav.set_position_target_local_ned_encode(0, OUR_SYSID, 1, rng.randrange(30),
                                                 rng.randrange(4096), *[rng.choice(bad_f)] * 3,
                                                 f(), f(), f(), f(), f(), f(), f(), f()),
        mav.vision_position_estimate_encode(rng.randrange(2**40), f(), f(), f(), f(), f(), f(),
                                            [f() for _ in range(21)]),
        mav.param_set_encode(OUR_SYSID, 1, bytes(rng.randrange(32, 127) for _ in range(16)),
                             f(), rng.randrange(12)),
        mav.param_request_read_encode(OUR_SYSID, 1, b"NO_SUCH_PARAM", rng.randrange(-5, 500)),
        mav.command_long_encode(OUR_SYSID, 1, rng.choice([511, 512, 519, 520, 410, 31999]), 0,
                                f(), f(), f(), f(), f(), f(), f()),
        # commands for another vehicle: must be ignored
        mav.command_long_encode(other, 1, rng.choice([400, 176, 21, 22]), 0, 0, 0, 0, 0, 0, 0, 0),
        mav.timesync_encode(rng.randrange(2**62), rng.randrange(2**62)),
        mav.heartbeat_encode(6, 8, 0, 0, 0, 3),
    ]
    return [bytes(m.pack(mav)) for m in frames]


def _mutate(rng: random.Random, frame: bytes) -> bytes:
    b = bytearray(frame)
    kind = rng.randrange(5)
    if kind == 0:  # bit flips
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif kind == 1:  # truncation
        b = b[: rng.randrange(1, len(b))]
    elif kind == 2:  # length field lies
        if len(b) > 1:
            b[1] = rng.randrange(256)
    elif kind == 3:  # unknown message id with a plausible frame
        if len(b) > 9:
            b[7], b[8], b[9] = rng.randrange(256), rng.randrange(256), rng.randrange(256)
    else:  # two frames glued with junk between
        b = b + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20))) + frame
    return bytes(b)


def test_10000_fuzzed_frames_keep_the_heartbeat_and_the_hover() -> None:
    rng = random.Random(1234)
    h = start_vehicle(VehicleConfig(), EndpointConfig(instance=INSTANCE, gcs_port=0),
                      lockstep=True)
    v = h.vehicle
    pilot = PymavlinkPilot(14540 + INSTANCE, advance=h.advance, clock=lambda: v.t)
    fuzz = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert pilot.wait_heartbeat(2.0) is not None
        v.params.set("MIS_TAKEOFF_ALT", 1.0, persist=False)
        assert pilot.takeoff() == MavResult.ACCEPTED
        assert pilot.arm() == MavResult.ACCEPTED
        assert pilot.wait(lambda: pilot.mode == "AUTO.LOITER", 10.0)
        target = ("127.0.0.1", h.ports["offboard"])
        mav = mavlink2.MAVLink(None, srcSystem=200, srcComponent=1)
        sent = 0
        hb_before = len(pilot.heartbeats)
        t_fuzz0 = v.t
        while sent < N_FRAMES:
            for _ in range(10):  # about 830 frames per simulated second, 12 s
                r = rng.random()
                if r < 0.25:
                    data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
                elif r < 0.6:
                    data = _mutate(rng, rng.choice(_valid_frames(rng, mav)))
                else:
                    data = rng.choice(_valid_frames(rng, mav))
                fuzz.sendto(data, target)
                sent += 1
            pilot.step(0.012)  # three inner ticks
        fuzz_s = v.t - t_fuzz0
        # heartbeat kept at 1 Hz through the fuzz
        assert fuzz_s >= 9.9
        assert len(pilot.heartbeats) - hb_before >= int(fuzz_s) - 1
        c = v.counters
        assert c.bad_frames > 1000 and c.rejected_setpoints > 100
        assert c.unknown_messages > 0
        # the vehicle is still hovering where it was, armed, in AUTO.LOITER
        assert pilot.mode == "AUTO.LOITER" and pilot.armed
        assert math.dist(v.true_state.p_L, (0.0, 0.0, 1.0)) < 0.1
        # and it still flies an offboard attitude hover afterwards
        hover = model.thrust_norm_from_force(v.vp, v.vp.hover_thrust_n)
        for _ in range(50):
            pilot.attitude_setpoint((1.0, 0.0, 0.0, 0.0), hover)
            pilot.step(0.02)
        assert pilot.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
        z0 = v.true_state.p_L[2]
        for _ in range(100):
            pilot.attitude_setpoint((1.0, 0.0, 0.0, 0.0), hover)
            pilot.step(0.02)
        assert pilot.mode == "OFFBOARD" and pilot.armed
        assert abs(v.true_state.p_L[2] - z0) < 0.2
        print(f"fuzz: {sent} frames over {fuzz_s:.1f} s simulated, counters {c.as_dict()}")
    finally:
        fuzz.close()
        pilot.close()
        h.stop()
