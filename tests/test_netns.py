"""Each pytest-xdist worker's private loopback (tests/support/netns.py): a child that enters
one binds a port this process holds, talks to itself on it, and cannot reach this process."""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests.support import netns

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not netns.available(), reason="no network namespace here")

CHILD = textwrap.dedent(
    """
    import socket, sys
    from tests.support.netns import enter_private_loopback
    port = int(sys.argv[1])
    enter_private_loopback()
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", port))  # held by the parent, on the other loopback
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b.sendto(b"here", ("127.0.0.1", port))
    a.settimeout(5)
    print(a.recv(16).decode())
    b.sendto(b"to the parent", ("127.0.0.1", int(sys.argv[2])))
    """
)


def test_a_worker_binds_a_port_held_outside_and_reaches_only_its_own_loopback() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held, socket.socket(
        socket.AF_INET, socket.SOCK_DGRAM
    ) as listen:
        held.bind(("127.0.0.1", 0))
        listen.bind(("127.0.0.1", 0))
        listen.settimeout(1.0)
        done = subprocess.run(
            [sys.executable, "-c", CHILD, str(held.getsockname()[1]),
             str(listen.getsockname()[1])],
            capture_output=True, text=True, timeout=30, check=False, cwd=ROOT,
        )
        assert done.returncode == 0, done.stderr
        assert done.stdout.strip() == "here"
        with pytest.raises(TimeoutError):
            listen.recv(64)  # its datagram went to its own loopback, not to this one
