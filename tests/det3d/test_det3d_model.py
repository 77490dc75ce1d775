"""The network on CPU: spconv shims (backward, eval mode), raw vs painted input, shapes, configs."""
from pathlib import Path

import numpy as np
import pytest
import spconv.pytorch as spconv
import torch

from det3d import spconv_compat
from det3d.config import ConfigError, config_from_dict, config_to_dict, load_detector_config
from det3d.dataset import input_config
from det3d.model import CenterPoint
from det3d.structures import DetExample, collate
from det3d.targets import encode_targets
from det3d.voxelize import voxelize
from det3d_testlib import SMALL_CFG, box_cloud, paint_by_boxes
from scenes.errors import DataError
from scenes.layout import PAINTED_DIMS, RAW_DIMS
from scenes.structures import Boxes3D

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "det3d"


def _batch(cfg, painted: bool, n: int = 2):
    rng = np.random.default_rng(0)
    exs = []
    for _ in range(n):
        boxes = Boxes3D.create(np.c_[rng.uniform(-30, 30, (6, 2)), np.zeros(6)], [[1.9, 4.5, 1.6]] * 6,
                               rng.uniform(-3, 3, 6), rng.integers(0, 10, 6))
        pts = box_cloud(boxes, rng)
        if painted:
            pts = paint_by_boxes(pts, boxes)
        v = voxelize(pts, cfg.voxel.point_range, cfg.voxel.voxel_size, 8, 10000)
        exs.append(DetExample("t", v, encode_targets(boxes, cfg), boxes, np.eye(4), len(pts)))
    return collate(exs)


