"""Run the recipe's stages side by side on a few cores, each as soon as the stages it reads are done.

On 2 cores one training process per core moves more work than one process on both: spconv's CPU convs and
seg2d's small ops barely use a second thread (docs/BENCHMARKS.md, "Two cores for one training"). Many of
the recipe's stages are independent (the raw detector needs no segmenter; BoxInst and LWSIS train
apart), so ``jobs`` cores' worth of stages run at once. Each stage is started in recipe order among those
ready, and only when its ``cores`` fit beside the running ones (a stage needing more than ``jobs`` runs
alone). ``jobs=1`` is the plain sequential recipe.

A stage's result does not depend on what runs beside it: its threads are fixed by its own settings.
"""
from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from typing import Callable, Sequence

from experiment.stages import Stage


def _ready(stage: Stage, done: dict) -> bool:
    return all(n in done for n in stage.needs)


def run_stages(stages: Sequence[Stage], jobs: int, run_one: Callable[[Stage], dict]) -> dict[str, dict]:
    """``{stage name: run_one(stage)}`` for every stage, dependencies first. A failed stage stops new
    starts; the running ones finish (each is resumable), then the first failure is raised."""
    names = {s.name for s in stages}
    for s in stages:
        unknown = [n for n in s.needs if n not in names]
        if unknown:
            raise ValueError(f"stage {s.name!r} needs {unknown}, which the recipe does not run")
    if jobs <= 1:
        return {s.name: run_one(s) for s in stages}
    pending, done = list(stages), {}
    running: dict[Future, Stage] = {}
    failure: BaseException | None = None
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        while running or (pending and failure is None):
            busy = sum(min(s.cores, jobs) for s in running.values())
            ready = [s for s in pending if _ready(s, done)] if failure is None else []
            for stage in ready:
                width = min(stage.cores, jobs)
                if busy + width <= jobs:
                    pending.remove(stage)
                    running[pool.submit(run_one, stage)] = stage
                    busy += width
            if not running:   # nothing can start: a need that never finishes (a cycle)
                raise ValueError(f"stages {[s.name for s in pending]} wait on each other")
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for f in finished:
                stage = running.pop(f)
                if f.exception() is not None:
                    failure = failure or f.exception()
                else:
                    done[stage.name] = f.result()
    if failure is not None:
        raise failure
    return {s.name: done[s.name] for s in stages}


__all__ = ["run_stages"]
