"""Every kind of bad input raises a DataError that names the file and the field at fault."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from scenes import CameraFrame, DataError, NuScenesReader, UnknownTokenError
from scenes.fileio import load_points, resolve_under
from scenes.fixtures import write_fixture_dataset
from scenes.sample_json import load_sample_json
from scenes.validate import validate_dataset

from tests_common import FIXTURE_VERSION


def _reader(root, tmp_path, **kw):
    return NuScenesReader(root, FIXTURE_VERSION, cache_dir=tmp_path / "cache", **kw)


def _table(root, name):
    return root / FIXTURE_VERSION / f"{name}.json"


def _edit_table(root, name, edit):
    path = _table(root, name)
    records = json.loads(path.read_text())
    edit(records)
    path.write_text(json.dumps(records))


def _keyframe_lidar_file(root):
    sd = json.loads(_table(root, "sample_data").read_text())
    return root / next(r["filename"] for r in sd if r["is_key_frame"] and "LIDAR_TOP" in r["filename"])


def test_truncated_point_file(fixture_copy, tmp_path):
    f = _keyframe_lidar_file(fixture_copy)
    f.write_bytes(f.read_bytes()[:-7])
    with pytest.raises(DataError, match="not a multiple of 20") as e:
        _reader(fixture_copy, tmp_path, nsweeps=1).get(_sample_of(fixture_copy, f))
    assert e.value.path == str(f) and e.value.field == "points"


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nonfinite_points(tmp_path, bad):
    pts = np.ones((10, 5), np.float32)
    pts[3, 2] = bad
    f = tmp_path / "x.pcd.bin"
    pts.tofile(f)
    with pytest.raises(DataError, match="NaN or inf") as e:
        load_points(f)
    assert str(f) in str(e.value) and e.value.field == "points[:, z]"


def test_empty_cloud(tmp_path):
    f = tmp_path / "empty.pcd.bin"
    f.write_bytes(b"")
    with pytest.raises(DataError, match="empty point cloud") as e:
        load_points(f)
    assert str(f) in str(e.value)


def test_missing_image(fixture_copy, tmp_path):
    sample = _reader(fixture_copy, tmp_path, nsweeps=1)[0]
    cam = sample.cameras["CAM_BACK"]
    cam.path.unlink()
    with pytest.raises(DataError, match="image file not found") as e:
        cam.image
    assert str(cam.path) in str(e.value) and e.value.field == "image"


def test_missing_point_file(fixture_copy, tmp_path):
    f = _keyframe_lidar_file(fixture_copy)
    f.unlink()
    with pytest.raises(DataError, match="point file not found") as e:
        _reader(fixture_copy, tmp_path, nsweeps=1).get(_sample_of(fixture_copy, f))
    assert str(f) in str(e.value)


def test_missing_table(fixture_copy, tmp_path):
    _table(fixture_copy, "sample_annotation").unlink()
    with pytest.raises(DataError, match="table file not found") as e:
        _reader(fixture_copy, tmp_path)
    assert "sample_annotation.json" in str(e.value)


def test_unknown_token(fixture_root, tmp_path):
    with pytest.raises(UnknownTokenError) as e:
        _reader(fixture_root, tmp_path).get("0123456789abcdef0123456789abcdef")
    assert "sample.json" in str(e.value) and "0123456789abcdef" in str(e.value)
    with pytest.raises(KeyError):  # also a KeyError, for dict-like callers
        _reader(fixture_root, tmp_path).get("nope")


def test_unknown_token_in_a_link(fixture_copy, tmp_path):
    _edit_table(fixture_copy, "sample_annotation", lambda rs: rs[0].update(instance_token="deadbeef"))
    with pytest.raises(UnknownTokenError, match="deadbeef") as e:
        _reader(fixture_copy, tmp_path)
    assert "instance.json" in str(e.value)


def test_3x3_where_4x4_belongs(real_sample_dir, tmp_path):
    with pytest.raises(DataError, match=r"expected shape \(4, 4\), got \(3, 3\)") as e:
        CameraFrame(name="CAM_FRONT", token="t", timestamp=0, width=10, height=10, intrinsic=np.eye(3),
                    sensor2ego=np.eye(3), ego2global=np.eye(4))
    assert e.value.field == "CAM_FRONT.sensor2ego"
    dst = tmp_path / "real"
    shutil.copytree(real_sample_dir, dst)
    meta = json.loads((dst / "sample.json").read_text())
    meta["cameras"]["CAM_FRONT_LEFT"]["cam2ego"] = np.eye(3).tolist()
    (dst / "sample.json").write_text(json.dumps(meta))
    with pytest.raises(DataError) as e:
        load_sample_json(dst)
    assert str(dst / "sample.json") in str(e.value) and e.value.field == "cameras.CAM_FRONT_LEFT.cam2ego"


def test_bad_calibration_shapes_in_tables(fixture_copy, tmp_path):
    def bad_intrinsic(rs):
        next(r for r in rs if r["camera_intrinsic"])["camera_intrinsic"] = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]
    _edit_table(fixture_copy, "calibrated_sensor", bad_intrinsic)
    with pytest.raises(DataError, match="3x3") as e:
        _reader(fixture_copy, tmp_path)
    assert "calibrated_sensor.json" in str(e.value) and "camera_intrinsic" in e.value.field


def test_quaternion_of_wrong_length(fixture_copy, tmp_path):
    _edit_table(fixture_copy, "ego_pose", lambda rs: rs[5].update(rotation=[1.0, 0.0, 0.0]))
    with pytest.raises(DataError, match="expected 4 numbers") as e:
        _reader(fixture_copy, tmp_path)
    assert "ego_pose.json" in str(e.value) and e.value.field.endswith(".rotation")


def test_table_filename_escaping_the_data_root(fixture_copy, tmp_path):
    secret = tmp_path / "outside.pcd.bin"
    np.ones((4, 5), np.float32).tofile(secret)
    rel = "../" * 8 + str(secret).lstrip("/")

    def escape(rs):
        next(r for r in rs if r["is_key_frame"] and "LIDAR_TOP" in r["filename"])["filename"] = rel
    _edit_table(fixture_copy, "sample_data", escape)
    reader = _reader(fixture_copy, tmp_path, nsweeps=1)
    with pytest.raises(DataError, match="escapes the data root") as e:
        for s in range(len(reader)):
            reader[s]
    assert "sample_data.json" in str(e.value) and e.value.field.endswith(".filename")
    with pytest.raises(DataError, match="absolute path"):
        resolve_under(fixture_copy, str(secret), "filename")


def test_unknown_split(fixture_root, tmp_path):
    with pytest.raises(DataError, match="unknown split 'nope'") as e:
        _reader(fixture_root, tmp_path, split="nope")
    assert "fixture_train" in str(e.value)  # lists what exists


def test_official_split_absent_from_dataset(fixture_root, tmp_path):
    with pytest.raises(DataError, match="none of the 150 scenes of split 'val'"):
        _reader(fixture_root, tmp_path, split="val")


def _sample_of(root, lidar_file):
    sd = json.loads(_table(root, "sample_data").read_text())
    rel = str(lidar_file.relative_to(root))
    return next(r["sample_token"] for r in sd if r["filename"] == rel)


def test_keyframes_without_boxes_are_valid_and_read_as_empty_boxes(tmp_path):
    """Not an error: a keyframe with no annotation (here every keyframe but each scene's first) validates and
    reads with its points and cameras, and an empty Boxes3D of the usual columns."""
    root = write_fixture_dataset(tmp_path / "data", FIXTURE_VERSION, seed=0, objects=1)
    assert validate_dataset(root, FIXTURE_VERSION)["samples"] == 6
    reader = _reader(root, tmp_path)
    assert [len(s.boxes) for s in reader] == [1, 0, 0, 1, 0, 0]
    s = reader[1]
    assert s.boxes.centers.shape == (0, 3) and s.boxes.sizes.shape == (0, 3) and s.boxes.velocities.shape == (0, 2)
    assert s.boxes.labels.shape == (0,) and s.boxes.tokens.shape == (0,)
    assert len(s.points) > 0 and len(s.cameras) == 6
