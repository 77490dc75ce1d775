"""scripts/paint_dataset.py --seg: a seg2d checkpoint through the adapter into a painted store (tiny world).

The checkpoint is an untrained model saved with seg2d's own API: this checks the wiring (checkpoint loading,
image order, map contract, manifest), not segmentation quality.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from painting.store import PaintedStore
from scenes.synthetic import VAL_SPLIT, VERSION
from tests_common import load_script

REPO = Path(__file__).resolve().parents[2]


def test_seg_checkpoint_paints_a_store(tiny_world_root, tmp_path, capsys):
    torch = pytest.importorskip("torch")
    from seg2d.checkpoint import save_segmenter
    from seg2d.config import Seg2DConfig
    from seg2d.model import build_model
    torch.manual_seed(0)
    cfg = Seg2DConfig()
    ckpt = tmp_path / "seg.pt"
    save_segmenter(ckpt, build_model(cfg), cfg)
    out = tmp_path / "store"
    rc = load_script("paint_dataset").main(["--data", str(tiny_world_root), "--version", VERSION, "--split", VAL_SPLIT, "--seg", str(ckpt),
                         "--seg-input-scale", "0.25", "--seg-cross-class-iou", "0.6", "--seg-depth-gate", "2.5", "--seg-depth-gate-quantile", "0.25", "--seg-ground-height", "0.3", "--shard", "0/3", "--out", str(out),
                         "--quiet"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["painted"] == 1                     # shard 0 of 3: the first of the 3 val samples
    store = PaintedStore(out, split=VAL_SPLIT, nsweeps=10)
    assert len(store.tokens) == 1 and len(store.missing) == 2
    src = store.manifest["source"]
    assert src["kind"] == "seg2d" and len(src["checkpoint_sha256"]) == 64 and src["input_scale"] == 0.25
    assert src["cross_class_iou"] == 0.6  # the flag reaches the source, and the store's identity
    assert src["depth_gate_margin"] == 2.5 and src["depth_gate_quantile"] == 0.25  # likewise
    assert src["ground_height"] == 0.3  # likewise
    pts = store.load(store.tokens[0])
    seen = pts[:, 5:].sum(axis=1) > 0
    assert seen.mean() > 0.5
    np.testing.assert_allclose(pts[seen, 5:].sum(axis=1), 1.0, atol=1e-6)


@pytest.mark.parametrize("flag", ["--seg-depth-gate", "--seg-ground-height"])
def test_seg_negative_lidar_filter_is_a_clear_error(tiny_world_root, tmp_path, capsys, flag):
    rc = load_script("paint_dataset").main(["--data", str(tiny_world_root), "--version", VERSION, "--split", VAL_SPLIT,
                         "--seg", str(tmp_path / "any.pt"), flag, "-2", "--out", str(tmp_path / "s"),
                         "--quiet"])
    assert rc == 2 and flag in capsys.readouterr().err and not (tmp_path / "s").exists()


def test_seg_missing_checkpoint_is_a_clear_error(tiny_world_root, tmp_path, capsys):
    pytest.importorskip("torch")
    rc = load_script("paint_dataset").main(["--data", str(tiny_world_root), "--version", VERSION, "--split", VAL_SPLIT,
                         "--seg", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "s"), "--quiet"])
    assert rc == 2 and "checkpoint not found" in capsys.readouterr().err


def _tiny_checkpoint(tmp_path):
    """An untrained, small ResNet-10 segmenter at input.scale 0.25 that keeps every detection."""
    import torch
    from seg2d.checkpoint import save_segmenter
    from seg2d.config_io import load_config
    from seg2d.model import build_model

    torch.manual_seed(0)
    cfg = load_config(REPO / "configs" / "seg2d" / "boxinst.yaml",
                      ["backbone.kind=resnet", "backbone.norm=gn", "backbone.imagenet=false", "backbone.freeze_blocks=0",
                       "backbone.depth=10", "backbone.width=8", "fpn.channels=16",
                       "fcos.num_convs=1", "fcos.score_thresh=0.0", "input.scale=0.25"])
    ckpt = tmp_path / "seg.pt"
    save_segmenter(ckpt, build_model(cfg), cfg)
    return ckpt


def test_segmenter_paint_source_is_painting_s_score_source(tiny_world_root, tmp_path):
    """The library adapter (seg2d.paint_source) satisfies painting's protocol without importing painting."""
    pytest.importorskip("torch")
    from painting.job import paint_sample
    from painting.config import load_paint_config
    from painting.sources import ScoreSource
    from scenes import NuScenesReader
    from seg2d.paint_source import SegmenterPaintSource

    ckpt = _tiny_checkpoint(tmp_path)
    sample = NuScenesReader(tiny_world_root, VERSION, VAL_SPLIT, nsweeps=1)[0]
    every, confident = SegmenterPaintSource(ckpt), SegmenterPaintSource(ckpt, min_score=0.5)
    assert isinstance(every, ScoreSource)
    assert "min_score" not in every.describe() and confident.describe()["min_score"] == 0.5
    assert "cross_class_iou" not in every.describe()
    assert SegmenterPaintSource(ckpt, cross_class_iou=0.5).describe()["cross_class_iou"] == 0.5
    assert every.describe()["input_scale"] == 0.25
    maps = every.score_maps(sample)
    assert list(maps) == list(sample.cameras)
    for name, m in maps.items():  # at the model's input resolution (input.scale 0.25) by default
        h, w = sample.cameras[name].image.shape[:2]
        assert m.shape == (11, round(h * 0.25), round(w * 0.25)) and m.dtype == np.float32
    full = SegmenterPaintSource(ckpt, map_size="image").score_maps(sample)
    assert all(full[n].shape == (11, *sample.cameras[n].image.shape[:2]) for n in full)
    # fewer instances can only leave more background: the confident source's background is >= everywhere
    conf = confident.score_maps(sample)
    assert all((conf[n][0] >= maps[n][0] - 1e-6).all() for n in maps)
    painted = paint_sample(sample, every, load_paint_config())
    assert painted.shape == (len(sample.points), 16)


