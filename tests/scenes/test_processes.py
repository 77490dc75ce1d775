"""scenes.processes.die_with_parent: a child started with it does not outlive a SIGKILLed parent."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from tests_common import pid_alive

ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}


def _kill_parent_and_wait_for(parent: subprocess.Popen, child: int, timeout: float) -> bool:
    """SIGKILL ``parent``; whether ``child`` is gone within ``timeout`` seconds."""
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + timeout
    while pid_alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    return not pid_alive(child)

PARENT = """
import subprocess, sys, time
from scenes.processes import die_with_parent
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], preexec_fn=die_with_parent)
print(child.pid, flush=True)
time.sleep(60)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux-only")
def test_child_dies_when_its_parent_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True, env=ENV)
    child = int(parent.stdout.readline())
    assert pid_alive(child)
    assert _kill_parent_and_wait_for(parent, child, 10)


LATE_CHILD = """
import os, sys, time
parent = os.getppid()
print(os.getpid(), flush=True)
while os.getppid() == parent:   # the parent is killed before this child asks to die with it
    time.sleep(0.01)
from scenes.processes import die_with_parent
die_with_parent(parent)
open(sys.argv[1], "w").close()
"""

LATE_PARENT = """
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", sys.argv[1], sys.argv[2]])
time.sleep(60)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux-only")
def test_a_child_that_asks_after_its_parent_died_kills_itself(tmp_path):
    """The race a spawned pool worker runs: its parent is SIGKILLed while the worker's interpreter still
    starts, before its initializer asks for the parent-death signal. Given the parent's pid it must not
    go on as an orphan (the marker it would write after the call stays absent)."""
    marker = tmp_path / "orphan_worked"
    parent = subprocess.Popen([sys.executable, "-c", LATE_PARENT, LATE_CHILD, str(marker)], env=ENV,
                              stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())  # the child has noted its parent's pid
    assert _kill_parent_and_wait_for(parent, child, 20)
    assert not marker.exists()


def test_a_child_whose_parent_lives_goes_on():
    """The same call with the live parent's pid returns normally (the check does not kill every caller)."""
    code = "import os; from scenes.processes import die_with_parent; die_with_parent(os.getppid()); print('ok')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=ENV)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
