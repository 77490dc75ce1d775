"""A killed world generator takes its worker processes with it: none finishes a scene afterwards."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scenes.synthetic.job import part_path
from tests_common import child_pids, pid_alive

REPO = Path(__file__).resolve().parents[3]
TINY = REPO / "configs" / "world" / "tiny.yaml"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG and /proc are Linux-only")
def test_pool_workers_die_with_a_sigkilled_generator(tiny_cfg, tmp_path):
    """SIGKILL only the generator (as a killed recipe's die_with_parent does) while its two workers are
    mid-scene. Without the workers' own parent-death signal they would finish their scenes and write
    their parts beside the run that resumes."""
    out = tmp_path / "world"
    cmd = [sys.executable, str(REPO / "scripts" / "make_synthetic.py"), "--config", str(TINY), "--seed", "0",
           "--out", str(out), "--quiet", "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    parts = [part_path(out, tiny_cfg, i) for i in range(tiny_cfg.num_scenes)]
    sweeps = out / "sweeps" / "LIDAR_TOP"
    deadline = time.time() + 120
    try:
        while proc.poll() is None and time.time() < deadline and (not sweeps.is_dir() or not os.listdir(sweeps)):
            time.sleep(0.02)  # both workers are inside their first scene now
        workers = child_pids(proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert not any(p.is_file() for p in parts), "a scene finished before the kill"
        assert len(workers) >= 2, workers            # the pool's two workers (and multiprocessing's tracker)
        deadline = time.time() + 30
        while any(pid_alive(w) for w in workers) and time.time() < deadline:
            time.sleep(0.05)
        assert not any(pid_alive(w) for w in workers)
        assert not any(p.is_file() for p in parts), "a worker finished its scene after the generator was killed"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
