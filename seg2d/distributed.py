"""torch.distributed plumbing for seg2d training: set-up under torchrun, rank queries, loss normalisers.

gloo on CPU, NCCL on CUDA. Every helper is the identity in a plain single process, so the same training
code runs with and without torchrun.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

__all__ = ["DistInfo", "barrier", "broadcast_object", "cleanup", "is_distributed", "reduce_mean", "setup"]


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def is_distributed() -> bool:
    return dist.is_available() and dist.is_initialized()


def setup(device: str = "cpu") -> DistInfo:
    """Join the torchrun process group when its environment is present; returns this process's place.

    Under torchrun (WORLD_SIZE > 1) this initialises gloo (CPU) or NCCL (CUDA) and, on CUDA, selects the
    local GPU. Without torchrun it does nothing.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if not is_distributed():
        backend = "nccl" if device.startswith("cuda") else "gloo"
        if device.startswith("cuda"):
            torch.cuda.set_device(local)
        dist.init_process_group(backend=backend)
    return DistInfo(rank, world, local)


def cleanup() -> None:
    if is_distributed():
        dist.destroy_process_group()


def barrier() -> None:
    if is_distributed():
        dist.barrier()


def broadcast_object(obj, src: int = 0):
    """``obj`` of rank ``src`` on every rank (identity without a process group)."""
    if not is_distributed():
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=src)
    return box[0]


def reduce_mean(value: torch.Tensor) -> torch.Tensor:
    """Mean over DDP workers (identity when not distributed).

    Loss normalisers (numbers of positives, proposals, labelled points, edges) go through this so that
    every worker divides by the same global count; DDP's gradient averaging then reproduces exactly the
    single-process gradient of the same global batch. Every rank must call it the same number of times.
    """
    if is_distributed():
        value = value.detach().clone()
        dist.all_reduce(value)
        value = value / dist.get_world_size()
    return value