@pytest.mark.parametrize("channels", [5, 16])
def test_train_step_and_eval_on_cpu(channels):
    assert spconv_compat.install_cpu_shims() == (not torch.cuda.is_available())
    cfg = config_from_dict({**SMALL_CFG, "points": {"channels": channels, "nsweeps": 1},
                            "backbone": {**SMALL_CFG["backbone"], "residual": True}})
    torch.manual_seed(0)
    model = CenterPoint(cfg)
    batch = _batch(cfg, painted=channels == 16)
    assert batch.features.shape[1] == channels
    losses = model.loss(batch)
    losses["loss"].backward()               # needs shim 1 (no CUDA stream on a CPU-only torch)
    grads = [p.grad for p in model.encoder.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert sum(float(g.abs().sum()) for g in grads) > 0
    model.eval()                              # needs shim 2 (bias-free sparse convs in eval mode)
    preds = model(batch.features, batch.coords, batch.batch_size)
    assert len(preds) == 6 and preds[0].heatmap.shape == (2, 1, *cfg.bev_shape)
    assert preds[1].heatmap.shape[1] == 2 and all(p.regression.shape[1] == 10 for p in preds)
    # the heatmap prior: an untrained head predicts ~sigmoid(-2.19) = 0.1 everywhere
    fresh = CenterPoint(cfg).eval()
    hm = torch.sigmoid(fresh(batch.features, batch.coords, batch.batch_size)[0].heatmap)
    assert abs(float(hm.mean()) - 0.1) < 0.05
    convs = [m for m in model.encoder.modules() if isinstance(m, spconv.conv.SparseConvolution)]
    assert convs and all(m.bias is None for m in convs)


def test_separate_branch_head_matches_config():
    cfg = config_from_dict({**SMALL_CFG, "head": {"share_channels": 16, "head_channels": 8, "head_convs": 2}})
    model = CenterPoint(cfg)
    batch = _batch(cfg, painted=False, n=1)
    preds = model(batch.features, batch.coords, 1)
    assert [p.heatmap.shape[1] for p in preds] == [1, 2, 2, 1, 2, 2]
    assert float(model.head.tasks[0].heatmap[-1].bias[0]) == pytest.approx(-2.19)


def test_shipped_configs_parse_and_raw_painted_differ_only_in_points():
    """One YAML per world takes its channels from the input; the older painted copies differ only in stating
    them, and resolve to the same config as the per-world YAML does on painted input."""
    for name in ("synthetic", "nuscenes"):
        world = load_detector_config(CONFIGS / f"{name}_raw.yaml")
        assert world.points.channels is None
        raw = config_to_dict(input_config(world, None))
        painted = config_to_dict(load_detector_config(CONFIGS / f"{name}_painted.yaml"))
        assert raw["points"]["channels"] == RAW_DIMS and painted["points"]["channels"] == PAINTED_DIMS
        diff = {k for k in raw if raw[k] != painted[k]}
        assert diff == {"name", "points"}, diff
        assert {k for k in raw["points"] if raw["points"][k] != painted["points"][k]} == {"channels"}
    assert load_detector_config(CONFIGS / "synthetic_tiny.yaml").points.channels is None


def test_nuscenes_config_has_the_paper_settings():
    cfg = load_detector_config(CONFIGS / "nuscenes_raw.yaml")
    assert cfg.voxel.point_range == (-54.0, -54.0, -5.0, 54.0, 54.0, 3.0)
    assert cfg.voxel.voxel_size == (0.075, 0.075, 0.2) and cfg.voxel.max_points_per_voxel == 10
    assert cfg.points.nsweeps == 10 and cfg.backbone.channels == (16, 32, 64, 128) and cfg.out_stride == 8
    assert cfg.bev_shape == (180, 180) and cfg.neck.out_channels == 512
    assert cfg.head.code_weights[8:] == (0.2, 0.2) and cfg.head.reg_weight == 0.25 and cfg.head.hm_bias == -2.19
    assert cfg.decode.score_threshold == 0.1 and cfg.decode.nms_iou_threshold == 0.2
    assert cfg.augment.scale == (0.9, 1.1) and cfg.augment.translation_std == 0.5
    assert cfg.train.lr_max == 1e-3 and cfg.train.epochs == 20 and cfg.train.grad_clip == 35
    model = CenterPoint(input_config(cfg, None))   # built, not run: 1440 x 1440 x 40 voxels -> 256 BEV channels
    assert model.encoder.out_channels == 256


def test_bad_config_values_name_the_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("voxel:\n  voxel_sise: [0.1, 0.1, 0.2]\n")
    with pytest.raises(ConfigError, match="voxel.voxel_sise") as e:
        load_detector_config(bad)
    assert str(bad) in str(e.value)
    with pytest.raises(ConfigError, match="points.channels"):
        load_detector_config(None, ["points.channels=7"])
    with pytest.raises(ConfigError, match="voxel.voxel_size"):
        load_detector_config(None, ["voxel.voxel_size=[0.07, 0.07, 0.2]"])
    with pytest.raises(ConfigError, match="augment.gt_sample_counts"):
        load_detector_config(None, ["augment.gt_sample_counts={lorry: 2}"])
    cfg = load_detector_config(CONFIGS / "synthetic_raw.yaml", ["train.epochs=3", "decode.nms=circle"])
    assert cfg.train.epochs == 3 and cfg.decode.nms == "circle"


def test_sparse_conv_is_right_and_repeatable_with_two_threads():
    """Quirk 3: unshimmed, spconv's CPU scatter-add races with 2 intra-op threads (most repeats differ,
    by as much as the values); the shim runs the CPU conv ops with one thread."""
    import torch.nn.functional as F
    rng = np.random.default_rng(0)
    c = np.unique(np.stack([np.zeros(40000, int), rng.integers(0, 256, 40000), rng.integers(0, 256, 40000)], 1), axis=0)
    idx = torch.from_numpy(np.c_[np.zeros(len(c)), c].astype(np.int32))
    torch.manual_seed(0)
    f = torch.randn(len(c), 16, requires_grad=True)
    conv = spconv_compat.subm_conv(16, 32, (1, 3, 3))
    dense = torch.zeros(1, 16, 1, 256, 256)
    dense[0, :, 0, c[:, 1], c[:, 2]] = f.detach().T
    ref = F.conv3d(dense, conv.weight.detach().permute(0, 4, 1, 2, 3), padding=(0, 1, 1))[0, :, 0, c[:, 1], c[:, 2]].T
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        outs, grads = [], []
        for _ in range(6):
            f.grad = None
            out = conv(spconv.SparseConvTensor(f, idx, [1, 256, 256], 1))
            assert torch.equal(out.indices.long()[:, 2:], torch.from_numpy(c[:, 1:]))   # subm keeps the order
            out.features.square().sum().backward()
            outs.append(out.features.detach())
            grads.append(f.grad.clone())
    finally:
        torch.set_num_threads(threads)
    for o, g in zip(outs, grads):
        assert float((o - ref).abs().max()) < 1e-4
        assert torch.equal(o, outs[0]) and torch.equal(g, grads[0])


def test_frames_without_boxes_train(tmp_path):
    """Keyframes with no annotation go through the training path: without GT sampling their targets are
    background everywhere; with it, the database object (from the one keyframe that has a box) is pasted
    into them; and a training step on both is finite."""
    from det3d.dataset import DetectionDataset
    from det3d.gt_sampling import build_database
    from det3d_testlib import write_box_world
    from scenes.reader import NuScenesReader

    root = write_box_world(tmp_path / "data", "v1.0-fixture", seed=3, objects=1)
    reader = NuScenesReader(root, "v1.0-fixture", "fixture_train", nsweeps=1, cameras=())
    assert [len(s.boxes) for s in reader] == [1, 0, 0]
    db = build_database((s.token, s.points, s.boxes) for s in reader)
    assert len(db.boxes) == 1
    plain_cfg = config_from_dict({**SMALL_CFG, "augment": {"gt_sampling": False}})
    plain = DetectionDataset(reader, plain_cfg, train=True)
    pasted = DetectionDataset(reader, config_from_dict({**SMALL_CFG, "augment": {"gt_sampling": True}}),
                              train=True, gt_db=db)
    rng = np.random.default_rng(0)
    empty = plain.prepare(*plain.load(1), rng)
    assert len(empty.boxes) == 0 and empty.voxels.coords.shape[0] > 0
    assert all(float(t.heatmap.max()) == 0.0 and not t.mask.any() for t in empty.targets)
    filled = pasted.prepare(*pasted.load(1), np.random.default_rng(0))
    assert len(filled.boxes) == 1 and filled.boxes.labels[0] == db.boxes.labels[0]
    assert max(float(t.heatmap.max()) for t in filled.targets) == pytest.approx(1.0)
    assert spconv_compat.install_cpu_shims() == (not torch.cuda.is_available())
    torch.manual_seed(0)
    model = CenterPoint(plain_cfg)
    for batch in (collate([empty, empty]), collate([empty, filled])):
        losses = model.loss(batch)
        assert all(torch.isfinite(v) for v in losses.values())
        model.zero_grad()
        losses["loss"].backward()
        grads = [p.grad for p in model.parameters() if p.grad is not None]
        assert grads and all(torch.isfinite(g).all() for g in grads)
    assert all(float(v) == 0.0 for k, v in model.loss(collate([empty, empty])).items() if k.startswith("loc_"))


@pytest.mark.parametrize("z_kernel,vfe", [(1, "mean"), (3, "pointnet")])
def test_a_batch_without_voxels_is_background_not_a_crash(z_kernel, vfe, monkeypatch):
    """Every point outside voxel.point_range: spconv rejects empty indices, so the encoder returns its empty
    output's dense view (zeros, of the shape a non-empty batch gets); training steps, prediction decodes,
    and under DDP (where one rank cannot skip the BatchNorm all-reduces) it is an error naming the field."""
    from det3d import backbone

    assert spconv_compat.install_cpu_shims() == (not torch.cuda.is_available())
    cfg = config_from_dict({**SMALL_CFG, "voxel": {**SMALL_CFG["voxel"], "voxel_size": [0.4, 0.4, 2.0]},
                            "backbone": {**SMALL_CFG["backbone"], "z_kernel": z_kernel}, "vfe": {"kind": vfe}})
    rng = np.random.default_rng(0)
    boxes = Boxes3D.create(np.c_[rng.uniform(-30, 30, (4, 2)), np.zeros(4)], [[1.9, 4.5, 1.6]] * 4,
                           rng.uniform(-3, 3, 4), rng.integers(0, 10, 4))
    pts = box_cloud(boxes, rng)
    far = pts.copy()
    far[:, :2] += 500.0

    def example(p, b):
        v = voxelize(p, cfg.voxel.point_range, cfg.voxel.voxel_size, 8, 10000, with_points=vfe == "pointnet")
        return DetExample("t", v, encode_targets(b, cfg), b, np.eye(4), len(p))

    full, empty = collate([example(pts, boxes)] * 2), collate([example(far, Boxes3D.empty())] * 2)
    assert empty.features.shape[0] == 0 and full.features.shape[0] > 0
    torch.manual_seed(0)
    model = CenterPoint(cfg)
    bev_full = model.encoder(model.vfe(full.features, full.point_features, full.point_voxel), full.coords, 2)
    bev_empty = model.encoder(model.vfe(empty.features, empty.point_features, empty.point_voxel), empty.coords, 2)
    assert bev_empty.shape == bev_full.shape and not bev_empty.any()
    losses = model.loss(empty)
    assert all(torch.isfinite(v) for v in losses.values())
    losses["loss"].backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in model.head.parameters())
    model.eval()
    preds = model.predict(empty)
    assert len(preds) == 2 and np.array_equal(preds[0].centers, preds[1].centers)
    model.train()
    monkeypatch.setattr(backbone, "world_size", lambda: 2)
    with pytest.raises(DataError, match="voxel.point_range"):
        model.loss(empty)
