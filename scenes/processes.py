"""Process lifetime: a child that must not outlive its parent."""
from __future__ import annotations

import ctypes
import signal
import sys

__all__ = ["die_with_parent"]

_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Ask the kernel to SIGKILL this process when its parent exits (Linux; elsewhere a no-op).

    Used as a ``preexec_fn`` by the experiment recipe (a killed recipe leaves no orphan training) and by
    every torchrun worker (torchrun starts its workers in their own session, so a SIGKILLed launcher would
    leave them training and writing the checkpoint a resumed run writes too)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass
