"""Stages side by side (experiment.schedule): needs first, cores never oversubscribed, a failure stops new
starts but lets the running stages finish; and the recipe's stages declare what they read."""
from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from experiment.config import load_experiment
from experiment.recipe import Recipe
from experiment.schedule import run_stages
from experiment.stages import Stage


def _stage(name, needs=(), cores=1):
    return Stage(name, Path("/nonexistent") / name, {}, lambda f, r: None, needs=tuple(needs), cores=cores)


class Clock:
    """run_one for fake stages: sleeps, and records each stage's start and end and the cores in use."""

    def __init__(self, seconds=0.05, fail=(), durations=None):
        self.seconds, self.fail, self.durations = seconds, set(fail), durations or {}
        self.spans, self.busy, self.peak = {}, 0, 0
        self.lock = threading.Lock()

    def __call__(self, stage):
        with self.lock:
            self.busy += stage.cores
            self.peak = max(self.peak, self.busy)
        start = time.perf_counter()
        time.sleep(self.durations.get(stage.name, self.seconds))
        with self.lock:
            self.busy -= stage.cores
            self.spans[stage.name] = (start, time.perf_counter())
        if stage.name in self.fail:
            raise RuntimeError(f"{stage.name} failed")
        return {"name": stage.name}


def _overlap(a, b):
    return a[0] < b[1] and b[0] < a[1]


def test_needs_run_first_and_independent_stages_overlap():
    stages = [_stage("data", cores=2), _stage("seg a", ["data"]), _stage("det raw", ["data"]),
              _stage("paint a", ["data", "seg a"]), _stage("det a", ["data", "paint a"])]
    clock = Clock()
    records = run_stages(stages, 2, clock)
    assert list(records) == [s.name for s in stages] and records["det a"] == {"name": "det a"}
    s = clock.spans
    for st in stages:
        for need in st.needs:
            assert s[need][1] <= s[st.name][0], f"{st.name} started before {need} finished"
    assert _overlap(s["seg a"], s["det raw"]), "the raw detector needs no segmenter: it runs beside it"
    assert clock.peak <= 2


def test_a_stage_wider_than_the_free_cores_waits_and_one_wider_than_all_runs_alone():
    stages = [_stage("a"), _stage("wide", cores=2), _stage("b"), _stage("huge", cores=8)]
    clock = Clock()
    run_stages(stages, 2, clock)
    s = clock.spans
    assert not _overlap(s["wide"], s["a"]) and not _overlap(s["wide"], s["b"])
    assert not any(_overlap(s["huge"], s[n]) for n in ("a", "wide", "b")), "capped at jobs: it runs alone"


def test_one_job_is_the_sequential_recipe():
    stages = [_stage("x"), _stage("y"), _stage("z", ["x"])]
    clock = Clock(0.01)
    assert list(run_stages(stages, 1, clock)) == ["x", "y", "z"]
    s = clock.spans
    assert s["x"][1] <= s["y"][0] and s["y"][1] <= s["z"][0] and clock.peak == 1


def test_a_failure_stops_new_starts_lets_running_stages_finish_and_is_raised():
    stages = [_stage("bad"), _stage("slow"), _stage("after bad", ["bad"]), _stage("later")]
    # "slow" outlasts "bad" by far, so the failure is seen before a core frees for "later" even on a
    # loaded machine (with equal durations "slow" could finish first and "later" start legitimately)
    clock = Clock(fail={"bad"}, durations={"bad": 0.02, "slow": 0.5})
    with pytest.raises(RuntimeError, match="bad failed"):
        run_stages(stages, 2, clock)
    assert "slow" in clock.spans, "the stage running beside the failure finished"
    assert "after bad" not in clock.spans and "later" not in clock.spans


def test_needs_outside_the_recipe_and_cycles_are_refused():
    with pytest.raises(ValueError, match="needs"):
        run_stages([_stage("a", ["ghost"])], 2, Clock(0))
    with pytest.raises(ValueError, match="wait on each other"):
        run_stages([_stage("a", ["b"]), _stage("b", ["a"])], 2, Clock(0))


def test_the_benchmark_recipe_declares_what_each_stage_reads(tmp_path):
    cfg = load_experiment("configs/experiment/benchmark.yaml")
    stages = {s.name: s for s in Recipe(cfg, tmp_path).stages()}
    assert stages["data"].needs == () and stages["data"].cores == cfg.data.world_workers
    assert stages["seg2d lwsis seed 1"].needs == ("data",)
    assert stages["paint lwsis_s1"].needs == ("data", "seg2d lwsis seed 1")
    assert stages["paint oracle"].needs == ("data",)
    # mask AP is the report's alone: painting does not wait for it, and the evaluations start last
    assert stages["seg2d eval lwsis seed 1"].needs == ("seg2d lwsis seed 1",)
    assert stages["seg2d eval lwsis seed 1"].cores == 1
    assert stages["seg2d eval lwsis seed 1"].folder == stages["seg2d lwsis seed 1"].folder / "eval"
    order = list(stages)
    evals = [n for n in order if n.startswith("seg2d eval")]
    assert len(evals) == 4 and order[-4:] == evals
    assert not any(n.startswith("seg2d eval") for s in stages.values() for n in s.needs if s.name not in evals)
    assert stages["det3d raw seed 0"].needs == ("data",) and stages["det3d raw seed 0"].cores == 1
    ddp = {s.name: s for s in Recipe(load_experiment("configs/experiment/benchmark.yaml", ["det3d.processes=2"]),
                                     tmp_path).stages()}
    assert cfg.jobs == 2 and ddp["det3d raw seed 0"].cores == 2
    assert stages["det3d boxinst seed 1"].needs == ("data", "paint boxinst_s1")
    # the seeds share the raw and oracle GT databases: the second seed waits for the first to build it
    assert stages["det3d raw seed 1"].needs == ("data", "det3d raw seed 0")
    assert stages["det3d oracle seed 1"].needs == ("data", "paint oracle", "det3d oracle seed 0")


def test_side_by_side_stages_pin_their_threads_and_keep_their_keys(tmp_path, monkeypatch):
    import experiment.recipe as recipe_mod
    calls = []
    monkeypatch.setattr(recipe_mod, "run_command", lambda cmd, log, stage, env=None, echo=True:
                        calls.append((list(map(str, cmd)), env, echo)))
    serial = load_experiment("configs/experiment/quick.yaml", ["jobs=1", "det3d.processes=2"])
    wide = load_experiment("configs/experiment/quick.yaml", ["jobs=2", "det3d.processes=1"])
    one = load_experiment("configs/experiment/quick.yaml", ["jobs=1", "det3d.processes=1"])
    stage = {s.name: s for s in Recipe(wide, tmp_path).stages()}["det3d raw seed 0"]
    stage.run(tmp_path, False)
    cmd, env, echo = calls[-1]
    assert env == {"OMP_NUM_THREADS": "1"} and not echo and cmd[cmd.index("--threads") + 1] == "1"
    keys = lambda c: [s.key_hash for s in Recipe(c, tmp_path).stages()]  # noqa: E731
    assert keys(wide) == keys(one), "running side by side is not part of any stage's key"
    assert keys(serial) != keys(one), "2 detector processes are (float rounding)"
