"""Loopback frame transport (simulated vehicle -> companion pipeline on one machine).

Frames travel through shared memory; only a small notification datagram crosses a loopback UDP
socket, so a 1080p stream at 30 Hz costs one ~8 MB copy per frame on each side and no
serialisation. The server owns ``slots`` shared-memory slots and writes them round-robin; each
slot starts with a header ``(seq, t, registered, valid)`` whose ``seq`` is written last and
checked again after the client's copy (a slot overwritten mid-copy is dropped, never torn).

Server (vehicle side)::

    server = FrameServer(port=0)          # port 0: any free loopback port, see server.port
    server.publish(frame)                 # non-blocking (a small thread answers subscriptions)
    server.close()

Client (companion side, any process)::

    client = FrameClient(port)            # subscribes; raises TransportError if no server
    frame = client.read(timeout_s=1.0)    # newest frame or None on timeout (a FrameSource)
    client.close()

The client always returns the newest frame it was told about; frames it could not keep up with
are skipped (``client.skipped`` counts them).
"""

from __future__ import annotations

import contextlib
import select
import socket
import struct
import threading
from collections.abc import Callable
from multiprocessing import resource_tracker, shared_memory

import numpy as np

from vision.frames import Closing, Frame

HEADER = struct.Struct("<qdii")  # seq, t, registered, valid
NOTE = struct.Struct("<4sIq")  # b"FRM1", slot, seq
SUB = b"SUB1"
UNSUB = b"BYE1"
_OWN_SEGMENTS: set[str] = set()  # created by servers of this process


class TransportError(RuntimeError):
    """No server answered, or the shared memory could not be attached."""


def _slot_size(colour_shape: tuple[int, int, int], depth_shape: tuple[int, int]) -> int:
    return HEADER.size + int(np.prod(colour_shape)) + 2 * int(np.prod(depth_shape))


class FrameServer(Closing):
    """Publishes frames of fixed shapes to any number of loopback clients."""

    def __init__(
        self,
        port: int = 0,
        colour_shape: tuple[int, int, int] = (1080, 1920, 3),
        depth_shape: tuple[int, int] = (424, 512),
        slots: int = 3,
    ) -> None:
        self.colour_shape = colour_shape
        self.depth_shape = depth_shape
        self.slots = slots
        self._size = _slot_size(colour_shape, depth_shape)
        self._shm = shared_memory.SharedMemory(create=True, size=self._size * slots)
        _OWN_SEGMENTS.add(self._shm.name)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", port))
        self._sock.settimeout(0.2)
        self.port = int(self._sock.getsockname()[1])
        self._clients: set[tuple[str, int]] = set()
        self._lock = threading.Lock()
        self._next = 0
        self.published = 0
        # subscriptions are answered by a thread that sleeps in recvfrom (no polling)
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="frame-server", daemon=True)
        self._thread.start()

    @property
    def shm_name(self) -> str:
        return self._shm.name

    def _serve(self) -> None:
        while not self._closing.is_set():
            try:
                data, addr = self._sock.recvfrom(64)
            except (TimeoutError, InterruptedError):
                continue
            except OSError:
                if self._closing.is_set():
                    return
                continue
            if data == SUB:
                with self._lock:
                    self._clients.add(addr)
                c, d = self.colour_shape, self.depth_shape
                reply = (f"OK1 {self._shm.name} {self.slots} {c[0]} {c[1]} {c[2]} "
                         f"{d[0]} {d[1]}").encode()
                with contextlib.suppress(OSError):
                    self._sock.sendto(reply, addr)
            elif data == UNSUB:
                with self._lock:
                    self._clients.discard(addr)

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self._clients)

    def publish(self, frame: Frame) -> None:
        """Copy the frame into the next slot and notify the clients. Raises ValueError on a
        frame of another shape (the clients mapped fixed shapes)."""
        if frame.colour_bgr.shape != self.colour_shape or frame.colour_bgr.dtype != np.uint8:
            raise ValueError(f"FrameServer: colour {frame.colour_bgr.shape} "
                             f"{frame.colour_bgr.dtype}, expected {self.colour_shape} uint8")
        if frame.depth_mm.shape != self.depth_shape or frame.depth_mm.dtype != np.uint16:
            raise ValueError(f"FrameServer: depth {frame.depth_mm.shape} "
                             f"{frame.depth_mm.dtype}, expected {self.depth_shape} uint16")
        slot = self._next
        self._next = (self._next + 1) % self.slots
        base = slot * self._size
        buf = self._shm.buf
        assert buf is not None
        # invalidate, write the data, then the header with the new seq
        HEADER.pack_into(buf, base, -1, 0.0, 0, 0)
        nc = int(np.prod(self.colour_shape))
        col = np.ndarray(self.colour_shape, np.uint8, buf, base + HEADER.size)
        col[...] = frame.colour_bgr
        dep = np.ndarray(self.depth_shape, np.uint16, buf, base + HEADER.size + nc)
        dep[...] = frame.depth_mm
        HEADER.pack_into(buf, base, int(frame.seq), float(frame.t), int(frame.registered), 1)
        note = NOTE.pack(b"FRM1", slot, int(frame.seq))
        with self._lock:
            clients = list(self._clients)
        for addr in clients:
            try:
                self._sock.sendto(note, addr)
            except OSError:
                with self._lock:
                    self._clients.discard(addr)
        self.published += 1

    def close(self) -> None:
        self._closing.set()
        self._thread.join(1.0)
        with contextlib.suppress(OSError):
            self._sock.close()
        with contextlib.suppress(Exception):
            self._shm.close()
        with contextlib.suppress(Exception):
            self._shm.unlink()