def test_seg_store_is_the_same_pipelined_and_sequential(tiny_world_root, tmp_path, capsys):
    """scripts/paint_dataset.py --seg: the reader thread decodes the images ahead (SegmenterPaintSource.prepare)
    and a writer thread writes behind; the store's bytes equal those of --no-pipeline."""
    pytest.importorskip("torch")
    ckpt = _tiny_checkpoint(tmp_path)
    trees = []
    for extra in (["--no-pipeline"], []):
        out = tmp_path / f"store{len(trees)}"
        rc = load_script("paint_dataset").main(["--data", str(tiny_world_root), "--version", VERSION, "--split", VAL_SPLIT,
                                                "--seg", str(ckpt), "--out", str(out), "--quiet", *extra])
        assert rc == 0 and json.loads(capsys.readouterr().out.strip().splitlines()[-1])["painted"] == 3
        trees.append({str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()})
    assert trees[0] == trees[1] and len(trees[0]) == 5     # .lock, manifest, 3 samples


def test_seg_inference_precision_overrides_the_checkpoint_s(tiny_world_root, tmp_path):
    """precision=bf16 runs the network under bf16 autocast for inference alone: the store records the dtype it
    ran, the maps keep painting's contract (float32, sum to 1), and they stay close to the fp32 maps; a bad
    value is an error before the checkpoint is loaded. Without it nothing changes (the store hashes of
    earlier runs stay valid)."""
    pytest.importorskip("torch")
    import torch
    from scenes import NuScenesReader
    from seg2d.paint_source import SegmenterPaintSource

    ckpt = _tiny_checkpoint(tmp_path)
    sample = NuScenesReader(tiny_world_root, VERSION, VAL_SPLIT, nsweeps=1)[0]
    fp32, bf16 = SegmenterPaintSource(ckpt), SegmenterPaintSource(ckpt, precision="bf16")
    assert "precision" not in fp32.describe() and bf16.describe()["precision"] == "bfloat16"
    assert bf16.seg.model.compute_dtype == torch.bfloat16 and fp32.seg.model.compute_dtype == torch.float32
    assert SegmenterPaintSource(ckpt, precision="fp32").describe()["precision"] == "float32"
    a, b = fp32.score_maps(sample), bf16.score_maps(sample)
    for name in a:
        assert b[name].dtype == np.float32 and b[name].shape == a[name].shape
        assert np.allclose(b[name].sum(axis=0), 1.0, atol=1e-5)
        assert np.abs(a[name] - b[name]).max() < 0.1      # bf16 keeps ~3 significant digits
        assert not np.array_equal(a[name], b[name])       # it did run in another precision
    with pytest.raises(ValueError, match="precision"):
        SegmenterPaintSource(ckpt, precision="fp16")
