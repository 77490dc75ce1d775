"""Training: AdamW with a one-cycle schedule, gradient clipping, DDP, atomic per-epoch checkpoints, exact
resume, a tqdm bar and a JSONL scalar log.

Exact resume: the data of every step is a function of (seed, epoch, index) (see :mod:`det3d.dataset`),
the model has no random layers, and a checkpoint holds model, optimiser and scheduler states, so stopping
after epoch k and resuming gives bit-identical weights to an uninterrupted run on CPU with the same
intra-op thread count (float reductions are split by thread, so 1 and 2 threads round differently).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from det3d.config import DetectorConfig
from det3d.config import config_to_dict
from det3d.dataset import DetectionDataset, EpochBatchSampler
from det3d.model import CenterPoint
from det3d.structures import collate
from scenes.provenance import Commit, git_commit
from trainbase.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from trainbase.distributed import DistInfo, barrier, global_sum
from trainbase.resume import check_same_config, training_state, truncate_log

KIND = "det3d"
CHECKPOINT = "checkpoint.pt"
LOG = "log.jsonl"


@dataclass(frozen=True)
class FitResult:
    model: CenterPoint
    epochs_done: int
    steps: int
    finished: bool
    wall_s: float


def build_optimizer(model: torch.nn.Module, cfg: DetectorConfig, steps_per_epoch: int):
    tc = cfg.train
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr_max / tc.div_factor, betas=(tc.momentum[1], 0.99),
                            weight_decay=tc.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=tc.lr_max, total_steps=tc.epochs * steps_per_epoch, pct_start=tc.pct_start,
        div_factor=tc.div_factor, base_momentum=tc.momentum[0], max_momentum=tc.momentum[1])
    return opt, sched


def save_detector(path: Path, model: CenterPoint, cfg: DetectorConfig, epoch: int, step: int, commit: Commit,
                  extra: dict | None = None, opt: torch.optim.Optimizer | None = None, sched=None) -> None:
    """Atomic, in the shared schema (:mod:`trainbase.checkpoint`); optimiser and scheduler for resuming."""
    save_checkpoint(path, KIND, model, config_to_dict(cfg), step=step, epoch=epoch, optimizer=opt,
                    scheduler=sched, extra=extra, commit=commit)


def read_detector(path: str | Path, device: str = "cpu") -> Checkpoint:
    """A det3d checkpoint of any schema version; a file that is not one is a DataError naming it."""
    return load_checkpoint(path, KIND, device)


def fit(cfg: DetectorConfig, dataset: DetectionDataset, out_dir: str | Path, device: str = "cpu",
        dist_info: DistInfo = DistInfo(), resume: bool = False, stop_after_epoch: int | None = None,
        commit: Commit | None = None, on_epoch: Callable[[int, CenterPoint], None] | None = None) -> FitResult:
    """Train ``cfg.train.epochs`` epochs (or until ``stop_after_epoch``), checkpointing each epoch."""
    t0, c0 = time.perf_counter(), time.process_time()
    commit = commit or git_commit()
    out = Path(out_dir)
    tc = cfg.train
    torch.manual_seed(tc.seed)
    model = CenterPoint(cfg).to(device)
    sampler = EpochBatchSampler(len(dataset), tc.batch_size, tc.seed, dist_info.rank, dist_info.world_size)
    loader = torch.utils.data.DataLoader(dataset, batch_sampler=sampler, collate_fn=collate,
                                         num_workers=tc.num_workers, persistent_workers=tc.num_workers > 0,
                                         prefetch_factor=2 if tc.num_workers else None)
    opt, sched = build_optimizer(model, cfg, len(sampler))
    start_epoch, step = 0, 0
    ckpt_path = out / CHECKPOINT
    if resume and ckpt_path.is_file():
        saved = training_state(read_detector(ckpt_path, device), scheduler=True)
        check_same_config(saved.config, cfg, ckpt_path)
        model.load_state_dict(saved.model)
        opt.load_state_dict(saved.optimizer)
        sched.load_state_dict(saved.scheduler)
        start_epoch, step = int(saved.epoch or 0), saved.step
        if dist_info.is_main:
            truncate_log(out / LOG, "step", step)
    net = model
    if dist_info.world_size > 1:
        net = DistributedDataParallel(model, device_ids=[dist_info.local_rank] if device.startswith("cuda") else None)
    log = open(out / LOG, "a") if dist_info.is_main else None
    epoch = start_epoch
    try:
        for epoch in range(start_epoch, tc.epochs):
            if stop_after_epoch is not None and epoch >= stop_after_epoch:
                break
            sampler.set_epoch(epoch)
            model.train()
            bar = tqdm(loader, desc=f"det3d epoch {epoch + 1}/{tc.epochs}", disable=None if dist_info.is_main else True,
                       dynamic_ncols=True, leave=False)
            for batch in bar:
                batch = batch.to(device)
                preds = net(*batch.inputs)
                losses = model.head.loss(preds, batch.targets)
                opt.zero_grad(set_to_none=True)
                losses["loss"].backward()
                grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
                opt.step()
                sched.step()
                step += 1
                scalars = {k: float(global_sum(v.detach()).item()) / dist_info.world_size for k, v in losses.items()}
                if log is not None:
                    bar.set_postfix(loss=f"{scalars['loss']:.3f}")
                    if step % tc.log_every == 0 or step == 1:
                        log.write(json.dumps({"epoch": epoch, "step": step, "lr": sched.get_last_lr()[0],
                                              "grad_norm": float(grad_norm), **scalars}) + "\n")
                        log.flush()
            if dist_info.is_main:
                save_detector(ckpt_path, model, cfg, epoch + 1, step, commit,
                              {"seed": tc.seed, "world_size": dist_info.world_size}, opt, sched)
                log.write(json.dumps({"epoch": epoch, "step": step, "event": "epoch_end",
                                      "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}) + "\n")
                log.flush()
            barrier()
            if on_epoch is not None:
                on_epoch(epoch, model)
            epoch += 1
    finally:
        if log is not None:
            log.close()
    done = epoch if epoch <= tc.epochs else tc.epochs
    return FitResult(model=model, epochs_done=done, steps=step, finished=done >= tc.epochs,
                     wall_s=time.perf_counter() - t0)
