"""No child of an ``offboard`` command outlives it, however it dies (real processes, real signals).

Each test starts the real command, waits until its children exist, kills the command with a
signal and checks that every process it had started is gone shortly after (the acceptance
bound: 3 s).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from offboard import children

ROOT = Path(__file__).resolve().parents[1]
GONE_WITHIN_S = 3.0


def _ppid_map() -> dict[int, int]:
    out: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat", encoding="ascii", errors="replace") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            out[int(d)] = int(fields[1])
    return out


def descendants(pid: int) -> set[int]:
    ppid = _ppid_map()
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {c for c, p in ppid.items() if p in frontier} - found
        found |= frontier
    return found


def alive(pids: set[int]) -> set[int]:
    live = _ppid_map()
    return {p for p in pids if p in live}


def cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def wait_for(cond, timeout_s: float, what: str):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _kill_and_check(proc: subprocess.Popen[bytes], kids: set[int], sig: int) -> None:
    os.kill(proc.pid, sig)
    proc.wait(timeout=30)
    t0 = time.monotonic()
    while alive(kids) and time.monotonic() - t0 < GONE_WITHIN_S:
        time.sleep(0.05)
    left = alive(kids)
    for p in left:  # do not leave them behind for the next test
        os.kill(p, signal.SIGKILL)
    assert not left, f"orphans after {signal.Signals(sig).name}: " + "; ".join(
        cmdline(p) for p in left
    )


def _start(*args: str, tmp: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "offboard.app.cli", *args],
        cwd=tmp,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL],
                         ids=lambda s: signal.Signals(s).name)
def test_demo_vehicle_dies_with_demo(tmp_path: Path, sig: int) -> None:
    proc = _start("demo", "--no-plot", "--json", "--out", str(tmp_path / "out"), tmp=tmp_path)
    try:
        kids = wait_for(
            lambda: {p for p in descendants(proc.pid) if "sim_vehicle" in cmdline(p)},
            120.0,
            "the simulated vehicle",
        )
        kids |= descendants(proc.pid)
        _kill_and_check(proc, kids, sig)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.slow
def test_fleet_tree_dies_with_demo(tmp_path: Path) -> None:
    """Two levels: demo -> fleet worker -> vehicle; SIGKILL of the top unwinds both."""
    proc = _start("demo", "--vehicles", "2", "--no-plot", "--json", "--out",
                  str(tmp_path / "out"), tmp=tmp_path)
    try:
        kids = wait_for(
            lambda: (
                s if len(s := {p for p in descendants(proc.pid) if "sim_vehicle" in cmdline(p)})
                == 2 else set()
            ),
            180.0,
            "two simulated vehicles",
        )
        kids |= descendants(proc.pid)
        _kill_and_check(proc, kids, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


POOL_SCRIPT = """
import sys, time
from offboard import children
pool = children.process_pool(2)
futs = [pool.submit(time.sleep, 600) for _ in range(2)]
time.sleep(0.5)
print("ready", flush=True)
time.sleep(600)
"""

POPEN_SCRIPT = """
import subprocess, sys, time
from offboard import children
c = children.popen([sys.executable, "-c", "import time; time.sleep(600)"])
print("ready", flush=True)
time.sleep(600)
"""


@pytest.mark.parametrize("script", [POOL_SCRIPT, POPEN_SCRIPT], ids=["pool", "popen"])
def test_helper_children_die_on_sigkill(script: str) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == b"ready"
        want = 2 if script is POOL_SCRIPT else 1
        kids = wait_for(
            lambda: (
                s if len(s := {p for p in descendants(proc.pid) if "resource_tracker"
                               not in cmdline(p)}) >= want else set()
            ),
            60.0,
            "the children",
        )
        kids |= descendants(proc.pid)
        _kill_and_check(proc, kids, signal.SIGKILL)  # type: ignore[arg-type]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_die_with_parent_exits_when_parent_already_gone() -> None:
    """The race between fork and prctl: a child whose parent died first exits at once."""
    code = (
        "import os, sys\n"
        "from offboard import children\n"
        "children.die_with_parent(os.getppid() + 1_000_000)\n"
        "sys.exit(0)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(ROOT)},
                       timeout=60)
    assert r.returncode == 128 + children.DEATH_SIGNAL


def test_popen_refuses_a_preexec_fn() -> None:
    with pytest.raises(TypeError):
        children.popen(["true"], preexec_fn=lambda: None)
