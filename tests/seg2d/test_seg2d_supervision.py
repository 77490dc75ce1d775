"""seg2d.supervision, the reference variants' one path from GT masks into training, checked against the
masks decoded and sampled here independently (the tiny world: 320x180 images, model input 160x90)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from scenes.masks import MaskIndex, masks_path
from seg2d.data import DataSource, collate
from seg2d.dataset import PreparedImages
from seg2d.mask_losses import gt_mask_cells
from seg2d.supervision import SupervisedImages, image_supervision, point_rng
from seg2d.train import train

from helpers_seg2d import tiny_train_config

VERSION = "v1.0-synthetic"


def _supervised(world, cache, variant: str, extra: tuple[str, ...] = ()) -> SupervisedImages:
    cfg = tiny_train_config(variant, extra)
    prepared = PreparedImages(DataSource(world, VERSION, "synthetic_train"), cfg, cache, progress=False)
    return SupervisedImages(prepared, cache, progress=False)


def _full_masks(world, item) -> np.ndarray:
    """[K, 180, 320] GT masks of the item's boxes, decoded here (zeros for a box without a mask)."""
    by_token = {m.ann_token: m.decode() for m in MaskIndex(masks_path(world, VERSION)).for_image(item.camera_token)}
    return np.stack([by_token.get(str(t), np.zeros((180, 320), bool)) for t in item.box_tokens])


def _expected_cells(full: np.ndarray, hm: int, wm: int) -> np.ndarray:
    """Scale 0.5 is an exact 2 x 2 area average; >= half covered, then pixels 4k + 2, zero-padded."""
    k = len(full)
    model = full.reshape(k, 90, 2, 160, 2).mean(axis=(2, 4)) >= 0.5
    cells = model[:, 2::4, 2::4]
    out = np.zeros((k, hm, wm), bool)
    out[:, : cells.shape[1], : cells.shape[2]] = cells
    return out


def _label_at(full: np.ndarray, coords: np.ndarray) -> np.ndarray:
    """Full-resolution mask at the pixel holding model point x: floor((x + 0.5) * 2)."""
    cols = np.floor((coords[..., 0].astype(np.float64) + 0.5) * 2).astype(int).clip(0, 319)
    rows = np.floor((coords[..., 1].astype(np.float64) + 0.5) * 2).astype(int).clip(0, 179)
    return full[np.arange(len(full))[:, None], rows, cols].astype(np.float32)


@pytest.fixture(scope="module")
def boxed_items(seg2d_tiny_world, tmp_path_factory):
    """(mask-supervised, point-supervised) images with boxes, from a private cache."""
    cache = tmp_path_factory.mktemp("gt_cache")
    masks, points = (_supervised(seg2d_tiny_world, cache, v) for v in ("condinst_full", "pointsup"))
    idx = [i for i in range(len(masks)) if len(masks.images[i].labels) >= 2]
    return masks, points, idx


def _with_full_masks(world, images, idx):
    """(supervised image, its boxes' full-resolution GT masks decoded here) for each index."""
    for i in idx:
        yield images[i], _full_masks(world, images[i])


def test_stride4_gt_masks_equal_the_masks_sampled_independently(seg2d_tiny_world, boxed_items):
    masks, _, idx = boxed_items
    with_mask = 0
    for item, full in _with_full_masks(seg2d_tiny_world, masks, idx):
        _, _, (t,) = collate([item])
        hm, wm = 96 // 4, 160 // 4  # the padded batch: 90 -> 96 rows
        got = gt_mask_cells(t.gt_masks, (hm, wm)).numpy().astype(bool)
        np.testing.assert_array_equal(got, _expected_cells(full, hm, wm))
        with_mask += int(full.any(axis=(1, 2)).sum())
        assert not got[~full.any(axis=(1, 2))].any()  # a box without a GT mask: all zero
        assert t.gt_point_coords is None  # condinst_full gets the masks only
    assert with_mask >= 20  # the tiny world has real masks to check


