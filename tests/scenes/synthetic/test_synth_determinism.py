"""Same config + seed -> the same bytes (any worker count, after a kill and a rerun); other seeds differ."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from scenes.synthetic.job import part_path
from scenes.synthetic.world import build_world

REPO = Path(__file__).resolve().parents[3]
TINY = REPO / "configs" / "world" / "tiny.yaml"


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _assert_same_tree(a: Path, b: Path) -> None:
    fa, fb = _files(a), _files(b)
    assert sorted(fa) == sorted(fb)
    differ = [k for k in fa if fa[k] != fb[k]]
    assert not differ, differ[:5]


def test_killed_run_resumes_to_the_same_bytes_with_two_workers(tiny_world, tiny_cfg, tmp_path):
    """SIGKILL a run in its first scene, rerun it with 2 worker processes: the tree equals the
    uninterrupted single-process one (resume, atomic writes and worker invariance in one go)."""
    out = tmp_path / "killed"
    cmd = [sys.executable, str(REPO / "scripts" / "make_synthetic.py"), "--config", str(TINY), "--seed", "0",
           "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    parts = [part_path(out, tiny_cfg, i) for i in range(tiny_cfg.num_scenes)]
    deadline = time.time() + 120
    sweeps = out / "sweeps" / "LIDAR_TOP"
    while proc.poll() is None and time.time() < deadline and (not sweeps.is_dir() or len(os.listdir(sweeps)) < 12):
        time.sleep(0.02)  # mid first scene now
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "v1.0-synthetic" / "scene.json").exists(), "the run finished before the kill"
    assert not any(p.is_file() for p in parts)
    subprocess.run(cmd + ["--workers", "2"], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _assert_same_tree(tiny_world[0], out)


def test_other_seed_other_world(tiny_cfg):
    a, b = build_world(tiny_cfg, 0, 0), build_world(tiny_cfg, 1, 0)
    assert len(a.objects) != len(b.objects) or not np.allclose(
        [o.traj.xy[0] for o in a.objects], [o.traj.xy[0] for o in b.objects])
    assert not np.allclose(a.layout.roads[0].pts[-1], b.layout.roads[0].pts[-1])
    c = build_world(tiny_cfg, 0, 0)
    np.testing.assert_array_equal(a.layout.roads[0].pts, c.layout.roads[0].pts)
    np.testing.assert_array_equal(np.concatenate([o.model.vertices for o in a.objects]),
                                  np.concatenate([o.model.vertices for o in c.objects]))
