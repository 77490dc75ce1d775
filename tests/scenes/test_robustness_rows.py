"""Inputs that once gave a silent wrong result (or ran code) now fail with a DataError naming the file.

One test per case: a truncated or corrupt camera JPEG, a KITTI 4-float cloud read as nuScenes, a pickle
planted where the index cache lives, a dangling token (the error names the referencing record and field),
and a data root that does not exist. The painting, checkpoint and world-resume cases live beside their
packages' tests.
"""
from __future__ import annotations

import json
import pickle
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from scenes import DataError, NuScenesReader, UnknownTokenError
from scenes.fileio import load_points
from scenes.index import cache_file
from scenes.images import check_jpeg, decode_rgb
from scenes.sample_json import load_sample_json
from scenes.tables import NuScenesTables

from tests_common import FIXTURE_VERSION, CodePlant

REPO = Path(__file__).resolve().parents[2]


def _reader(root, **kw):
    return NuScenesReader(root, FIXTURE_VERSION, **kw)


def _jpeg(width=64, height=36) -> bytes:
    img = np.random.default_rng(0).integers(0, 255, (height, width, 3), dtype=np.uint8)
    return cv2.imencode(".jpg", img)[1].tobytes()


# ------------------------------------------------------------------------------------------ images

def test_truncated_camera_jpeg_is_an_error_naming_the_file(fixture_copy):
    cam = _reader(fixture_copy, nsweeps=1)[0].cameras["CAM_FRONT"]
    data = cam.path.read_bytes()
    cam.path.write_bytes(data[: len(data) // 3])  # cv2 alone would return grey rows and a stderr warning
    with pytest.raises(DataError, match="truncated JPEG") as e:
        cam.image
    assert e.value.path == str(cam.path) and e.value.field == "image"


@pytest.mark.parametrize("damage, message", [
    (lambda d: d[:2] + b"\x00" + d[3:], "expected a marker at byte 2"),        # the APP0 marker's 0xFF
    (lambda d: d[:3] + b"\x02" + d[4:], "unknown marker 0xFF02"),              # APP0 -> a reserved code
    (lambda d: d[:-2] + b"\x00\x00", "end-of-image marker 0xFFD9 is missing"),  # EOI overwritten
    (lambda d: d[:4] + b"\xff\xff" + d[6:], "claims 65535 bytes"),             # a segment length
    (lambda d: b"\x00" + d[1:], "not a JPEG or PNG"),                          # the start marker
])
def test_damaged_jpeg_markers(tmp_path, damage, message):
    path = tmp_path / "cam.jpg"
    with pytest.raises(DataError, match=message) as e:
        decode_rgb(damage(_jpeg()), path)
    assert e.value.path == str(path)


def test_image_size_must_match_its_record(tmp_path):
    assert check_jpeg(_jpeg(64, 36), "x") == (64, 36)
    assert decode_rgb(_jpeg(64, 36), "x", (64, 36)).shape == (36, 64, 3)
    with pytest.raises(DataError, match="its record says 1600x900"):
        decode_rgb(_jpeg(64, 36), tmp_path / "cam.jpg", (1600, 900))


def test_progressive_and_restart_jpegs_decode(tmp_path):
    img = np.random.default_rng(1).integers(0, 255, (40, 72, 3), dtype=np.uint8)
    for params in ([cv2.IMWRITE_JPEG_PROGRESSIVE, 1], [cv2.IMWRITE_JPEG_RST_INTERVAL, 2]):
        data = cv2.imencode(".jpg", img, params)[1].tobytes()
        assert decode_rgb(data, tmp_path / "x.jpg", (72, 40)).shape == (40, 72, 3)


def test_every_image_read_goes_through_scenes_images():
    """Painting, seg2d preparation and evaluation read camera images only through CameraFrame.image, which
    calls scenes.images: no other library module decodes an image file itself."""
    offenders = []
    for pkg in ("scenes", "seg2d", "painting", "det3d", "experiment", "scripts"):
        for path in (REPO / pkg).rglob("*.py"):
            if path.name == "images.py" and path.parent.name == "scenes":
                continue
            text = path.read_text()
            if re.search(r"cv2\.imread\(|cv2\.imdecode\(|Image\.open\(|imageio\.", text):
                offenders.append(str(path.relative_to(REPO)))
    assert not offenders, f"image files decoded outside scenes/images.py: {offenders}"


# ------------------------------------------------------------------------------------------ points

def _kitti_cloud(n=35_000) -> np.ndarray:
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-40, 40, (n, 2)), rng.uniform(-2, 1, n), rng.random(n)].astype(np.float32)
    assert (n * 4) % 5 == 0  # its float count is a multiple of 5, so the file size alone cannot tell
    return pts


