"""One UDP MAVLink link of the simulated vehicle: socket, partner, sequence numbers, parser,
stream schedule and the injected link faults (one-way delay, loss)."""

from __future__ import annotations

import random
import socket
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from offboard.io import px4

# Datagrams read per link and call: a flood (or a backlog after a stall) is read in slices
# between physics ticks, so the vehicle's clock and streams never wait for the input to end.
RECEIVE_BATCH = 64


@dataclass
class LinkSpec:
    name: str
    bind_port: int
    remote_port: int
    streams: dict[int, float]
    host: str = "127.0.0.1"


@dataclass
class _Pending:
    due: float
    data: bytes
    addr: tuple[str, int] = ("", 0)


def _reset_parser(mav: mavlink2.MAVLink) -> None:
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


class UdpLink:
    """One UDP MAVLink link: socket, sender state, parser, stream schedule, faults."""

    def __init__(
        self,
        spec: LinkSpec,
        system_id: int,
        clock: Callable[[], float],
        rng: random.Random,
    ) -> None:
        self.spec = spec
        self.clock = clock
        self.rng = rng
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((spec.host, spec.bind_port))
        self.sock.setblocking(False)
        self.remote: tuple[str, int] = (spec.host, spec.remote_port)
        self._partner_locked = False
        comp = px4.AUTOPILOT_COMPONENT_ID
        self.tx = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=comp)
        self.rx = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=comp)
        self.rx.robust_parsing = True
        self.intervals: dict[int, float] = {
            m: (1.0 / hz if hz > 0.0 else 0.0) for m, hz in spec.streams.items()
        }
        self.next_due: dict[int, float] = {m: 0.0 for m in self.intervals}
        self.delay_s = 0.0
        self.loss = 0.0
        self._out: deque[_Pending] = deque()
        self._in: deque[_Pending] = deque()
        self.sent = 0
        self.received = 0
        self.dropped = 0
        self.send_errors = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    # --- out ------------------------------------------------------------------------------------

    def send(self, msg: Any) -> None:
        try:
            data = bytes(msg.pack(self.tx))
        except Exception:  # a value out of range for its field: never kill the loop
            self.send_errors += 1
            return
        self.send_raw(data)

    def send_raw(self, data: bytes) -> None:
        if self.loss > 0.0 and self.rng.random() < self.loss:
            self.dropped += 1
            return
        if self.delay_s > 0.0:
            self._out.append(_Pending(self.clock() + self.delay_s, data))
            return
        self._sendto(data)

    def _sendto(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.remote)
            self.sent += 1
        except OSError:  # nobody listening (ECONNREFUSED), buffer full: a radio drops too
            self.send_errors += 1

    def flush(self) -> None:
        now = self.clock()
        while self._out and self._out[0].due <= now:
            self._sendto(self._out.popleft().data)

    # --- in -------------------------------------------------------------------------------------

    def receive(self, limit: int = RECEIVE_BATCH) -> list[bytes]:
        """Datagrams that are due (after the injected delay and loss), at most ``limit`` read
        from the socket: under a flood the rest waits (or the kernel drops it), the physics
        does not."""
        out: list[bytes] = []
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP errors surface here on Linux: ignore them
                continue
            self.received += 1
            # Partner: the configured port, or the first other sender (then locked, as PX4's UDP
            # link keeps its first partner): a stray sender does not steal the streams.
            if not self._partner_locked or addr[1] == self.spec.remote_port:
                self.remote = (addr[0], addr[1])
                self._partner_locked = True
            if self.loss > 0.0 and self.rng.random() < self.loss:
                self.dropped += 1
                continue
            if self.delay_s > 0.0:
                self._in.append(_Pending(self.clock() + self.delay_s, data, addr))
            else:
                out.append(data)
        now = self.clock()
        while self._in and self._in[0].due <= now:
            out.append(self._in.popleft().data)
        return out

    def parse(self, data: bytes) -> list[Any]:
        _reset_parser(self.rx)
        try:
            msgs = self.rx.parse_buffer(data)
        except Exception:
            msgs = None
            return [mavlink2.MAVLink_bad_data(bytearray(data[:16]), "parser error")]
        leftover = self.rx.buf_len() > 0
        _reset_parser(self.rx)
        res = list(msgs or [])
        if leftover:
            res.append(mavlink2.MAVLink_bad_data(bytearray(data[-16:]), "truncated frame"))
        return res