class FrameClient(Closing):
    """Receives frames from a :class:`FrameServer` on the same machine (a frame source)."""

    def __init__(self, port: int, connect_timeout_s: float = 2.0) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._server = ("127.0.0.1", int(port))
        reply = None
        deadline_tries = max(1, int(connect_timeout_s / 0.2))
        for _ in range(deadline_tries):
            self._sock.sendto(SUB, self._server)
            r, _, _ = select.select([self._sock], [], [], 0.2)
            if not r:
                continue
            try:
                data, _ = self._sock.recvfrom(256)
            except ConnectionRefusedError:
                continue
            if data.startswith(b"OK1 "):
                reply = data.decode().split()
                break
        if reply is None:
            self._sock.close()
            raise TransportError(f"no frame server answered on 127.0.0.1:{port}")
        name = reply[1]
        self.slots = int(reply[2])
        self.colour_shape = (int(reply[3]), int(reply[4]), int(reply[5]))
        self.depth_shape = (int(reply[6]), int(reply[7]))
        try:
            self._shm = shared_memory.SharedMemory(name=name)
        except FileNotFoundError as exc:
            self._sock.close()
            raise TransportError(f"frame server's shared memory {name!r} is gone") from exc
        # Python < 3.13 registers attached segments with the resource tracker, which would
        # unlink the server's memory when this process exits.
        if name not in _OWN_SEGMENTS:
            with contextlib.suppress(Exception):
                resource_tracker.unregister(self._shm._name, "shared_memory")  # type: ignore[attr-defined]
        self._size = _slot_size(self.colour_shape, self.depth_shape)
        self.skipped = 0
        self.torn = 0

    def _newest_note(self, timeout_s: float) -> tuple[int, int] | None:
        r, _, _ = select.select([self._sock], [], [], timeout_s)
        if not r:
            return None
        latest: tuple[int, int] | None = None
        while True:  # drain: keep only the newest notification
            try:
                data = self._sock.recv(64, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if len(data) == NOTE.size:
                magic, slot, seq = NOTE.unpack(data)
                if magic == b"FRM1" and 0 <= slot < self.slots:
                    if latest is not None:
                        self.skipped += 1
                    latest = (slot, seq)
        return latest

    def _slot(self, slot: int, seq: int) -> tuple[Frame, Callable[[], bool]] | None:
        """Views of the slot's frame and a check that the slot still holds it."""
        base = slot * self._size
        buf = self._shm.buf
        assert buf is not None
        seq0, t, reg, valid = HEADER.unpack_from(buf, base)
        if seq0 != seq or not valid:
            self.torn += 1
            return None
        nc = int(np.prod(self.colour_shape))
        col = np.ndarray(self.colour_shape, np.uint8, buf, base + HEADER.size)
        dep = np.ndarray(self.depth_shape, np.uint16, buf, base + HEADER.size + nc)

        def intact() -> bool:
            seq1, _, _, valid1 = HEADER.unpack_from(buf, base)
            return bool(seq1 == seq and valid1)

        return Frame(float(t), int(seq), col, dep, bool(reg)), intact

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        note = self._newest_note(timeout_s)
        if note is None:
            return None
        got = self._slot(*note)
        if got is None:
            return None
        view, intact = got
        frame = Frame(view.t, view.seq, view.colour_bgr.copy(), view.depth_mm.copy(),
                      view.registered)
        if not intact():
            self.torn += 1
            return None
        return frame

    def read_view(self, timeout_s: float = 1.0) -> tuple[Frame, Callable[[], bool]] | None:
        """The newest frame WITHOUT a copy (its arrays are views of the shared memory) and
        ``intact()``, true while the server has not started to overwrite it: process the
        views, then keep the result only if ``intact()`` (a seqlock read: a 1080p colour copy
        costs milliseconds per frame, the detector reads a small window of it). The views must
        not outlive the call that processes them. None on timeout or a torn slot."""
        note = self._newest_note(timeout_s)
        return None if note is None else self._slot(*note)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._sock.sendto(UNSUB, self._server)
        with contextlib.suppress(OSError):
            self._sock.close()
        with contextlib.suppress(Exception):
            self._shm.close()
