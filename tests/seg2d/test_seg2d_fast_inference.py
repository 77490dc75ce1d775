"""The inference fast paths compute what the training-side code computes: the grouped dynamic mask head,
the folded Lite0 trunk, the conv's own symmetric padding, the separable score-map interpolation, and the
score source's painting threshold."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from helpers_seg2d import tiny_model
from seg2d.dynamic_mask_head import DynamicMaskHead
from seg2d.efficientnet import EfficientNetLite0, SameConv2d, load_lite0_weights
from seg2d.inference import SegmenterScoreSource, _to_image_frame, _to_image_frame_separable, inference_copy, predict
from seg2d.layers import FrozenBatchNorm2d


@pytest.mark.parametrize("feat_stride,out_stride", [(4, 4), (8, 4)])
def test_grouped_mask_head_equals_the_per_instance_head(feat_stride, out_stride):
    g = torch.Generator().manual_seed(0)
    head = DynamicMaskHead(8, 8, 3, feat_stride=feat_stride, out_stride=out_stride)
    feats = torch.randn(3, 8, 12, 20, generator=g)
    p = 17
    im_inds = torch.randint(0, 3, (p,), generator=g)  # unsorted, one image may hold none
    im_inds[0] = 2
    locations = torch.rand(p, 2, generator=g) * 100
    levels = torch.randint(0, 3, (p,), generator=g)
    params = torch.randn(p, head.num_params, generator=g) * 0.5
    ref = head(feats, im_inds, locations, levels, params)
    fast = head.predict_logits(feats, im_inds, locations, levels, params)
    assert fast.shape == ref.shape
    torch.testing.assert_close(fast, ref, rtol=1e-5, atol=1e-5)
    empty = head.predict_logits(feats, im_inds[:0], locations[:0], levels[:0], params[:0])
    assert empty.shape == (0, *ref.shape[1:])


def test_same_conv_symmetric_padding_equals_explicit_padding():
    g = torch.Generator().manual_seed(1)
    for k, stride, hw in [(3, 1, (13, 17)), (5, 1, (12, 9)), (3, 2, (14, 15)), (5, 2, (13, 20))]:
        conv = SameConv2d(6, 6, k, stride, groups=6, bias=False)
        x = torch.randn(2, 6, *hw, generator=g)
        total = [max((-(-n // stride) - 1) * stride + k - n, 0) for n in hw[::-1]]
        pads = [v for t in total for v in (t // 2, t - t // 2)]
        ref = F.conv2d(F.pad(x, pads), conv.weight, None, stride, 0, 1, 6)
        torch.testing.assert_close(conv(x), ref, rtol=1e-6, atol=1e-6)


@pytest.fixture(scope="module")
def lite0() -> EfficientNetLite0:
    model = EfficientNetLite0(frozen_bn=True)
    load_lite0_weights(model)
    return model.eval()


def test_folded_lite0_computes_the_same_features_and_is_idempotent(lite0):
    x = torch.randn(2, 3, 96, 160, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        ref = lite0(x)
        folded = inference_copy_trunk(lite0)
        out = folded(x)
        assert not any(isinstance(m, FrozenBatchNorm2d) for m in folded._blocks.modules())
        for level in ("c2", "c3", "c4", "c5"):
            scale = ref[level].abs().max()
            torch.testing.assert_close(out[level] / scale, ref[level] / scale, rtol=0, atol=2e-5)
        again = folded.fold_batchnorm()(x)["c5"]
        torch.testing.assert_close(again, out["c5"], rtol=0, atol=0)
        # the ImageNet head still classifies the same way on top of the folded trunk
        assert torch.equal(folded.classify(x).argmax(1), lite0.classify(x).argmax(1))
    assert any(isinstance(m, FrozenBatchNorm2d) for m in lite0._blocks.modules())  # the original is untouched


def inference_copy_trunk(trunk: EfficientNetLite0) -> EfficientNetLite0:
    import copy

    return copy.deepcopy(trunk).fold_batchnorm()


def test_fold_refuses_trainable_batchnorm():
    with pytest.raises(ValueError, match="frozen_bn"):
        EfficientNetLite0(frozen_bn=False).fold_batchnorm()


def test_separable_interpolation_equals_grid_sample():
    g = torch.Generator().manual_seed(3)
    for cells, model_hw, out_hw in [((12, 20), (48, 80), (45, 80)), ((48, 80), (192, 320), (450, 800)),
                                    ((1, 5), (4, 20), (7, 9))]:
        maps = torch.rand(4, *cells, generator=g)
        ref = _to_image_frame(maps, 4, model_hw, out_hw)
        torch.testing.assert_close(_to_image_frame_separable(maps, 4, model_hw, out_hw), ref, rtol=0, atol=1e-5)


def test_inference_copy_predicts_like_the_model_and_leaves_it_alone():
    model = tiny_model("lwsis", ("fcos.score_thresh=0.0", "fcos.max_detections=20")).eval()
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (64, 96, 3), dtype=np.uint8) for _ in range(2)]
    fast = inference_copy(model)
    assert fast.guide_trunk is None and fast is not model
    for a, b in zip(predict(model, images), predict(fast, images)):
        torch.testing.assert_close(b.detections.scores, a.detections.scores)
        torch.testing.assert_close(b.mask_probs, a.mask_probs, rtol=1e-5, atol=1e-5)


def test_score_source_threshold_drops_faint_instances():
    model = tiny_model("lwsis", ("fcos.score_thresh=0.0", "fcos.max_detections=50"))
    rng = np.random.default_rng(1)
    images = [rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)]
    every = SegmenterScoreSource(model).instances(images)[0].scores
    cut = float(every.median())
    kept = SegmenterScoreSource(model, min_score=cut).instances(images)[0]
    assert 0 < len(kept.scores) < len(every) and bool((kept.scores >= cut).all())
    full = SegmenterScoreSource(model).instances(images)[0]
    torch.testing.assert_close(kept.scores, every[every >= cut])
    torch.testing.assert_close(kept.masks, full.masks[every >= cut])
    with pytest.raises(ValueError, match="min_score"):
        SegmenterScoreSource(model, min_score=1.5)


def test_score_source_cross_class_suppression_selects_from_the_full_prediction():
    from seg2d.fcos_postprocess import cross_class_keep

    model = tiny_model("lwsis", ("fcos.score_thresh=0.0", "fcos.max_detections=50"))
    images = [np.random.default_rng(2).integers(0, 256, (64, 96, 3), dtype=np.uint8)]
    raw = predict(model, images)[0]
    keep = cross_class_keep(raw.detections, 0.3)
    assert 0 < int(keep.sum()) < len(keep)  # the untrained model's overlapping boxes of other classes go
    got = predict(model, images, cross_class_iou=0.3)[0]
    torch.testing.assert_close(got.detections.scores, raw.detections.scores[keep])
    torch.testing.assert_close(got.mask_probs, raw.mask_probs[keep])
    kept = SegmenterScoreSource(model, cross_class_iou=0.3).instances(images)[0]
    torch.testing.assert_close(kept.scores, raw.detections.scores[keep])
    with pytest.raises(ValueError, match="cross_class_iou"):
        SegmenterScoreSource(model, cross_class_iou=0.0)


def test_model_resolution_maps_cover_the_image_like_the_full_maps():
    """map_size="model": maps at the model input's size that agree with the full-resolution maps where both
    sample the same point of the cell grid (the map pixel centres)."""
    from seg2d.score_source import check_score_maps

    model = tiny_model("lwsis", ("fcos.score_thresh=0.0", "fcos.max_detections=20"))
    rng = np.random.default_rng(2)
    images = [rng.integers(0, 256, (90, 160, 3), dtype=np.uint8)]
    full = SegmenterScoreSource(model, input_scale=0.5).score_maps(images)[0]
    small = SegmenterScoreSource(model, input_scale=0.5, map_size="model").score_maps(images)[0]
    assert small.shape == (11, 45, 80)
    check_score_maps(images, [small], full_resolution=False)
    with pytest.raises(ValueError, match="shape"):
        check_score_maps(images, [small])
    # model pixel (r, c) has its centre where image pixels 2r, 2r+1 meet: the mean of those full-res pixels'
    # bilinear values is the small map's value up to the curvature of bilinear interpolation across cells
    pooled = full.reshape(11, 45, 2, 80, 2).mean(axis=(2, 4))
    assert np.abs(pooled - small).max() < 0.05
    with pytest.raises(ValueError, match="map_size"):
        SegmenterScoreSource(model, map_size="half")


def test_trunk_stops_at_the_level_asked_for(lite0):
    x = torch.randn(1, 3, 64, 96, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        full, c3 = lite0(x), lite0(x, upto="c3")
    assert sorted(c3) == ["c2", "c3"]
    assert torch.equal(c3["c3"], full["c3"])
    with pytest.raises(ValueError, match="upto"):
        lite0(x, upto="p3")
