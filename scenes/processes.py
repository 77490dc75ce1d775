"""Process lifetime: a child that must not outlive its parent."""
from __future__ import annotations

import ctypes
import os
import signal
import sys

__all__ = ["die_with_parent"]

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int | None = None) -> None:
    """Ask the kernel to SIGKILL this process when its parent exits (Linux; elsewhere a no-op).

    The request only covers a parent that exits after it is made. A spawned pool worker makes it once its
    interpreter is up, which can be after a SIGKILL of the parent; so, given the ``parent_pid`` that
    started this process, a process whose parent is already gone (re-parented to init or a subreaper)
    kills itself at once instead of working on as an orphan.

    Used as a ``preexec_fn`` by the experiment recipe (a killed recipe leaves no orphan training) and by
    every torchrun worker (torchrun starts its workers in their own session, so a SIGKILLed launcher would
    leave them training and writing the checkpoint a resumed run writes too)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        return
    if parent_pid is not None and os.getppid() != parent_pid:
        os.kill(os.getpid(), signal.SIGKILL)
