"""The transports under :class:`offboard.io.mavlink_link.MavlinkLink`: a UDP socket and a raw
serial tty, both on the asyncio event loop; each hands received bytes to ``on_data``
and sends whole frames without blocking."""

from __future__ import annotations

import asyncio
import os
import socket
from collections.abc import Callable

from offboard.config.links import BAUDS, LinkError


class Udp:
    """A UDP socket on the event loop (``add_reader``). One wake-up reads every datagram waiting
    (PX4 sends its streams in bursts: one pass of the loop, not one per message). ``peer`` is
    the fixed address (udpout) or whoever spoke last (udpin). Sends never block: a datagram the
    socket cannot take now is dropped (a newer setpoint follows), as are ICMP errors."""

    MAX_BATCH = 64  # datagrams per wake-up: a flood never holds the loop for long

    def __init__(
        self,
        local: tuple[str, int],
        on_data: Callable[[bytes], None],
        fixed_peer: tuple[str, int] | None,
    ) -> None:
        self.on_data = on_data
        self.peer = _resolve(fixed_peer) if fixed_peer is not None else None
        self.fixed = fixed_peer is not None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setblocking(False)
            self.sock.bind(local)
        except OSError:
            self.sock.close()
            raise
        self.send_errors = 0
        self.loop = asyncio.get_running_loop()
        self.loop.add_reader(self.sock.fileno(), self._readable)

    def _readable(self) -> None:
        recv = self.sock.recvfrom
        for _ in range(self.MAX_BATCH):
            try:
                data, addr = recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable etc. (reported on a later read): keep going
                continue
            if not self.fixed:
                self.peer = addr
            self.on_data(data)

    def send(self, data: bytes) -> bool:
        if self.peer is None or self.sock.fileno() < 0:
            return False
        try:
            self.sock.sendto(data, self.peer)
        except OSError:  # buffer full, nobody listening: a radio drops too
            self.send_errors += 1
            return False
        return True

    def close(self) -> None:
        if self.sock.fileno() >= 0:
            self.loop.remove_reader(self.sock.fileno())
            self.sock.close()


def _resolve(addr: tuple[str, int]) -> tuple[str, int]:
    """A host name resolved once (a send never waits on name resolution)."""
    info = socket.getaddrinfo(addr[0], addr[1], socket.AF_INET, socket.SOCK_DGRAM)
    host, port = info[0][4][:2]
    return str(host), int(port)


class Serial:
    """A raw tty on the event loop: reads through ``add_reader``; writes never block and never
    cut a frame. What the UART cannot take now waits in a bounded buffer, written out by an
    ``add_writer`` callback; a frame that does not fit in it is dropped whole (the stream is
    setpoints: a newer one follows). A read or write error, or end of file, is a lost device
    (USB unplugged): reported once through ``on_lost`` and the port closed."""

    MAX_PENDING = 16 * 1024  # bytes: ~0.18 s of line time at 921600 baud

    def __init__(
        self,
        device: str,
        baud: int,
        on_data: Callable[[bytes], None],
        on_lost: Callable[[str], None] = lambda _why: None,
        max_pending: int = MAX_PENDING,
    ) -> None:
        import termios
        import tty

        self.name = f"serial://{device}:{baud}"
        try:
            self.fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise LinkError(f"{self.name}: cannot open: {exc.strerror}") from exc
        try:
            tty.setraw(self.fd)
            attrs = termios.tcgetattr(self.fd)
            attrs[4] = attrs[5] = BAUDS[baud]
            termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
        except (OSError, termios.error) as exc:
            os.close(self.fd)
            raise LinkError(f"{self.name}: not a serial port: {exc}") from exc
        self.on_data = on_data
        self.on_lost = on_lost
        self.max_pending = max_pending
        self.pending = bytearray()  # the tail of a frame being written, then whole frames
        self.frames_dropped = 0
        self.partial_writes = 0
        self.lost: str | None = None
        self._writing = False
        self.loop = asyncio.get_running_loop()
        self.loop.add_reader(self.fd, self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self.fd, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._lose(f"read failed: {exc.strerror or exc}")
            return
        if not data:
            self._lose("end of file")
            return
        self.on_data(data)

    def send(self, data: bytes) -> bool:
        """Queue one or more whole frames; False when they were dropped (buffer full, lost)."""
        if self.lost is not None:
            return False
        if self.pending:
            if len(self.pending) + len(data) > self.max_pending:
                self.frames_dropped += 1
                return False
            self.pending += data
            return True
        try:
            n = os.write(self.fd, data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError as exc:
            self._lose(f"write failed: {exc.strerror or exc}")
            return False
        if n < len(data):
            self.partial_writes += 1
            self.pending += data[n:]
            self._want_writes(True)
        return True

    def _writable(self) -> None:
        try:
            n = os.write(self.fd, self.pending)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._lose(f"write failed: {exc.strerror or exc}")
            return
        del self.pending[:n]
        if not self.pending:
            self._want_writes(False)

    def _want_writes(self, on: bool) -> None:
        if on and not self._writing:
            self.loop.add_writer(self.fd, self._writable)
        elif not on and self._writing:
            self.loop.remove_writer(self.fd)
        self._writing = on

    def _lose(self, why: str) -> None:
        if self.lost is not None:
            return
        self.lost = f"{self.name}: {why}"
        self._release()
        self.on_lost(self.lost)

    def _release(self) -> None:
        if self.fd < 0:
            return
        self.loop.remove_reader(self.fd)
        self._want_writes(False)
        self.pending.clear()
        os.close(self.fd)
        self.fd = -1

    def close(self) -> None:
        self._release()
