"""torch.distributed plumbing for every trainer: set-up under torchrun, rank queries, collectives.

gloo on CPU, NCCL on CUDA. Every helper is the identity in a plain single process, so the same training
code runs with and without torchrun.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TypeVar

import torch
import torch.distributed as dist

from scenes.config import ConfigError
from scenes.processes import die_with_parent

__all__ = ["DistInfo", "barrier", "broadcast_object", "cleanup", "differentiable_sum", "global_sum", "is_distributed",
           "reduce_mean", "setup", "training_device", "world_size"]

T = TypeVar("T")


@dataclass(frozen=True)
class DistInfo:
    """This process's place in the process group (the defaults: a plain single process)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def is_distributed() -> bool:
    return dist.is_available() and dist.is_initialized()


def world_size() -> int:
    return dist.get_world_size() if is_distributed() else 1


def setup(device: str = "cpu") -> DistInfo:
    """Join the torchrun process group when its environment is present; returns this process's place.

    ``device`` "cuda" on a machine whose torch sees no GPU is a ConfigError naming ``--device``.

    Under torchrun (WORLD_SIZE > 1) this selects the local GPU on CUDA first (NCCL binds each rank to the
    current device, so without it every rank would share GPU 0), then initialises NCCL or gloo. Without
    torchrun it does nothing.
    """
    cuda = device.startswith("cuda")
    if cuda:
        _require_cuda()
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    die_with_parent()     # the torchrun agent; it starts workers in their own session
    if not is_distributed():
        if cuda:
            torch.cuda.set_device(local)
        dist.init_process_group("nccl" if cuda else "gloo", rank=rank, world_size=world)
    return DistInfo(rank, world, local)


def training_device(device: str, info: DistInfo) -> torch.device:
    """The torch device of this rank: ``cuda`` becomes the rank's LOCAL_RANK GPU; a missing GPU is a
    ConfigError naming ``--device`` rather than a CUDA error deep inside the first step."""
    if device.startswith("cuda"):
        _require_cuda()
        return torch.device("cuda", info.local_rank)
    return torch.device(device)


def _require_cuda() -> None:
    if not torch.cuda.is_available():
        raise ConfigError("--device", "cuda was asked for but torch sees no CUDA device "
                                      "(is this the CPU build of torch?)")


def cleanup() -> None:
    if is_distributed():
        dist.destroy_process_group()


def barrier() -> None:
    if is_distributed():
        dist.barrier()


def broadcast_object(obj: T, src: int = 0) -> T:
    """``obj`` of rank ``src`` on every rank (identity without a process group)."""
    if not is_distributed():
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=src)
    return box[0]


def global_sum(t: torch.Tensor) -> torch.Tensor:
    """Sum of a (non-differentiable) tensor over all processes; identity when not distributed."""
    if not is_distributed():
        return t
    t = t.detach().clone()
    dist.all_reduce(t)
    return t


class _SumOverRanks(torch.autograd.Function):
    """out = sum over ranks of x; every rank's out depends on every rank's x, so d loss / d x on a rank is
    the sum over ranks of d loss / d out: the backward is the same all-reduce."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        out = x.clone()
        dist.all_reduce(out)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        grad = grad.clone()
        dist.all_reduce(grad)
        return grad


def differentiable_sum(t: torch.Tensor) -> torch.Tensor:
    """Sum of ``t`` over all processes, with the gradient flowing back to every rank (identity when not
    distributed). Ours rather than ``torch.distributed.nn.functional.all_reduce``, which torch 2.13
    deprecates in favour of a private module."""
    if not is_distributed():
        return t
    return _SumOverRanks.apply(t)


def reduce_mean(value: torch.Tensor) -> torch.Tensor:
    """Mean over DDP workers (identity when not distributed).

    Loss normalisers (numbers of positives, proposals, labelled points, edges) go through this so that
    every worker divides by the same global count; DDP's gradient averaging then reproduces exactly the
    single-process gradient of the same global batch. Every rank must call it the same number of times.
    """
    if not is_distributed():
        return value
    return global_sum(value) / dist.get_world_size()
