"""Randomised properties of the paint op on random rigs and clouds (hypothesis)."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from painting.config import POLICIES, OcclusionConfig
from painting.kernels import decode_half_kernel
from painting.paint import focal_length_px, paint_detailed
from painting.reference import reference_paint
from painting.views import CameraView
from scenes.errors import DataError
from scenes.geometry import intrinsic_to_4x4, quaternion_to_matrix

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _camera(rng, name: str, one_hot: bool, dtype) -> CameraView:
    w, h = int(rng.integers(8, 80)), int(rng.integers(8, 60))
    f = rng.uniform(5, 120)
    k = np.array([[f, 0, rng.uniform(0, w)], [0, f * rng.uniform(0.8, 1.25), rng.uniform(0, h)], [0, 0, 1]])
    q = rng.normal(size=4)
    cam2lidar = np.eye(4)
    cam2lidar[:3, :3] = quaternion_to_matrix(q)
    cam2lidar[:3, 3] = rng.uniform(-2, 2, 3)
    lidar2img = intrinsic_to_4x4(k) @ np.linalg.inv(cam2lidar)
    stride = int(rng.integers(1, 5))
    mh, mw = -(-h // stride), -(-w // stride)
    if one_hot:   # exact ties between cameras exercise the value-based tie breaks
        lab = rng.integers(0, 11, (mh, mw))
        scores = (np.arange(11)[:, None, None] == lab[None]).astype(np.float32)
    else:
        scores = rng.random((11, mh, mw), dtype=np.float32) ** 3 + 1e-3
        scores /= scores.sum(axis=0)
    return CameraView(name, lidar2img, w, h, scores.astype(dtype))


def _cloud(rng, views, n: int) -> np.ndarray:
    """Half the points random in a box, half back-projected from random pixels of random cameras."""
    pts = np.zeros((n, 5), np.float32)
    pts[:, :3] = rng.uniform(-25, 25, (n, 3))
    pts[:, 3] = rng.integers(0, 256, n)
    pts[:, 4] = rng.choice([0.0, 0.05, 0.45], n)
    for i in range(0, n, 2):
        v = views[int(rng.integers(len(views)))]
        uvd = np.array([rng.uniform(-0.5, v.width - 0.5), rng.uniform(-0.5, v.height - 0.5), 1.0]) * rng.uniform(0.5, 30)
        m = v.lidar2img
        pts[i, :3] = np.linalg.solve(m[:3, :3], uvd - m[:3, 3])
    return pts


@st.composite
def scenes_(draw):
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    nv = draw(st.integers(1, 4))
    one_hot = draw(st.booleans())
    dtype = draw(st.sampled_from([np.float16, np.float32]))
    views = [_camera(rng, f"CAM_{k}", one_hot, dtype) for k in range(nv)]
    if draw(st.booleans()):
        views = [_with_window(rng, v) for v in views]
    return views, _cloud(rng, views, draw(st.integers(0, 300)))


def _with_window(rng, view: CameraView) -> CameraView:
    """The view with a random depth window: a random [near, far] per map pixel, a third of them open."""
    h, w = view.scores.shape[1:]
    near = rng.uniform(0, 20, (h, w))
    far = near + rng.uniform(0, 30, (h, w))
    open_ = rng.random((h, w)) < 1 / 3
    window = np.stack([np.where(open_, 0.0, near), np.where(open_, np.inf, far)])
    return CameraView(view.name, view.lidar2img, view.width, view.height, view.scores, window)


def _project64(points, view):
    p = points[:, :3].astype(np.float64) @ view.lidar2img[:3, :3].T + view.lidar2img[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = p[:, :2] / p[:, 2:3]
    return uv, p[:, 2]


@SETTINGS
@given(scenes_(), st.sampled_from(POLICIES), st.booleans())
def test_seen_points_sum_to_one_unseen_are_zero_raw_channels_kept(scene, policy, occlusion):
    views, pts = scene
    res = paint_detailed(pts, views, policy, OcclusionConfig(enabled=occlusion))
    out = res.painted
    assert out.shape == (len(pts), 16) and out.dtype == np.float32
    assert np.array_equal(out[:, :5].view(np.uint32), pts.view(np.uint32))
    seen = res.seen_by > 0
    total = out[:, 5:].sum(axis=1)
    np.testing.assert_allclose(total[seen], 1.0, atol=2e-6)
    assert (out[~seen, 5:] == 0).all()
    assert (out[:, 5:] >= 0).all()
    for v, view in enumerate(views):   # a camera paints only points in front of it and inside its image
        bit = (res.seen_by >> v) & 1 == 1
        uv, depth = _project64(pts[bit], view)
        assert (depth > 1.0 - 1e-4).all()
        assert (uv > -0.5 - 1e-3).all() and (uv[:, 0] < view.width - 0.5 + 1e-3).all() \
            and (uv[:, 1] < view.height - 0.5 + 1e-3).all()
    assert not (res.seen_by & res.occluded_by).any()
    assert not (res.seen_by & res.gated_by).any()
    for v, view in enumerate(views):   # a camera refuses by its window only points outside it
        bit = (res.gated_by >> v) & 1 == 1
        assert view.depth_window is not None or not bit.any()
        if bit.any():
            uv, depth = _project64(pts[bit], view)
            sx, sy = view.map_scale
            mc = np.minimum(np.floor((uv[:, 0] + 0.5) * sx).astype(int), view.scores.shape[2] - 1)
            mr = np.minimum(np.floor((uv[:, 1] + 0.5) * sy).astype(int), view.scores.shape[1] - 1)
            near, far = view.depth_window[0, mr, mc], view.depth_window[1, mr, mc]
            # float32 depths in the kernel: allow a hair at the window's ends
            assert ((depth < near + 1e-3 * (1 + near)) | (depth > far - 1e-3 * (1 + far))).all()


@SETTINGS
@given(scenes_(), st.sampled_from(POLICIES), st.booleans(), st.randoms(use_true_random=False))
def test_overlap_policies_are_camera_order_independent(scene, policy, occlusion, rnd):
    views, pts = scene
    occ = OcclusionConfig(enabled=occlusion)
    base = paint_detailed(pts, views, policy, occ)
    perm = list(range(len(views)))
    rnd.shuffle(perm)
    other = paint_detailed(pts, [views[p] for p in perm], policy, occ)
    assert np.array_equal(base.painted.view(np.uint32), other.painted.view(np.uint32))
    remapped = np.zeros_like(base.seen_by)
    for new, old in enumerate(perm):
        remapped |= ((other.seen_by >> new) & 1) << old
    assert np.array_equal(remapped, base.seen_by)


@SETTINGS
@given(scenes_(), st.sampled_from(POLICIES), st.booleans())
def test_kernel_matches_the_numpy_reference(scene, policy, occlusion):
    views, pts = scene
    occ = OcclusionConfig(enabled=occlusion)
    res = paint_detailed(pts, views, policy, occ)
    ref = reference_paint(pts, views, policy, occ)
    counts = np.array([bin(b).count("1") for b in res.seen_by.tolist()], int)
    if policy == "mean" and (counts >= 3).any():   # the reference sums in camera order, the kernel in rank order
        np.testing.assert_allclose(res.painted, ref, rtol=0, atol=1e-6)
    else:
        assert np.array_equal(res.painted.view(np.uint32), ref.view(np.uint32))


@SETTINGS
@given(st.integers(0, 2 ** 32 - 1), st.floats(0.2, 4.0))
def test_moving_a_point_along_its_ray_keeps_its_pixel(seed, factor):
    rng = np.random.default_rng(seed)
    view = _camera(rng, "CAM", one_hot=False, dtype=np.float32)
    pts = _cloud(rng, [view], 200)[::2]              # the back-projected, in-view points
    m = view.lidar2img
    centre = np.linalg.solve(m[:3, :3], -m[:3, 3])   # the camera centre in the LiDAR frame
    moved = pts.copy()
    moved[:, :3] = (centre + factor * (pts[:, :3].astype(np.float64) - centre)).astype(np.float32)
    uv0, d0 = _project64(pts, view)
    uv1, d1 = _project64(moved, view)
    sx, sy = view.map_scale
    # keep points clear of pixel and map-pixel borders and of the near plane: float32 rounding can't flip them
    frac = lambda a: np.abs(((a + 0.5) % 1.0) - 0.5)  # noqa: E731
    clear = ((frac(uv0[:, 0]) < 0.49) & (frac(uv0[:, 1]) < 0.49) & (frac((uv0[:, 0] + 0.5) * sx - 0.5) < 0.49)
             & (frac((uv0[:, 1] + 0.5) * sy - 0.5) < 0.49) & (d0 > 1.01) & (d1 > 1.01))
    np.testing.assert_array_equal(np.floor(uv0[clear] + 0.5), np.floor(uv1[clear] + 0.5))
    a = paint_detailed(pts[clear], [view]).painted
    b = paint_detailed(moved[clear], [view]).painted
    assert (a[:, 5:].sum(axis=1) > 0).all()
    assert np.array_equal(a[:, 5:], b[:, 5:])


def test_points_behind_a_camera_are_never_painted():
    rng = np.random.default_rng(3)
    view = _camera(rng, "CAM", one_hot=False, dtype=np.float16)
    m = view.lidar2img
    centre = np.linalg.solve(m[:3, :3], -m[:3, 3])
    front = _cloud(rng, [view], 400)[::2]
    mirrored = front.copy()   # reflected through the camera centre: same image position, negative depth
    mirrored[:, :3] = (2 * centre - front[:, :3]).astype(np.float32)
    _, depth = _project64(mirrored, view)
    assert (depth < 0).all()
    res = paint_detailed(np.concatenate([front, mirrored]), [view])
    assert (res.seen_by[len(front):] == 0).all() and (res.painted[len(front):, 5:] == 0).all()
    _, d_front = _project64(front, view)
    assert (res.seen_by[: len(front)][d_front > 1.001] == 1).all()   # while their mirror images are painted


def test_float16_decoder_is_exact_for_all_65536_patterns():
    bits = np.arange(65536, dtype=np.uint16)
    ref = bits.view(np.float16).astype(np.float32)
    got = decode_half_kernel(bits)
    finite = ~np.isnan(ref)
    assert np.array_equal(ref[finite].view(np.uint32), got[finite].view(np.uint32))
    assert np.isnan(got[~finite]).all()


def test_channel_last_and_float16_maps_give_the_same_paint():
    rng = np.random.default_rng(5)
    views = [_camera(rng, f"C{k}", False, np.float16) for k in range(3)]
    pts = _cloud(rng, views, 300)
    hwc = [CameraView(v.name, v.lidar2img, v.width, v.height,
                      np.moveaxis(np.ascontiguousarray(np.moveaxis(v.scores, 0, -1)), -1, 0)) for v in views]
    f32 = [CameraView(v.name, v.lidar2img, v.width, v.height, v.scores.astype(np.float32)) for v in views]
    a, b, c = (paint_detailed(pts, vs).painted for vs in (views, hwc, f32))
    assert np.array_equal(a, b) and np.array_equal(a, c)


def test_bad_score_pixels_raise_a_clear_error():
    rng = np.random.default_rng(7)
    view = _camera(rng, "CAM_BAD", False, np.float32)
    pts = _cloud(rng, [view], 100)
    for bad in (np.nan, -0.5, 0.0):
        s = view.scores.copy()
        s[:] = bad
        with pytest.raises(DataError, match="CAM_BAD"):
            paint_detailed(pts, [CameraView("CAM_BAD", view.lidar2img, view.width, view.height, s)])
    with pytest.raises(DataError, match="scores"):
        CameraView("CAM", view.lidar2img, 10, 10, np.zeros((3, 4, 4), np.float32))
    with pytest.raises(DataError, match="policy"):
        paint_detailed(pts, [view], policy="median")


def test_no_camera_and_empty_cloud():
    rng = np.random.default_rng(9)
    pts = _cloud(rng, [_camera(rng, "C", False, np.float32)], 20)
    out = paint_detailed(pts, []).painted
    assert (out[:, 5:] == 0).all() and np.array_equal(out[:, :5], pts)
    assert paint_detailed(np.zeros((0, 5), np.float32), [_camera(rng, "C", False, np.float32)]).painted.shape == (0, 16)


def test_focal_length_is_recovered_from_lidar2img():
    rng = np.random.default_rng(11)
    for _ in range(5):
        view = _camera(rng, "C", False, np.float32)
        u, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        # an arbitrary rigid transform on the LiDAR side leaves K, hence the focal length, unchanged
        t = np.eye(4)
        t[:3, :3] = u * np.sign(np.linalg.det(u))
        f = focal_length_px(view.lidar2img)
        assert np.isclose(f, focal_length_px(view.lidar2img @ t), rtol=1e-9)
    k = np.array([[800.0, 0, 400], [0, 820.0, 225], [0, 0, 1]])
    assert np.isclose(focal_length_px(intrinsic_to_4x4(k)), 810.0)


@pytest.mark.parametrize("policy", POLICIES)
def test_policies_on_a_hand_made_overlap(policy):
    """Two cameras see the same point: camera A says car 0.6 / background 0.4, camera B pedestrian 0.9."""
    k = intrinsic_to_4x4(np.array([[10.0, 0, 4.5], [0, 10.0, 4.5], [0, 0, 1]]))
    look_x = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], float)   # camera z along +x
    a = np.zeros((11, 10, 10), np.float32)
    a[0], a[1] = 0.4, 0.6
    b = np.zeros((11, 10, 10), np.float32)
    b[0], b[6] = 0.1, 0.9
    views = [CameraView("A", k @ look_x, 10, 10, a), CameraView("B", k @ look_x, 10, 10, b)]
    pt = np.array([[5.0, 0.0, 0.0, 7.0, 0.0]], np.float32)
    for order in itertools.permutations(range(2)):
        out = paint_detailed(pt, [views[i] for i in order], policy).painted[0, 5:]
        want = {"max_foreground": b[:, 0, 0],
                "mean": (a[:, 0, 0] + b[:, 0, 0]) / 2,
                "elementwise_max": np.maximum(a[:, 0, 0], b[:, 0, 0]) / np.maximum(a[:, 0, 0], b[:, 0, 0]).sum()}[policy]
        np.testing.assert_allclose(out, want, atol=1e-6)


@SETTINGS
@given(scenes_(), st.sampled_from(POLICIES))
def test_an_open_depth_window_changes_nothing(scene, policy):
    views, pts = scene
    open_views = [CameraView(v.name, v.lidar2img, v.width, v.height, v.scores,
                             np.stack([np.zeros(v.scores.shape[1:]), np.full(v.scores.shape[1:], np.inf)]))
                  for v in views]
    plain = [CameraView(v.name, v.lidar2img, v.width, v.height, v.scores) for v in views]
    a, b = paint_detailed(pts, plain, policy), paint_detailed(pts, open_views, policy)
    assert np.array_equal(a.painted.view(np.uint32), b.painted.view(np.uint32))
    assert np.array_equal(a.seen_by, b.seen_by) and not b.gated_by.any()


@pytest.mark.parametrize("window, match", [
    (np.zeros((2, 3, 4)), r"\(2, 4, 5\)"),
    (np.full((2, 4, 5), np.nan), "no NaN"),
    (np.stack([np.full((4, 5), 5.0), np.full((4, 5), 1.0)]), "near <= far"),
    (np.stack([np.full((4, 5), -1.0), np.full((4, 5), 1.0)]), "0 <= near"),
])
def test_a_bad_depth_window_is_refused_by_name(window, match):
    with pytest.raises(DataError, match=match) as err:
        CameraView("CAM_X", np.eye(4), 5, 4, np.full((11, 4, 5), 1 / 11, np.float32), window)
    assert "CAM_X.depth_window" in str(err.value)
