"""trainbase.layouts: the three process x thread layouts really run, with the DDP ranks on their shares."""
from __future__ import annotations

import functools
import json
from pathlib import Path

import torch

from trainbase.layouts import compare_layouts


def _builder(folder: str, rank: int, world: int):
    """A linear model on fixed data; records which (world, rank, threads) built it and the grads it saw."""
    torch.manual_seed(0)
    model = torch.nn.Linear(4, 1)
    net = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    x = torch.arange(16.0).reshape(4, 4)[rank::world]          # this rank's share of the global batch

    def step(k: int) -> None:
        model.zero_grad()
        net(x).sum().backward()
        grad = model.weight.grad.flatten().tolist()
        Path(folder, f"w{world}_r{rank}_t{torch.get_num_threads()}").write_text(json.dumps(grad))
    return step


def test_compare_layouts_runs_each_layout_and_ddp_averages_the_ranks(tmp_path):
    lines = []
    out = compare_layouts(functools.partial(_builder, str(tmp_path)), steps=2, rounds=1, batch_size=4,
                          log=lines.append)
    assert set(out["median_s_per_step"]) == {"1x1", "1x2", "2x1"}
    assert all(v > 0 for v in out["median_s_per_step"].values())
    assert out["speedup_vs_1x1"]["1x1"] == 1.0
    assert len(lines) == 3
    made = {p.name for p in tmp_path.iterdir()}
    assert made == {"w1_r0_t1", "w1_r0_t2", "w2_r0_t1", "w2_r1_t1"}
    # DDP averages the two ranks' gradients: rows 0, 2 and rows 1, 3 of the batch, each summed, then halved
    full = json.loads((tmp_path / "w1_r0_t1").read_text())
    for rank in (0, 1):
        ddp = json.loads((tmp_path / f"w2_r{rank}_t1").read_text())
        assert ddp == [g / 2 for g in full]
