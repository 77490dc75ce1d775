"""Training of the LWSIS segmenter: one process, or torchrun DDP (gloo on CPU, NCCL on CUDA).

``train(cfg, data, out)`` writes into ``out``:

- ``checkpoint_last.pt`` every ``train.checkpoint_interval`` iterations (model + optimizer + iteration,
  atomic), which ``resume=True`` continues from to the same result as an uninterrupted run;
- ``log.jsonl``: one line of scalars (losses, learning rate, speed) every ``train.log_interval`` iterations;
- ``model_final.pt``: the trained model (what evaluation and painting load) and ``train_summary.json``;
- ``snapshots/model_<iteration>.pt`` every ``train.snapshot_interval`` iterations when set (learning curves);
- ``init_from.json`` when ``train.init_from`` names a checkpoint to start from (its path, sha256, step,
  variant and commit; also in every checkpoint's ``extra`` and in ``train_summary.json``).

The weak variants never read ground-truth masks: their images come from
:class:`seg2d.dataset.PreparedImages`. The Table-1 reference variants (``cfg.uses_gt_masks``) get their GT
supervision attached by :class:`seg2d.supervision.SupervisedImages`, the one path that reads the masks.
"""
from __future__ import annotations

import json
import math
import os
import platform
import time
from pathlib import Path

import torch
from tqdm import tqdm

from scenes.config import to_dict
from scenes.errors import DataError
from scenes.fileio import atomic_write_json, file_sha256
from trainbase import distributed
from trainbase.resume import check_same_config, training_state, truncate_log

from .checkpoint import InitRecord, init_from_checkpoint, read_segmenter, save_segmenter
from .config import Seg2DConfig
from .data import DataSource, collate
from .dataset import PreparedImages
from .model import build_model
from .precision import resolve_dtype
from .schedule import batch_plan, build_optimizer, lr_at, set_lr
from .supervision import SupervisedImages

__all__ = ["CHECKPOINT", "FINAL", "train"]

CHECKPOINT = "checkpoint_last.pt"
FINAL = "model_final.pt"


def train(
    cfg: Seg2DConfig,
    data: DataSource,
    out: str | Path,
    *,
    resume: bool = False,
    device: str = "cpu",
    cache_dir: str | Path | None = None,
    progress: bool = True,
    max_steps: int | None = None,
) -> Path:
    """Train ``cfg`` on ``data`` into folder ``out``; returns the path of ``model_final.pt``.

    Args:
        resume: continue from ``out/checkpoint_last.pt`` when present (same config required).
        device: "cpu" or "cuda" (under torchrun each rank takes its LOCAL_RANK GPU).
        cache_dir: where prepared training images are cached (default ``$LIDARPAINT_CACHE/seg2d``).
        max_steps: stop after this many iterations of this call, right after writing a checkpoint (for
            wall-time-limited job slots; rerun with ``resume=True``). Returns the checkpoint path then.
    """
    out = Path(out)
    info = distributed.setup(device)
    try:
        return _train(cfg, data, out, info, resume, distributed.training_device(device, info), cache_dir, progress,
                      max_steps)
    finally:
        distributed.cleanup()


