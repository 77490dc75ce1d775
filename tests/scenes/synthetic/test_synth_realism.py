"""Realism of the tiny world against the real nuScenes sample and against its own cameras."""
from __future__ import annotations

import numpy as np

from scenes.fileio import load_points
from scenes.synthetic import VERSION
from scenes.synthetic.checks import returns, ring_bands, world_mask_stats

REAL_POINTS = 34_688


def _keyframes(tiny_world):
    return [kd for s in tiny_world[1]["generated"] for kd in s["debug"]]


def test_points_per_sweep_like_the_real_rig(tiny_world, real_sample_dir):
    real = load_points(real_sample_dir / "LIDAR_TOP.pcd.bin")
    assert len(real) == REAL_POINTS
    real_returns = len(returns(real))                    # what the 1 m filter keeps: ~26.4k
    for kd in _keyframes(tiny_world):
        assert abs(len(kd.points) - REAL_POINTS) <= 0.2 * REAL_POINTS
        assert abs(len(returns(kd.points)) - real_returns) <= 0.2 * real_returns
        assert kd.points[:, 3].min() >= 0 and kd.points[:, 3].max() <= 255


def test_intensity_distribution_near_real(tiny_world, real_sample_dir):
    real = returns(load_points(real_sample_dir / "LIDAR_TOP.pcd.bin"))[:, 3]
    ours = np.concatenate([returns(kd.points)[:, 3] for kd in _keyframes(tiny_world)])
    for q in (50, 95):
        assert 0.5 <= np.percentile(ours, q) / np.percentile(real, q) <= 2.0
    assert (ours > 100).mean() > 1e-3   # retro-reflectors (plates, signs, cone bands) exist


def test_ring_structure(tiny_world):
    pts = _keyframes(tiny_world)[0].points
    assert ring_bands(pts) == 32
    # the measure can fail: the same cloud with its elevations smeared has no bands
    rng = np.random.default_rng(0)
    smeared = pts.copy()
    r = np.linalg.norm(smeared[:, :2], axis=1)
    smeared[:, 2] = r * np.tan(np.radians(rng.uniform(-30, 10, len(r))))
    assert ring_bands(smeared) < 10


def test_masks_agree_with_lidar_and_parallax_exists(tiny_world):
    st = world_mask_stats(tiny_world[0], VERSION, tiny_world[1])
    assert st.static_total > 1000 and st.moving_total > 500
    assert st.static_agreement >= 0.95, st
    assert st.moving_agreement >= 0.90, st   # objects move between the LiDAR and the camera timestamps
    assert st.parallax > 100, st             # points behind objects that project onto them in a camera


def test_class_sizes_follow_anchors(tiny_world):
    from scenes.classes import DETECTION_CLASSES
    from scenes.synthetic.catalogue import MEAN_LWH
    sizes = {c: [] for c in DETECTION_CLASSES}
    for s in tiny_world[1]["generated"]:
        for o in s["world"].objects:
            sizes[o.model.kind].append(o.model.size)
    for c, v in sizes.items():
        if len(v) < 3:
            continue
        w, l, h = np.mean(v, axis=0)
        ml, mw, mh = MEAN_LWH[c]
        assert abs(l / ml - 1) < 0.3 and abs(w / mw - 1) < 0.3 and abs(h / mh - 1) < 0.35, (c, w, l, h)
