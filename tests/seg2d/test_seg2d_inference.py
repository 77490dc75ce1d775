"""Inference: the score-map rule, the score maps painting gets (seg2d.score_source contract), checkpoints."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from helpers_seg2d import scene, tiny_config, tiny_model
from seg2d.fcos_postprocess import Detections
from seg2d.inference import SegmenterScoreSource, combine_scores, predict, raw_to_outputs
from seg2d.model import RawPrediction
from seg2d.score_source import NUM_SCORE_CHANNELS, check_score_maps


def _raw(probs, scores, classes, image_size=(8, 8)):
    n = len(scores)
    det = Detections(torch.zeros(n, 4), torch.tensor(scores), torch.tensor(classes), torch.zeros(n, 2),
                     torch.zeros(n, dtype=torch.long), torch.zeros(n, 169))
    return RawPrediction(det, torch.tensor(probs), image_size, 4)


def test_score_rule_on_overlapping_instances():
    # a 2 x 2 stride-4 map (8 x 8 pixels), constant per cell: cells (0,0) (0,1) (1,0) (1,1)
    car_a = [[1.0, 1.0], [0.0, 0.0]]
    car_b = [[1.0, 0.0], [1.0, 0.0]]
    ped = [[0.0, 1.0], [0.0, 0.0]]
    raw = _raw([car_a, car_b, ped], [0.6, 0.9, 0.7], [0, 0, 5])
    m = combine_scores(raw, 10, (8, 8))
    assert m.shape == (11, 8, 8)
    torch.testing.assert_close(m.sum(0), torch.ones(8, 8))
    at = lambda r, c: m[:, 4 * r + 2, 4 * c + 2]  # the pixel each cell sits on
    # (0,0): two cars overlap -> the more confident one speaks, no double counting: car 0.9, bg 0.1
    torch.testing.assert_close(at(0, 0)[[0, 1]], torch.tensor([0.1, 0.9]))
    # (0,1): car 0.6 and pedestrian 0.7 -> F = 1.3 > 1: shared in proportion, no background
    torch.testing.assert_close(at(0, 1)[[0, 1, 6]], torch.tensor([0.0, 0.6 / 1.3, 0.7 / 1.3]))
    # (1,0): car_b alone
    torch.testing.assert_close(at(1, 0)[[0, 1]], torch.tensor([0.1, 0.9]))
    # (1,1): nothing -> background
    assert at(1, 1)[0].item() == pytest.approx(1.0)


def test_per_class_max_equals_scatter_reduce_exactly():
    """combine_scores takes the per-class max by segments; it must equal the scatter_reduce_ form bit for bit."""
    g = torch.Generator().manual_seed(0)
    n, h, w = 150, 12, 20
    probs = torch.rand(n, h, w, generator=g)
    probs[::7] = 0.0                                   # some all-zero masks
    scores = torch.rand(n, generator=g)
    classes = torch.randint(0, 10, (n,), generator=g)
    classes[classes == 3] = 4                          # a class with no instance
    raw = _raw(probs.numpy(), scores.tolist(), classes.tolist(), image_size=(4 * h, 4 * w))
    vals = scores[:, None] * probs.reshape(n, -1)
    per_class = torch.zeros(10, h * w).scatter_reduce_(0, classes[:, None].expand_as(vals), vals, reduce="amax",
                                                       include_self=True)
    # the rest of the rule, as combine_scores applies it after the per-class max
    from seg2d.inference import _to_image_frame_separable
    per_class = _to_image_frame_separable(per_class.reshape(10, h, w), 4, (4 * h, 4 * w), (4 * h, 4 * w)).clamp(0, 1)
    fg = per_class.sum(dim=0, keepdim=True)
    denom = fg.clamp(min=1.0)
    want = torch.cat(((1.0 - fg).clamp(min=0.0) / denom, per_class / denom))
    got = combine_scores(raw, 10, (4 * h, 4 * w))
    assert torch.equal(got, want) and (got[3 + 1] == 0).all()   # channel 0 is the background


def test_no_instances_means_all_background():
    raw = _raw(np.zeros((0, 2, 2), np.float32), [], [])
    m = combine_scores(raw, 10, (8, 8))
    assert torch.equal(m[0], torch.ones(8, 8)) and m[1:].abs().max() == 0


def _accepting_model():
    # score_thresh 0 lets the untrained model return instances, so the rule runs on real masks
    return tiny_model("lwsis", ("fcos.score_thresh=0.0", "fcos.max_detections=20"))


def test_score_source_contract_on_images_of_different_sizes():
    src = SegmenterScoreSource(_accepting_model(), input_scale=1.0, batch_size=2)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (90, 120, 3), dtype=np.uint8), rng.integers(0, 256, (64, 70, 3), dtype=np.uint8),
              rng.integers(0, 256, (50, 40, 3), dtype=np.uint8)]
    maps = src.score_maps(images)
    check_score_maps(images, maps)
    assert [m.shape for m in maps] == [(NUM_SCORE_CHANNELS, 90, 120), (11, 64, 70), (11, 50, 40)]
    assert maps[0][1:].max() > 0  # the instances did paint something
    # a downscaled model input still yields maps at the images' own resolution
    half = SegmenterScoreSource(src.model, input_scale=0.5).score_maps(images[:1])
    check_score_maps(images[:1], half)


def test_instances_are_returned_in_the_image_frame():
    model = _accepting_model()
    images, _, _, _ = scene()
    raws = predict(model, images[:1], input_scale=0.5)
    inst = raw_to_outputs(raws[0], images[0].shape[:2])
    n = len(inst.scores)
    assert 0 < n <= 20
    assert inst.masks.shape == (n, 96, 128) and inst.binary_masks().dtype == torch.bool
    assert (inst.boxes[:, 2] <= 128).all() and (inst.boxes[:, 3] <= 96).all()
    assert (inst.scores[:-1] >= inst.scores[1:]).all()


def test_check_score_maps_rejects_broken_maps():
    im = [np.zeros((4, 5, 3), np.uint8)]
    good = np.zeros((11, 4, 5), np.float32)
    good[0] = 1
    check_score_maps(im, [good])
    with pytest.raises(ValueError):
        check_score_maps(im, [good * 0.5])
    with pytest.raises(ValueError):
        check_score_maps(im, [good.astype(np.float16)])
    with pytest.raises(ValueError):
        check_score_maps(im, [good[:, :3]])


def test_the_protocol_module_does_not_import_torch():
    code = "import sys, seg2d.score_source; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_checkpoint_round_trip(tmp_path):
    from seg2d.checkpoint import load_segmenter, save_segmenter

    model = _accepting_model()
    cfg = tiny_config("lwsis", ("fcos.score_thresh=0.0", "fcos.max_detections=20"))
    save_segmenter(tmp_path / "seg.pt", model, cfg, {"iteration": 3})
    payload = torch.load(tmp_path / "seg.pt", weights_only=True)
    assert payload["config"]["variant"] == "lwsis" and payload["extra"] == {"iteration": 3}
    assert len(payload["git_commit"]) == 40 or payload["git_commit"] == "unknown"
    loaded, cfg2 = load_segmenter(tmp_path / "seg.pt")
    assert cfg2 == cfg
    images, _, _, _ = scene()
    # by default a checkpoint runs at the input scale it was trained at
    restored = SegmenterScoreSource.from_checkpoint(tmp_path / "seg.pt")
    assert restored.input_scale == cfg.input.scale != 1.0
    a = SegmenterScoreSource(model, input_scale=cfg.input.scale).score_maps(images[:1])[0]
    np.testing.assert_array_equal(a, restored.score_maps(images[:1])[0])
    assert SegmenterScoreSource.from_checkpoint(tmp_path / "seg.pt", input_scale=1.0).input_scale == 1.0