def test_kitti_cloud_read_as_nuscenes_names_the_file_and_num_features(tmp_path):
    f = tmp_path / "000000.bin"
    _kitti_cloud().tofile(f)
    with pytest.raises(DataError, match="num_features 4") as e:
        load_points(f)
    assert e.value.path == str(f) and e.value.field == "points[:, ring]"
    assert load_points(f, dims=4).shape == (35_000, 4)


def test_kitti_sample_json_loads_with_num_features_4(real_sample_dir, tmp_path):
    dst = tmp_path / "kitti"
    shutil.copytree(real_sample_dir, dst)
    _kitti_cloud().tofile(dst / "LIDAR_TOP.pcd.bin")
    with pytest.raises(DataError, match="num_features"):
        load_sample_json(dst)
    meta = json.loads((dst / "sample.json").read_text())
    meta["lidar"]["num_features"] = 4
    (dst / "sample.json").write_text(json.dumps(meta))
    sample, _ = load_sample_json(dst)
    assert sample.points.shape[1] == 5 and (sample.points[:, 4] == 0).all()


def test_real_nuscenes_cloud_passes_the_layout_check(real_sample_dir):
    pts = load_points(real_sample_dir / "LIDAR_TOP.pcd.bin")
    assert set(np.unique(pts[:, 4])) <= set(range(32))


# ------------------------------------------------------------------------------------------ cache


def test_planted_pickle_in_the_index_cache_runs_no_code(fixture_root, tmp_path):
    cache = tmp_path / "cache"
    tables = NuScenesTables(fixture_root, FIXTURE_VERSION)
    target = cache_file(tables, cache)
    marker = tmp_path / "code-ran"
    cache.mkdir()
    payload = pickle.dumps(CodePlant(marker))
    target.write_bytes(payload)                                   # where the cache is looked up
    (cache / f"index-{FIXTURE_VERSION}-0123456789abcdef.pkl").write_bytes(payload)  # the old format's name
    reader = _reader(fixture_root, cache_dir=cache)
    assert not marker.exists() and len(reader) == 6
    # an .npz holding a pickled object array is refused too (allow_pickle=False), then rebuilt
    np.savez(target, key=np.array([CodePlant(marker)], dtype=object))
    assert len(_reader(fixture_root, cache_dir=cache)) == 6 and not marker.exists()
    assert _reader(fixture_root, cache_dir=cache).sample_tokens == reader.sample_tokens


def test_cache_of_other_tables_is_not_trusted(fixture_copy, tmp_path, monkeypatch):
    import scenes.index
    cache = tmp_path / "cache"
    first = _reader(fixture_copy, cache_dir=cache)
    old = cache_file(NuScenesTables(fixture_copy, FIXTURE_VERSION), cache)
    (fixture_copy / FIXTURE_VERSION / "sample.json").touch()        # the tables changed: a new fingerprint
    shutil.copy(old, cache_file(NuScenesTables(fixture_copy, FIXTURE_VERSION), cache))  # old cache, new name
    builds = []
    real_build = scenes.index.build_index
    monkeypatch.setattr(scenes.index, "build_index", lambda t: builds.append(1) or real_build(t))
    again = _reader(fixture_copy, cache_dir=cache)
    assert builds == [1] and again.sample_tokens == first.sample_tokens  # its stored key did not match


# ------------------------------------------------------------------------------------------ tokens, dataroot

def test_unknown_ego_pose_token_names_the_referencing_record(fixture_copy):
    path = fixture_copy / FIXTURE_VERSION / "sample_data.json"
    records = json.loads(path.read_text())
    records[4]["ego_pose_token"] = "feedface"
    path.write_text(json.dumps(records))
    with pytest.raises(UnknownTokenError, match="unknown ego_pose token 'feedface'") as e:
        _reader(fixture_copy)
    assert e.value.path == str(path)
    assert e.value.field == f"sample_data[{records[4]['token']}].ego_pose_token"
    assert "ego_pose.json" in str(e.value)


def test_missing_dataroot_is_reported_as_such(tmp_path):
    with pytest.raises(DataError, match="data root not found") as e:
        _reader(tmp_path / "no-such-root")
    assert e.value.path == str(tmp_path / "no-such-root") and e.value.field == "dataroot"
    with pytest.raises(DataError, match="dataset version 'v1.0-mini' not found"):
        NuScenesReader(tmp_path, "v1.0-mini")
