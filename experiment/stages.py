"""Resumable stages: each runs once per configuration and is skipped when its output already matches.

A stage's ``key`` is JSON-safe data naming everything its output depends on (configs, seeds, the keys of
the stages it reads). ``DONE.json`` in the stage folder records the key's hash when the stage finished;
a rerun with the same hash skips it, a different hash moves the old folder aside (``<folder>.old``) and
runs afresh, and an unfinished folder with the same hash is resumed (each tool resumes on its own:
training from its last checkpoint, painting and world generation sample by sample).
"""
from __future__ import annotations

import contextlib
import functools
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from experiment.provenance import now_iso
from scenes.processes import die_with_parent
from scenes.provenance import git_commit
from scenes.config import config_hash
from scenes.fileio import atomic_write_json, file_lock, read_json

DONE, STARTED = "DONE.json", "STARTED.json"


class StageFailed(RuntimeError):
    """A stage's command exited non-zero; the message names the stage and its log."""


@dataclass
class Stage:
    """``run(folder, resume)`` produces the stage's outputs in ``folder``; ``needs`` names the stages whose
    outputs it reads, ``cores`` how many cores its processes keep busy (experiment.schedule)."""

    name: str
    folder: Path
    key: Any
    run: Callable[[Path, bool], None]
    outputs: dict[str, str] = field(default_factory=dict)
    needs: tuple[str, ...] = ()
    cores: int = 1

    @property
    def key_hash(self) -> str:
        return config_hash(self.key)


def stage_done(stage: Stage) -> dict | None:
    path = stage.folder / DONE
    if path.is_file():
        rec = read_json(path, "stage record")
        if rec.get("key_hash") == stage.key_hash:
            return rec
    return None


def stage_lock(stage: Stage, log: Callable[[str], None] = print) -> contextlib.AbstractContextManager[None]:
    """Hold ``.<folder name>.lock`` beside the stage folder while the stage is checked and run.

    Two recipes on one run folder (a second terminal, a second preset's rows) would otherwise both resume
    a stage in progress and write the same checkpoints. The second waits for the first, then finds the
    stage done. The kernel drops the lock when its process dies, so a killed run leaves none behind.
    """
    stage.folder.parent.mkdir(parents=True, exist_ok=True)
    return file_lock(stage.folder.parent / f".{stage.folder.name}.lock",
                     on_wait=lambda: log(f"[wait] {stage.name}: another process is running it"))


def run_stage(stage: Stage, log: Callable[[str], None] = print) -> dict:
    """Run (or skip, or resume) one stage, alone among the processes sharing its folder (stage_lock);
    returns its DONE record."""
    with stage_lock(stage, log):
        return _run_stage(stage, log)


def _run_stage(stage: Stage, log: Callable[[str], None]) -> dict:
    rec = stage_done(stage)
    if rec is not None:
        log(f"[skip] {stage.name}: done ({rec['wall_s']:.0f} s at {rec['finished']})")
        return {**rec, "skipped": True}
    started = stage.folder / STARTED
    resume = False
    if stage.folder.exists():
        prior = read_json(started, "stage record") if started.is_file() else {}
        if prior.get("key_hash") == stage.key_hash:
            resume = True
        elif any(stage.folder.iterdir()):
            old = stage.folder.with_name(stage.folder.name + ".old")
            shutil.rmtree(old, ignore_errors=True)
            stage.folder.rename(old)
            log(f"[redo] {stage.name}: configuration changed; previous outputs kept in {old}")
    stage.folder.mkdir(parents=True, exist_ok=True)
    attempts = (read_json(started, "stage record").get("attempts", 0) if resume and started.is_file() else 0) + 1
    atomic_write_json(started, {"key_hash": stage.key_hash, "key": stage.key, "attempts": attempts, "started": now_iso()},
                      indent=2)
    log(f"[{'resume' if resume else 'run'}] {stage.name} (log: {stage.folder / 'log.txt'})")
    # The commit the stage runs at, read before it starts: its processes load the code as it is now, and a
    # report assembled later (or resumed across commits) can differ. A commit made meanwhile is noted too.
    git = git_commit().as_dict()
    t0 = time.perf_counter()
    stage.run(stage.folder, resume)
    rec = {"key_hash": stage.key_hash, "key": stage.key, "wall_s": round(time.perf_counter() - t0, 1),
           "attempts": attempts, "resumed": resume, "finished": now_iso(), "git": git,
           "outputs": stage.outputs}
    git_end = git_commit().as_dict()
    if git_end != git:
        rec["git_at_finish"] = git_end
    atomic_write_json(stage.folder / DONE, rec, indent=2)
    return {**rec, "skipped": False}


def run_command(cmd: Sequence[str], log_path: Path, stage: str, env: dict | None = None, echo: bool = True) -> None:
    """Run a tool, teeing its output to ``log_path`` and (``echo``) the terminal; raise StageFailed on failure.
    Stages running side by side do not echo: their progress bars would interleave."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    with open(log_path, "ab") as log:
        log.write(f"\n$ {' '.join(map(str, cmd))}\n".encode())
        proc = subprocess.Popen([str(c) for c in cmd], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=full_env,
                                preexec_fn=functools.partial(die_with_parent, os.getpid()))
        assert proc.stdout is not None
        for chunk in iter(lambda: proc.stdout.read1(4096), b""):
            log.write(chunk)
            log.flush()
            if echo:
                sys.stdout.buffer.write(chunk)
                sys.stdout.flush()
        rc = proc.wait()
    if rc != 0:
        raise StageFailed(f"stage {stage} failed (exit {rc}); see {log_path}")


def read_record(folder: Path) -> dict:
    return json.loads((folder / DONE).read_text())