def test_point_labels_are_the_gt_mask_at_points_inside_the_boxes(seg2d_tiny_world, boxed_items):
    _, points, idx = boxed_items
    fg = 0
    for item, full in _with_full_masks(seg2d_tiny_world, points, idx):
        c, lab = item.gt.point_coords, item.gt.point_labels
        assert c.shape == (len(item.boxes), 10, 2) and item.gt.masks is None
        b = item.boxes[:, None]
        assert ((c[..., 0] >= b[..., 0]) & (c[..., 0] <= b[..., 2]) & (c[..., 1] >= b[..., 1])
                & (c[..., 1] <= b[..., 3])).all()
        np.testing.assert_array_equal(lab, _label_at(full, c))
        assert (lab[~full.any(axis=(1, 2))] == 0).all()  # no GT mask: all background
        fg += int(lab.sum())
    assert fg > 50


def test_flipped_supervision_is_the_supervision_of_the_flipped_mask(seg2d_tiny_world, boxed_items):
    masks, points, idx = boxed_items
    for i in idx[:6]:
        full = _full_masks(seg2d_tiny_world, masks[i])[:, :, ::-1]
        _, _, (t,) = collate([masks[i]], [True])
        np.testing.assert_array_equal(gt_mask_cells(t.gt_masks, (24, 40)).numpy().astype(bool),
                                      _expected_cells(full, 24, 40))
        flipped = points[i].flipped()
        np.testing.assert_array_equal(flipped.gt.point_labels, _label_at(full, flipped.gt.point_coords))
        _, _, (tp,) = collate([points[i]], [True])
        torch.testing.assert_close(tp.gt_point_coords, torch.from_numpy(flipped.gt.point_coords))


def test_points_are_a_function_of_seed_and_camera(seg2d_tiny_world, boxed_items, tmp_path):
    _, points, idx = boxed_items
    item = points.images[idx[0]]
    gt = MaskIndex(masks_path(seg2d_tiny_world, VERSION)).for_image(item.camera_token)

    def draw(seed, token=item.camera_token):
        return image_supervision(gt, item.box_tokens, item.boxes, item.image.shape[:2], 10, point_rng(seed, token))[0]

    a, b, other = draw(0), draw(0), draw(1)
    np.testing.assert_array_equal(a.point_coords, b.point_coords)
    np.testing.assert_array_equal(a.point_labels, b.point_labels)
    np.testing.assert_array_equal(a.point_coords, points[idx[0]].gt.point_coords)  # the cache holds the same
    assert not np.array_equal(a.point_coords, other.point_coords)
    assert not np.array_equal(a.point_coords, draw(0, "another camera").point_coords)
    # The point seed keys the cache; the loss weight does not.
    reseeded = _supervised(seg2d_tiny_world, tmp_path, "pointsup", ("gt.point_seed=1",))
    assert reseeded.folder != points.folder
    assert _supervised(seg2d_tiny_world, points.folder.parent, "pointsup", ("gt.point_weight=2",)).folder == points.folder


def test_weak_variants_are_refused(seg2d_tiny_world, tmp_path):
    cfg = tiny_train_config("lwsis")
    prepared = PreparedImages(DataSource(seg2d_tiny_world, VERSION, "synthetic_train"), cfg, tmp_path, progress=False)
    with pytest.raises(ValueError, match="must not read ground-truth masks"):
        SupervisedImages(prepared, tmp_path, progress=False)


EXPECTED = {
    "condinst_full": {"loss_mask"},
    "pointsup": {"loss_prj", "loss_gt_point"},
    "lwsis_pointsup": {"loss_prj", "loss_gt_point", "loss_point", "loss_gcr"},
}


@pytest.mark.parametrize("variant", sorted(EXPECTED))
def test_reference_variants_train_with_their_losses(seg2d_tiny_world, seg2d_label_cache, tmp_path, variant):
    cfg = tiny_train_config(variant, ("train.iterations=2",))
    final = train(cfg, DataSource(seg2d_tiny_world, VERSION, "synthetic_train"), tmp_path / "run",
                  cache_dir=seg2d_label_cache, progress=False)
    assert final.is_file()
    rows = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    losses = {k for k in rows[-1] if k.startswith("loss_")}
    assert losses == {"loss_fcos_cls", "loss_fcos_loc", "loss_fcos_ctr"} | EXPECTED[variant]
    assert all(np.isfinite(r[k]) for r in rows for k in losses)
    assert json.loads((tmp_path / "run" / "train_summary.json").read_text())["uses_gt_masks"] is True