def _train(cfg, data, out, info, resume, dev, cache_dir, progress, max_steps) -> Path:
    tc = cfg.train
    final, ckpt, log_path = out / FINAL, out / CHECKPOINT, out / "log.jsonl"
    if resume and final.is_file():
        return final
    if not resume and ckpt.is_file():
        raise FileExistsError(f"{ckpt} exists: pass --resume to continue it, or use a new --out")
    if tc.init_from is not None and not (resume and ckpt.is_file()) and not Path(tc.init_from).is_file():
        raise DataError(tc.init_from, "train.init_from", "seg2d checkpoint not found")  # before minutes of preparation
    out.mkdir(parents=True, exist_ok=True)
    images = PreparedImages(data, cfg, cache_dir, progress=progress, dist_info=info)
    if cfg.uses_gt_masks:  # reference rows only: the weak variants must never reach the masks file
        images = SupervisedImages(images, cache_dir, progress=progress, dist_info=info)
    torch.manual_seed(tc.seed)
    model = build_model(cfg).to(dev)
    model.set_compute(resolve_dtype(cfg.compute.precision, dev), cfg.compute.channels_last)
    optimizer = build_optimizer(model, tc)
    start, init = 0, None
    if resume and ckpt.is_file():
        saved = read_segmenter(ckpt, dev)
        check_same_config(saved.config, cfg, ckpt)
        model.load_state_dict(saved.model)
        optimizer.load_state_dict(training_state(saved).optimizer)
        start = saved.step
        init = _resumed_init(saved.extra.get("init_from"), tc.init_from, ckpt)
    elif tc.init_from is not None:
        init = init_from_checkpoint(model, tc.init_from, dev)  # model only: the optimizer and schedule start afresh
    extra = {"variant": cfg.variant, **({"init_from": init.as_dict()} if init is not None else {})}
    if info.is_main:
        atomic_write_json(out / "config.json", to_dict(cfg), indent=1)
        if init is not None:
            atomic_write_json(out / "init_from.json", init.as_dict(), indent=1)
        truncate_log(log_path, "iteration", start)
    distributed.barrier()
    net = model
    if info.world_size > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[dev.index] if dev.type == "cuda" else None)
    model.train()
    stop = tc.iterations if max_steps is None else min(tc.iterations, start + max_steps)
    bar = tqdm(total=tc.iterations, initial=start, desc=f"seg2d {cfg.variant}", dynamic_ncols=True,
               disable=not (progress and info.is_main))
    t_start, t_last, last_it = time.perf_counter(), time.perf_counter(), start
    log = open(log_path, "a") if info.is_main else None
    try:
        for it in range(start, stop):
            lr = lr_at(tc, it)
            set_lr(optimizer, lr)
            plan = batch_plan(tc.seed, it + tc.data_offset, len(images), tc.batch_size, tc.hflip_prob, info.rank,
                              info.world_size)
            batch, sizes, targets = collate([images[i] for i in plan.indices], plan.flips)
            losses = net(batch.to(dev), sizes, [t.to(dev) for t in targets], iteration=it, generator=plan.generators)
            total = sum(losses.values())
            optimizer.zero_grad(set_to_none=True)
            total.backward()
            if tc.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
            optimizer.step()
            done = it + 1
            if done % tc.log_interval == 0 or done == stop:
                scalars = {k: v.detach() for k, v in losses.items()}
                scalars["loss"] = total.detach()
                names = sorted(scalars)
                # Reduced on the training device (NCCL reduces CUDA tensors only), then read on the host.
                values = distributed.reduce_mean(torch.stack([scalars[k] for k in names]).float()).cpu()
                now = time.perf_counter()
                row = {"iteration": done, "lr": lr, **{k: float(v) for k, v in zip(names, values)},
                       "images_per_s": (done - last_it) * tc.batch_size / max(now - t_last, 1e-9)}
                t_last, last_it = now, done
                if not math.isfinite(row["loss"]):
                    raise FloatingPointError(f"non-finite loss at iteration {done}: {row}")
                if log is not None:
                    log.write(json.dumps(row) + "\n")
                    log.flush()
                bar.set_postfix(loss=f"{row['loss']:.3f}", lr=f"{lr:.2e}")
            bar.update(1)
            if done % tc.checkpoint_interval == 0 or done == stop:
                if info.is_main:
                    save_segmenter(ckpt, model, cfg, extra, optimizer, done)
                distributed.barrier()
            if tc.snapshot_interval and done % tc.snapshot_interval == 0 and info.is_main:
                save_segmenter(out / "snapshots" / f"model_{done:06d}.pt", model, cfg, extra, iteration=done)
    finally:
        bar.close()
        if log is not None:
            log.close()
    wall = time.perf_counter() - t_start
    if stop < tc.iterations:
        return ckpt
    if info.is_main:
        save_segmenter(final, model, cfg, extra, iteration=tc.iterations)
        atomic_write_json(out / "train_summary.json", {
            "variant": cfg.variant, "uses_gt_masks": cfg.uses_gt_masks, "seed": tc.seed, "iterations": tc.iterations, "resumed_from": start,
            "wall_s_this_call": round(wall, 1), "images_per_s": round((stop - start) * tc.batch_size / max(wall, 1e-9), 3),
            "train_images": len(images), "train_boxes": images.num_boxes, "world_size": info.world_size,
            "device": str(dev), "compute_dtype": str(model.compute_dtype).removeprefix("torch."),
            "torch_threads": torch.get_num_threads(), "host": platform.node(),
            "cpu_count": os.cpu_count(), "data": to_dict(data),
            "init_from": None if init is None else init.as_dict()}, indent=1)
    distributed.barrier()
    return final


def _resumed_init(recorded: dict | None, init_from: str | None, ckpt: Path) -> InitRecord | None:
    """The start record a resumed run carries on. Resuming needs nothing from the source file (the weights are
    in the checkpoint), but a source that now holds other weights means the run's start was replaced (say, a
    retrained box stage): continuing would mix two starts under one record, so that is refused."""
    if init_from is None:
        return None
    if recorded is None:
        raise DataError(ckpt, "extra.init_from", "missing: this checkpoint was not started from train.init_from")
    record = InitRecord(**recorded)
    if Path(record.path).is_file() and file_sha256(record.path) != record.sha256:
        raise DataError(record.path, "sha256", f"changed since {ckpt.parent} started from it (was {record.sha256[:12]}"
                                               f"...): use a new --out to start from the new weights")
    return record
