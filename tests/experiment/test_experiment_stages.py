"""experiment.stages: a finished stage records its key, attempts and the commit it ran at; a rerun skips it."""
from __future__ import annotations

import json

from scenes.provenance import Commit, git_commit
from experiment.run import _short_commit
from experiment.stages import Stage, run_stage


def test_a_stage_records_its_commit_and_is_skipped_when_rerun(tmp_path):
    calls = []

    def run(folder, resume):
        calls.append(resume)
        (folder / "out.txt").write_text("x")

    stage = Stage("toy", tmp_path / "toy", {"a": 1}, run)
    first = run_stage(stage, log=lambda _: None)
    done = json.loads((tmp_path / "toy" / "DONE.json").read_text())
    assert done["git"] == git_commit().as_dict() and done["attempts"] == 1 and not first["skipped"]
    again = run_stage(stage, log=lambda _: None)
    assert again["skipped"] and calls == [False]
    # a changed key reruns the stage and keeps the old outputs beside it
    changed = run_stage(Stage("toy", tmp_path / "toy", {"a": 2}, run), log=lambda _: None)
    assert not changed["skipped"] and (tmp_path / "toy.old" / "out.txt").is_file()


def test_a_stage_records_the_commit_it_started_at_and_a_commit_made_meanwhile(tmp_path, monkeypatch):
    import experiment.stages as stages
    states = iter([Commit("a" * 40, True), Commit("b" * 40, False)])
    monkeypatch.setattr(stages, "git_commit", lambda: next(states))
    rec = run_stage(Stage("toy", tmp_path / "toy", {"a": 1}, lambda folder, resume: None), log=lambda _: None)
    assert rec["git"] == {"commit": "a" * 40, "dirty": True}
    assert rec["git_at_finish"] == {"commit": "b" * 40, "dirty": False}
    assert _short_commit(rec["git"], rec["git_at_finish"]) == "`aaaaaaaaaaaa` +dirty (at finish `bbbbbbbbbbbb`)"


def test_short_commit_marks_dirty_and_missing_records():
    assert _short_commit({"commit": "0123456789abcdef", "dirty": True}) == "`0123456789ab` +dirty"
    assert _short_commit({"commit": "0123456789abcdef", "dirty": False}) == "`0123456789ab`"
    assert _short_commit(None) == "not recorded"


def test_folder_bytes_counts_files_once_and_not_through_links(tmp_path):
    from experiment.provenance import folder_bytes
    (tmp_path / "a" / "b").mkdir(parents=True)
    (tmp_path / "a" / "x.bin").write_bytes(b"0" * 10)
    (tmp_path / "a" / "b" / "y.bin").write_bytes(b"0" * 20)
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "big.bin").write_bytes(b"0" * 1000)
    (tmp_path / "a" / "link").symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    assert folder_bytes(tmp_path / "a") == 30   # the linked folder is not walked
    assert folder_bytes(tmp_path / "missing") == 0


HOLDER = """
import sys, time
from pathlib import Path
from experiment.stages import Stage, run_stage

def run(folder, resume):
    print("running", flush=True)
    time.sleep(2.0)
    (folder / "out.txt").write_text("first")

run_stage(Stage("toy", Path(sys.argv[1]), {"a": 1}, run), log=lambda _: None)
"""


def test_a_second_process_waits_for_a_stage_in_progress_then_skips_it(tmp_path):
    """Two recipes on one run folder: the second does not resume the stage the first is running."""
    import os
    import subprocess
    import sys
    folder = tmp_path / "toy"
    first = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder)], stdout=subprocess.PIPE, text=True,
                             env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert first.stdout.readline().strip() == "running"
    logs, calls = [], []
    rec = run_stage(Stage("toy", folder, {"a": 1}, lambda f, resume: calls.append(resume)), log=logs.append)
    assert first.wait() == 0
    assert logs[0] == "[wait] toy: another process is running it" and logs[1].startswith("[skip] toy")
    assert rec["skipped"] and calls == [] and (folder / "out.txt").read_text() == "first"
    # the lock went with its holder: a later run takes it at once
    again = []
    run_stage(Stage("toy", folder, {"a": 1}, lambda f, resume: None), log=again.append)
    assert again[0].startswith("[skip] toy")
