"""The link's frame splitter against pymavlink's own parser: the same messages, the same field
values, the same count of bad data, whatever the cut of the byte stream."""

from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v20 import common as mav

from offboard.io.mavlink_rx import FrameSplitter, field_reader


def _frames(seed: int) -> list[bytes]:
    rng = random.Random(seed)
    tx = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for k in range(60):
        r = rng.random
        kind = k % 6
        if kind == 0:
            m = tx.attitude_quaternion_encode(k, r(), r(), r(), r(), r(), r(), r())
        elif kind == 1:
            m = tx.highres_imu_encode(k, *[r() for _ in range(13)], 7)
        elif kind == 2:
            m = tx.heartbeat_encode(2, 12, 0x81, 6, 4)
        elif kind == 3:
            m = tx.statustext_encode(4, b"hello PX4")
        elif kind == 4:
            m = tx.local_position_ned_encode(k, r(), r(), r(), r(), r(), r())
        else:
            m = tx.param_value_encode(b"MPC_XY_P", r(), 9, 900, k)
        out.append(bytes(m.pack(tx, force_mavlink1=(k % 7 == 3))))
    return out


def _pymavlink(stream: list[bytes]) -> tuple[list[dict], int]:
    rx = mav.MAVLink(None)
    rx.robust_parsing = True
    msgs, bad = [], 0
    for chunk in stream:
        for m in rx.parse_buffer(chunk) or []:
            if m.get_type() == "BAD_DATA":
                bad += 1
            else:
                msgs.append(m.to_dict())
    return msgs, bad


def _splitter(stream: list[bytes]) -> tuple[list[dict], int]:
    sp = FrameSplitter(mav.MAVLink(None))
    msgs = []
    for chunk in stream:
        msgs += [m.to_dict() for m in sp.feed(chunk)]
    return msgs, sp.errors


@pytest.mark.parametrize("seed", range(6))
def test_same_messages_as_pymavlink_however_the_bytes_are_cut(seed: int) -> None:
    rng = random.Random(seed)
    frames = _frames(seed)
    blob = bytearray(b"".join(frames))
    # garbage between frames, one flipped payload byte (bad checksum)
    blob[len(frames[0]) + 3] ^= 0x55
    blob[len(blob) // 2 : len(blob) // 2] = b"\x00\x11garbage\x22"
    cuts = sorted(rng.sample(range(1, len(blob)), 25))
    stream = [bytes(blob[a:b]) for a, b in zip([0, *cuts], [*cuts, len(blob)], strict=True)]
    want, want_bad = _pymavlink(stream)
    got, got_bad = _splitter(stream)
    assert got == want
    assert got_bad == want_bad > 0


def test_a_frame_cut_in_two_waits_for_its_end() -> None:
    frame = _frames(1)[0]
    sp = FrameSplitter(mav.MAVLink(None))
    assert sp.feed(frame[:7]) == []
    (m,) = sp.feed(frame[7:])
    assert m.get_type() == "ATTITUDE_QUATERNION" and m.get_msgbuf() == frame
    assert sp.errors == 0


def test_the_field_reader_reads_what_pymavlink_decodes() -> None:
    tx = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = bytes(
        tx.highres_imu_encode(
            123456789, 0.5, -0.25, -9.75, 0.1, 0.2, 0.3, 0, 0, 0, 0, 0, 0, 0, 0
        ).pack(tx)
    )
    (m,) = FrameSplitter(mav.MAVLink(None)).feed(frame)
    names = ("time_usec", "xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro")
    assert field_reader(mav.MAVLINK_MSG_ID_HIGHRES_IMU, names)(m.payload) == tuple(
        getattr(m.decoded(), n) for n in names
    )
    with pytest.raises(ValueError, match="array"):
        field_reader(mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, ("repr_offset_q",))


@pytest.mark.parametrize("thrust", [0.0, 0.37, 1.0])
def test_the_setpoint_frame_is_byte_for_byte_pymavlinks(thrust: float) -> None:
    from offboard.io.mavlink_link import ATT_IGNORE_BODY_RATES, MavlinkLink

    link = MavlinkLink("udpout://127.0.0.1:9", clock=lambda: 12.3456)
    sent: list[bytes] = []
    link.send_raw = lambda data: sent.append(data) or True  # type: ignore[method-assign]
    q = (0.9, 0.1, -0.3, 0.2)
    assert link.send_attitude_target(q, thrust)
    ref = mav.MAVLink(None, srcSystem=1, srcComponent=191)
    want = ref.set_attitude_target_encode(
        link.time_boot_ms(), 1, 1, ATT_IGNORE_BODY_RATES, list(q), 0.0, 0.0, 0.0, thrust
    ).pack(ref)
    assert sent == [bytes(want)]
