"""Receiving MAVLink without decoding what nobody reads.

PX4 sends the companion several hundred messages a second, most of which the service never
looks at (they are only handed on to MAVSDK as raw frames). pymavlink's parser decodes every
one of them in Python, byte by byte; here a datagram (or a serial read) is cut into frames with
a few slices, each frame's checksum is checked in C (``fastcrc``, as pymavlink itself does),
and a message is decoded only when something reads one of its fields: :class:`RxMessage`
answers ``get_type``, ``get_msgId``, ``get_srcSystem`` and ``get_msgbuf`` from the header and
hands any other attribute to pymavlink's own decoding of the frame, done once. The hot streams
are read without building a pymavlink message at all (:func:`field_reader`), and the setpoint
stream is framed the same way (:func:`frame_v2`, byte for byte what pymavlink's ``pack`` makes).

Framing follows pymavlink's robust parsing: bytes before a start marker are one error, a frame
with a bad checksum or unknown incompatibility flags is one error and is skipped whole, a frame
cut at the end of a read waits for the next read, and a message id outside the dialect is
counted but never handed on (pymavlink gives it no id or sender).
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mav

__all__ = ["FrameSplitter", "RxMessage", "field_reader", "frame_v2"]

_V2, _V1 = 0xFD, 0xFE
_IFLAG_SIGNED = 0x01
_SIGNATURE_LEN = 13
_CRC_EXTRA: dict[int, int] = {i: cls.crc_extra for i, cls in mav.mavlink_map.items()}
_NAMES: dict[int, str] = {i: cls.msgname for i, cls in mav.mavlink_map.items()}
_mcrf4xx: Callable[[bytes, int], int] | None = getattr(mav, "mcrf4xx", None)
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


def _crc(data: bytes, extra: int) -> int:
    """CRC-16/MCRF4XX of ``data`` then the message's CRC_EXTRA byte (MAVLink's checksum)."""
    if _mcrf4xx is not None:
        return _mcrf4xx(bytes((extra,)), _mcrf4xx(data, 0xFFFF))
    acc = mav.x25crc(data)
    acc.accumulate(bytes((extra,)))
    return int(acc.crc)


class RxMessage:
    """One received message, decoded on first use (see the module doc)."""

    __slots__ = ("_buf", "_decoded", "_mav", "_p0", "_p1", "comp", "msg_id", "sys")

    def __init__(
        self, msg_id: int, sys: int, comp: int, buf: bytes, p0: int, p1: int, mav_: Any
    ) -> None:
        self.msg_id, self.sys, self.comp = msg_id, sys, comp
        self._buf, self._p0, self._p1 = buf, p0, p1
        self._mav = mav_
        self._decoded: Any = None

    def get_type(self) -> str:
        return _NAMES[self.msg_id]

    def get_msgId(self) -> int:
        return self.msg_id

    def get_srcSystem(self) -> int:
        return self.sys

    def get_srcComponent(self) -> int:
        return self.comp

    def get_msgbuf(self) -> bytes:
        return self._buf

    @property
    def payload(self) -> bytes:
        return self._buf[self._p0 : self._p1]

    def decoded(self) -> Any:
        """The pymavlink message of this frame (decoded once)."""
        if self._decoded is None:
            self._decoded = self._mav.decode(bytearray(self._buf))
        return self._decoded

    def __getattr__(self, name: str) -> Any:  # any field or method of the pymavlink message
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.decoded(), name)

    def __repr__(self) -> str:
        return f"RxMessage({self.decoded()})"


class FrameSplitter:
    """Cuts received bytes into :class:`RxMessage` frames (MAVLink 1 and 2), checking each
    checksum; ``errors`` counts what pymavlink would have reported as bad data."""

    def __init__(self, decoder: Any) -> None:
        self._decoder = decoder  # a pymavlink MAVLink object: decodes a frame on first use
        self._rest = b""
        self.errors = 0
        self.unknown = 0

    def feed(self, data: bytes) -> list[RxMessage]:
        buf = self._rest + data if self._rest else bytes(data)
        out: list[RxMessage] = []
        i, n = 0, len(buf)
        while i < n:
            magic = buf[i]
            if magic != _V2 and magic != _V1:
                i = _next_marker(buf, i + 1, n)
                self.errors += 1
                continue
            if n - i < 3:
                break
            plen = buf[i + 1]
            if magic == _V2:
                flags = buf[i + 2]
                end = i + 12 + plen + (_SIGNATURE_LEN if flags & _IFLAG_SIGNED else 0)
                if end > n:
                    break
                if flags & ~_IFLAG_SIGNED:
                    self.errors += 1
                    i = end
                    continue
                p0 = 10
                sys_, comp = buf[i + 5], buf[i + 6]
                msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
            else:
                end = i + 8 + plen
                if end > n:
                    break
                p0 = 6
                sys_, comp, msg_id = buf[i + 3], buf[i + 4], buf[i + 5]
            c = i + p0 + plen  # the checksum's offset
            extra = _CRC_EXTRA.get(msg_id)
            if extra is None:
                self.unknown += 1
            elif _crc(buf[i + 1 : c], extra) != buf[c] | (buf[c + 1] << 8):
                self.errors += 1
            else:
                frame = buf[i:end] if (i or end != n) else buf
                out.append(RxMessage(msg_id, sys_, comp, frame, p0, p0 + plen, self._decoder))
            i = end
        self._rest = buf[i:] if i < n else b""
        return out


def _next_marker(buf: bytes, i: int, n: int) -> int:
    a, b = buf.find(b"\xfd", i), buf.find(b"\xfe", i)
    if a < 0:
        return b if b >= 0 else n
    return a if b < 0 else min(a, b)


def field_reader(msg_id: int, names: tuple[str, ...]) -> Callable[[bytes], tuple[Any, ...]]:
    """A function payload -> the values of the scalar fields ``names`` of message ``msg_id``,
    read with one ``struct`` unpack (a MAVLink 2 payload cut short of its trailing zeros is
    padded back, as pymavlink does)."""
    cls = mav.mavlink_map[msg_id]
    size = cls.unpacker.size
    starts = [sum(cls.lengths[: cls.orders[k]]) for k in range(len(cls.fieldnames))]
    idx = []
    for name in names:
        k = cls.fieldnames.index(name)
        if cls.lengths[cls.orders[k]] != 1:
            raise ValueError(f"{cls.msgname}.{name} is an array")
        idx.append(starts[k])
    get = operator.itemgetter(*idx)
    unpack = cls.unpacker.unpack
    zeros = bytes(size)

    def read(payload: bytes) -> tuple[Any, ...]:
        if len(payload) != size:
            payload = (payload + zeros)[:size]
        v = get(unpack(payload))
        return v if isinstance(v, tuple) else (v,)

    return read


def frame_v2(mav_: Any, msg_id: int, payload: bytes) -> bytes:
    """One unsigned MAVLink 2 frame of ``payload`` (the message's packed fields) from the
    system/component/sequence of the pymavlink object ``mav_``, trailing zeros cut as
    pymavlink cuts them."""
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:
        n -= 1
    head = _HEADER_V2.pack(
        _V2, n, 0, 0, mav_.seq, mav_.srcSystem, mav_.srcComponent, msg_id & 0xFFFF, msg_id >> 16
    )
    body = head[1:] + payload[:n]
    return bytes((_V2,)) + body + _CRC.pack(_crc(body, _CRC_EXTRA[msg_id]))
