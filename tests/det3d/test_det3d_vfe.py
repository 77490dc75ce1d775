"""The pointnet VFE (issue 13): decorated per-point features, per-voxel max pooling, height profiles that the
mean VFE cannot tell apart, painted channels per point, and a train step through the whole detector."""
import numpy as np
import pytest
import torch

from det3d.config import ConfigError, VFEConfig, config_from_dict
from det3d.model import CenterPoint
from det3d.structures import DetExample, collate
from det3d.targets import encode_targets
from det3d.vfe import MeanVFE, PointNetVFE, voxel_max
from det3d.voxelize import voxelize
from det3d_testlib import SMALL_CFG, box_cloud, paint_by_boxes
from scenes.structures import Boxes3D

RANGE, VSIZE = [-4.0, -4.0, -2.0, 4.0, 4.0, 2.0], [1.0, 1.0, 0.5]


def test_point_features_are_offsets_to_the_voxel_mean_and_centre():
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-5, 5, (400, 3)), rng.uniform(0, 1, (400, 2))].astype(np.float32)   # some out of range
    vox = voxelize(pts, RANGE, VSIZE, max_points=3, max_voxels=40, with_points=True)
    pf, pv = vox.point_features, vox.point_voxel
    assert pf.shape == (int(vox.num_points.sum()), 5 + 6) and pv.shape == (len(pf),)
    assert (np.diff(pv) >= 0).all()                                       # sorted by voxel
    assert np.array_equal(np.bincount(pv, minlength=len(vox)), vox.num_points)
    # independently: each point's own cell, and the means over the points that report the same voxel
    cell = np.floor((pf[:, :3] - np.array(RANGE[:3])) / VSIZE).astype(int)
    np.testing.assert_array_equal(cell[:, ::-1], vox.coords[pv])
    for v in range(len(vox)):
        mine = pf[pv == v]
        np.testing.assert_allclose(mine[:, 5:8], mine[:, :3] - mine[:, :3].mean(axis=0), atol=1e-5)
        centre = (vox.coords[v, ::-1] + 0.5) * VSIZE + np.array(RANGE[:3])
        np.testing.assert_allclose(mine[:, 8:11], mine[:, :3] - centre, atol=1e-5)
        np.testing.assert_allclose(vox.features[v], mine[:, :5].mean(axis=0), atol=1e-5)
    assert voxelize(pts, RANGE, VSIZE, 3, 40).point_features is None        # the mean VFE's default


def test_voxel_max_is_the_per_voxel_maximum():
    rng = np.random.default_rng(1)
    x = torch.from_numpy(rng.normal(size=(50, 4)).astype(np.float32))
    pv = torch.from_numpy(rng.integers(0, 7, 50))
    pv[:7] = torch.arange(7)                                   # every voxel has a point
    pv = pv.sort().values                                      # the pipeline's order
    got = voxel_max(x, pv, 7)
    want = torch.stack([x[pv == v].max(dim=0).values for v in range(7)])
    torch.testing.assert_close(got, want)
    net = PointNetVFE(1, VFEConfig(kind="pointnet"))
    with pytest.raises(ValueError, match="sorted"):
        net(torch.zeros(7, 1), torch.zeros(50, 7), pv.flip(0))


def _column(zs: list[float]) -> np.ndarray:
    p = np.zeros((len(zs), 5), np.float32)
    p[:, 0], p[:, 1], p[:, 2] = 0.3, 0.3, zs
    return p


def test_pointnet_tells_apart_profiles_that_the_mean_cannot():
    # one voxel each: two points at the voxel's bottom and top vs two at its middle; the same mean
    cfg = VFEConfig(kind="pointnet", channels=(16, 16))
    a = voxelize(_column([0.05, 0.45]), RANGE, VSIZE, 8, 10, with_points=True)
    b = voxelize(_column([0.24, 0.26]), RANGE, VSIZE, 8, 10, with_points=True)
    np.testing.assert_allclose(a.features, b.features, atol=1e-6)
    torch.manual_seed(0)
    net = PointNetVFE(5, cfg).eval()
    with torch.no_grad():
        out = [net(torch.from_numpy(v.features), torch.from_numpy(v.point_features), torch.from_numpy(v.point_voxel))
               for v in (a, b)]
    assert out[0].shape == (1, 16)
    assert float((out[0] - out[1]).abs().max()) > 1e-3
    mean = MeanVFE(5)
    torch.testing.assert_close(mean(torch.from_numpy(a.features), None, None), mean(torch.from_numpy(b.features), None, None))
    with pytest.raises(ValueError, match="point features"):
        net(torch.from_numpy(a.features), None, None)


def _pointnet_batch(cfg, painted: bool):
    rng = np.random.default_rng(0)
    exs = []
    for _ in range(2):
        boxes = Boxes3D.create(np.c_[rng.uniform(-30, 30, (5, 2)), np.zeros(5)], [[1.9, 4.5, 1.6]] * 5,
                               rng.uniform(-3, 3, 5), rng.integers(0, 10, 5))
        pts = box_cloud(boxes, rng)
        pts = paint_by_boxes(pts, boxes) if painted else pts
        v = voxelize(pts, cfg.voxel.point_range, cfg.voxel.voxel_size, 8, 10000, with_points=True)
        exs.append(DetExample("t", v, encode_targets(boxes, cfg), boxes, np.eye(4), len(pts)))
    return exs


@pytest.mark.parametrize("channels", [5, 16])
def test_pointnet_detector_trains_and_painted_channels_enter_per_point(channels):
    cfg = config_from_dict({**SMALL_CFG, "points": {"channels": channels, "nsweeps": 1},
                            "voxel": {**SMALL_CFG["voxel"], "voxel_size": [0.4, 0.4, 2.0]},
                            "backbone": {**SMALL_CFG["backbone"], "z_kernel": 3}, "vfe": {"kind": "pointnet"}})
    exs = _pointnet_batch(cfg, painted=channels == 16)
    batch = collate(exs)
    # point_voxel is offset into the batch's voxels: each point's voxel is in its own cloud's block
    n0 = len(exs[0].voxels)
    p0 = len(exs[0].voxels.point_voxel)
    assert int(batch.point_voxel[:p0].max()) < n0 <= int(batch.point_voxel[p0:].min())
    assert batch.point_features.shape[1] == channels + 6
    torch.manual_seed(0)
    model = CenterPoint(cfg)
    assert isinstance(model.vfe, PointNetVFE)
    model.loss(batch)["loss"].backward()
    w = model.vfe.layers[0]["linear"].weight.grad                    # [32, channels + 6]
    assert torch.isfinite(w).all()
    assert float(w[:, 5:channels].abs().sum() if channels == 16 else w[:, :5].abs().sum()) > 0
    model.eval()
    boxes = model.predict(batch)
    assert len(boxes) == 2


def test_vfe_config_is_validated():
    with pytest.raises(ConfigError, match="kind"):
        config_from_dict({"vfe": {"kind": "pillars"}})
    with pytest.raises(ConfigError, match="channels"):
        config_from_dict({"vfe": {"kind": "pointnet", "channels": []}})
