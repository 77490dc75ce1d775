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
