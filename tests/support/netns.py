"""A private loopback for each pytest-xdist worker, so tests that bind fixed ports (the
simulated vehicle's 14540 + N, Zenoh's 7447 ...) run side by side without meeting.

A worker moves its test thread into a new network namespace (``unshare(CLONE_NEWNET)``) before
it collects anything, and brings its ``lo`` up; every thread and child it starts later
inherits that namespace. Entering one needs CAP_SYS_ADMIN (root, as on CI): where it is refused
the suite runs in one process, as before.
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import socket
import struct
import subprocess

CLONE_NEWNET = 0x40000000
SIOCGIFFLAGS = 0x8913
SIOCSIFFLAGS = 0x8914
IFF_UP = 0x1


def available() -> bool:
    """Whether a child may enter a network namespace of its own (asked of a child, so this
    process stays where it is)."""
    try:
        done = subprocess.run(
            ["unshare", "--net", "true"], capture_output=True, timeout=10, check=False
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


def enter_private_loopback() -> None:
    """Move the calling thread into a new network namespace with its loopback up.

    Raises OSError (with the errno) when the kernel refuses."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.unshare(CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"unshare(CLONE_NEWNET): {os.strerror(err)}")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        req = struct.pack("16sH", b"lo", 0)
        flags = struct.unpack("16sH", fcntl.ioctl(s, SIOCGIFFLAGS, req)[:18])[1]
        fcntl.ioctl(s, SIOCSIFFLAGS, struct.pack("16sH", b"lo", flags | IFF_UP))
