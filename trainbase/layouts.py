"""Time one training step under the ways a few CPU cores can be spent on it: one process with T torch
threads, or W gloo DDP processes with one thread each (what ``torchrun --nproc_per_node W`` runs).

A *builder* is a picklable callable ``builder(rank, world) -> step`` (a module-level function, or a
``functools.partial`` of one: the DDP layouts build it in spawned processes). It builds the model (wrapped
in DDP when ``world > 1``), the optimizer and the data inside, so every layout starts from the same
weights; ``step(k)`` runs training step k on this rank's share of global batch k. Used by
``scripts/bench_det3d_ddp.py`` and ``scripts/bench_seg2d_ddp.py``.
"""
from __future__ import annotations

import os
import socket
import time
from typing import Callable

import numpy as np
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from scenes.fileio import atomic_write_json

__all__ = ["Builder", "compare_layouts", "print_report", "time_ddp", "time_single"]

Builder = Callable[[int, int], Callable[[int], None]]


def _timed(step: Callable[[int], None], steps: int) -> float:
    """Seconds per step over ``steps`` steps after one untimed warm-up step (first calls build caches)."""
    step(0)
    if dist.is_initialized():
        dist.barrier()
    t0 = time.perf_counter()
    for k in range(1, steps + 1):
        step(k)
    if dist.is_initialized():
        dist.barrier()          # the slowest rank sets the pace of a synchronous step
    return (time.perf_counter() - t0) / steps


def time_single(builder: Builder, steps: int, threads: int) -> float:
    """Seconds per global step in this process with ``threads`` intra-op threads."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return _timed(builder(0, 1), steps)
    finally:
        torch.set_num_threads(before)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ddp_worker(rank: int, world: int, port: int, builder: Builder, steps: int, result) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    try:
        seconds = _timed(builder(rank, world), steps)
        if rank == 0:
            result.put(seconds)
    finally:
        dist.destroy_process_group()


def time_ddp(builder: Builder, steps: int, world: int = 2) -> float:
    """Seconds per global step with ``world`` spawned gloo processes of one thread each."""
    result = mp.get_context("spawn").SimpleQueue()
    mp.start_processes(_ddp_worker, args=(world, _free_port(), builder, steps, result), nprocs=world, join=True,
                       start_method="spawn")
    return result.get()


def compare_layouts(builder: Builder, steps: int, rounds: int, batch_size: int,
                    log: Callable[[str], None] = print) -> dict:
    """``1x1``, ``1x2`` and ``2x1`` (processes x threads), alternating for ``rounds`` rounds so that each
    meets the same machine state; medians, samples/s of the global batch, the ratio to ``1x1``, and the load
    average before and after (the numbers mean something only on an otherwise idle machine)."""
    if batch_size % 2:
        raise SystemExit(f"train.batch_size {batch_size} is not divisible by 2 processes")
    load0 = os.getloadavg()
    layouts = {"1x1": lambda: time_single(builder, steps, 1), "1x2": lambda: time_single(builder, steps, 2),
               "2x1": lambda: time_ddp(builder, steps, 2)}
    runs: dict[str, list[float]] = {name: [] for name in layouts}
    for r in range(rounds):
        for name, fn in layouts.items():
            runs[name].append(fn())
            log(f"round {r + 1} {name}: {runs[name][-1]:.3f} s/step")
    med = {name: float(np.median(v)) for name, v in runs.items()}
    return {"s_per_step": runs, "median_s_per_step": med,
            "samples_per_s": {name: batch_size / v for name, v in med.items()},
            "speedup_vs_1x1": {name: med["1x1"] / v for name, v in med.items()},
            "load_average_start": load0, "load_average_end": os.getloadavg(), "cpu_count": os.cpu_count()}


def print_report(out: dict, json_path: str | None = None) -> None:
    """One line per field, and the same as JSON at ``json_path`` when given."""
    for k, v in out.items():
        print(f"{k:22s} {v}")
    if json_path:
        atomic_write_json(json_path, out, indent=1)
