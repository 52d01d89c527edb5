"""Child processes that never outlive their parent.

Every process an ``offboard`` command starts (the simulated vehicle of ``offboard demo``, the
fleet's workers, the process pools of ``tune`` and ``tables``) is started here, so that however
the parent dies (SIGTERM, SIGINT, SIGKILL, a crash) its children die with it:

- Linux: the child asks the kernel for ``PR_SET_PDEATHSIG`` (``prctl``) before it runs anything,
  so it receives ``SIGTERM`` the moment its parent exits; if the parent is already gone by then
  (it died between ``fork`` and ``prctl``) the child exits at once. The signal is inherited by
  nothing: every level of a tree (command -> fleet worker -> vehicle) sets its own, so a tree
  unwinds level by level.
- Elsewhere: no such call exists; the children run in the parent's process group, so a Ctrl-C
  or a ``kill`` of the group still reaches them.

One kernel detail shapes the API: the death signal fires when the *thread* that started the
child exits, not the process. Start children from a thread that lives as long as they should
(the main thread, or a pool's own management thread).

This module is plain standard library, usable from every layer (tune's pools included).
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import ctypes.util
import multiprocessing as mp
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["die_with_parent", "popen", "process_pool"]

PR_SET_PDEATHSIG = 1
DEATH_SIGNAL = signal.SIGTERM  # lets a child stop its own children and flush its files

_libc: Any = None
if sys.platform.startswith("linux"):
    try:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:  # pragma: no cover - every Linux has a libc
        _libc = None


def die_with_parent(parent_pid: int, sig: int = DEATH_SIGNAL) -> bool:
    """In a child: receive ``sig`` when the parent exits; exit now if ``parent_pid`` is no
    longer the parent (it died before this call). True when the kernel took the request."""
    ok = False
    if _libc is not None:
        ok = _libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    if os.getppid() != parent_pid:
        os._exit(128 + int(sig))
    return ok


def popen(cmd: Sequence[str], **kwargs: Any) -> subprocess.Popen[Any]:
    """``subprocess.Popen(cmd, **kwargs)`` whose process dies with this one (see module doc).
    Call it from the thread that outlives the child (normally the main thread)."""
    if "preexec_fn" in kwargs:
        raise TypeError("children.popen sets preexec_fn itself")
    parent = os.getpid()

    def _setup() -> None:  # in the child, between fork and exec: nothing runs before it
        die_with_parent(parent)

    return subprocess.Popen(list(cmd), preexec_fn=_setup, **kwargs)


def _pool_init(parent: int, init: Callable[..., None] | None, args: tuple[Any, ...]) -> None:
    die_with_parent(parent)
    if init is not None:
        init(*args)


def process_pool(
    max_workers: int,
    initializer: Callable[..., None] | None = None,
    initargs: tuple[Any, ...] = (),
) -> cf.ProcessPoolExecutor:
    """A ``spawn`` process pool whose workers die with this process."""
    return cf.ProcessPoolExecutor(
        max_workers=max_workers,
        mp_context=mp.get_context("spawn"),
        initializer=_pool_init,
        initargs=(os.getpid(), initializer, initargs),
    )
