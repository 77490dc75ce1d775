"""nuInsSeg in its own layout -> instance_masks.json, on the real keyframe (tests/scenes/nuinsseg_fixture.py
states what the fixture invents and the 3D-box <-> camera-box link it assumes), and the oracle painting
of that keyframe from the converted masks."""
from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from nuinsseg_fixture import UNKNOWN_TOKEN, write_nuinsseg_keyframe
from pycocotools import mask as mask_utils

from painting.paint import paint
from painting.sources import OracleSource
from painting.views import views_from_sample
from scenes.errors import DataError, UnknownTokenError
from scenes.geometry import pixel_index, project_points
from scenes.index import load_index
from scenes.masks import MaskIndex, masks_path
from scenes.nuinsseg import EMPTY_RLE_COUNTS, convert, convert_dataset, rle_run_lengths
from scenes.reader import NuScenesReader
from scenes.sample_json import load_sample_json
from scenes.tables import NuScenesTables

REPO = Path(__file__).resolve().parents[2]
H, W = 900, 1600


@pytest.fixture(scope="module")
def keyframe(tmp_path_factory, real_sample_dir):
    kf = write_nuinsseg_keyframe(real_sample_dir, tmp_path_factory.mktemp("nuinsseg") / "data")
    out, summary = convert_dataset(kf.root, kf.version, use_cache=False)
    return kf, out, summary


@pytest.fixture(scope="module")
def index(keyframe):
    kf, _, _ = keyframe
    return load_index(NuScenesTables(kf.root, kf.version), use_cache=False)


def test_the_fixture_dataroot_is_the_real_keyframe(keyframe, real_sample_dir):
    kf, _, _ = keyframe
    ours = NuScenesReader(kf.root, kf.version, nsweeps=1, use_cache=False).get(kf.sample_token)
    real, _ = load_sample_json(real_sample_dir)
    np.testing.assert_array_equal(ours.points[:, :4], real.points[:, :4])
    np.testing.assert_allclose(ours.boxes.centers, real.boxes.centers, atol=1e-5)
    np.testing.assert_array_equal(ours.boxes.labels, real.boxes.labels)
    for name, cam in real.cameras.items():
        a, _, valid = project_points(real.points, real.lidar2img(name), cam.width, cam.height)
        b, _, _ = project_points(real.points, ours.lidar2img(name), cam.width, cam.height)
        assert np.abs(a - b)[valid].max() < 1e-3, name


def test_the_fixture_holds_every_devkit_form(keyframe):
    kf, _, _ = keyframe
    masks = [r["instance_mask"] for r in kf.records]
    assert len(kf.records) == 88 and len(kf.expected) == 84        # 84 devkit boxes + 4 to be skipped
    assert sum(isinstance(m, dict) for m in masks) == 21 + 1          # single RLE dicts, + the sentinel
    assert sum(isinstance(m, list) and isinstance(m[0], dict) for m in masks) == 21
    assert sum(isinstance(m, list) and [] in m and len(m) == 3 for m in masks) == 21   # halves + empty polygon
    assert sum(isinstance(m, dict) and m["counts"] == EMPTY_RLE_COUNTS for m in masks) == 1
    assert [[]] in masks


def test_conversion_counts(keyframe):
    kf, out, s = keyframe
    assert out == masks_path(kf.root, kf.version) and out.is_file()
    assert (s.records, s.masks, s.images, s.samples_covered, s.samples_total) == (88, 84, 6, 1, 1)
    assert s.empty == kf.empty == 2
    assert s.non_detection == kf.non_detection == {"animal": 1}
    assert [u.token for u in s.unjoined] == kf.unknown_tokens == [UNKNOWN_TOKEN]
    assert s.unjoined[0].position == 86 and "not a sample_annotation" in s.unjoined[0].reason


def test_every_mask_decodes_to_exactly_the_expected_pixels(keyframe):
    kf, out, _ = keyframe
    data = json.loads(out.read_text())
    assert {im["sample_data_token"] for im in data["images"]} == set(kf.cam_tokens.values())
    index = MaskIndex(out)
    for camera, token in kf.cam_tokens.items():
        got = index.for_image(token)
        want = [e for e in kf.expected if e.sample_data_token == token]
        assert len(got) == len(want) > 0, camera
        for g, e in zip(got, want):     # the records' order within an image
            assert (g.ann_token, g.instance_token, g.label) == (e.ann_token, e.instance_token, e.label)
            np.testing.assert_array_equal(g.decode(), e.rect.pixels(H, W), err_msg=f"{camera} {e.ann_token}")
            assert g.bbox_xywh == (e.rect.x1, e.rect.y1, e.rect.x2 - e.rect.x1, e.rect.y2 - e.rect.y1)
    assert Counter(a["category_id"] - 1 for a in data["annotations"]) == Counter(e.label for e in kf.expected)


def test_strict_names_the_unknown_token(keyframe, index):
    kf, _, _ = keyframe
    with pytest.raises(UnknownTokenError, match=f"record 86 .*{UNKNOWN_TOKEN}.*not a sample_annotation"):
        convert(kf.source, index, strict=True)


def test_the_script_writes_the_same_file_and_reports_by_name(keyframe, tmp_path):
    kf, out, _ = keyframe
    mine, report = tmp_path / "masks.json", tmp_path / "report.json"
    run = subprocess.run([sys.executable, str(REPO / "scripts" / "convert_nuinsseg.py"), "--data", str(kf.root),
                          "--version", kf.version, "--out", str(mine), "--report", str(report)],
                         capture_output=True, text=True, cwd=REPO)
    assert run.returncode == 0, run.stderr
    assert mine.read_bytes() == out.read_bytes()
    assert UNKNOWN_TOKEN in run.stdout and json.loads(report.read_text())["unjoined_count"] == 1
    strict = subprocess.run([sys.executable, str(REPO / "scripts" / "convert_nuinsseg.py"), "--data", str(kf.root),
                             "--version", kf.version, "--out", str(mine), "--strict"],
                            capture_output=True, text=True, cwd=REPO)
    assert strict.returncode == 2 and UNKNOWN_TOKEN in strict.stderr


# ------------------------------------------------------------------------------------------- bad input
def _first_rle(records):
    return next(i for i, r in enumerate(records) if isinstance(r["instance_mask"], dict)
                and r["instance_mask"]["counts"] != EMPTY_RLE_COUNTS)


def _first_polygon(records):
    return next(i for i, r in enumerate(records) if isinstance(r["instance_mask"], list)
                and r["instance_mask"] and isinstance(r["instance_mask"][0], list) and r["instance_mask"][0])


def _set(i_of, key, value):
    def edit(records):
        records[i_of(records)][key] = value
    return edit


def _set_mask(i_of, change):
    def edit(records):
        i = i_of(records)
        records[i]["instance_mask"] = change(records[i]["instance_mask"])
    return edit


BAD = {
    "missing field": (lambda r: r[3].pop("instance_mask"), r"\[3\]\.instance_mask.*missing field"),
    "token not a string": (_set(lambda r: 0, "token", 7), r"\[0\]\.token.*expected a string"),
    "not a record": (lambda r: r.__setitem__(2, [1, 2]), r"\[2\].*JSON object"),
    "wrong-size RLE": (_set_mask(_first_rle, lambda m: {**m, "size": [450, 800]}),
                       r"\[1\]\.instance_mask\.size.*\[450, 800\].*\[900, 1600\]"),
    "RLE counts of another size": (_set_mask(_first_rle, lambda m: {**m, "counts": "PXn[0"}),
                                   r"\[1\]\.instance_mask\.counts.*runs cover"),
    "RLE counts not a string": (_set_mask(_first_rle, lambda m: {**m, "counts": [3, 4]}),
                                r"\[1\]\.instance_mask\.counts.*compressed RLE string"),
    "RLE counts with a bad character": (_set_mask(_first_rle, lambda m: {**m, "counts": m["counts"] + "~"}),
                                        r"\[1\]\.instance_mask\.counts.*outside"),
    "RLE without size": (_set_mask(_first_rle, lambda m: {"counts": m["counts"]}), r"needs 'size' and 'counts'"),
    "odd polygon": (_set_mask(_first_polygon, lambda m: [m[0][:-1]]), r"\[0\]\.instance_mask\[0\].*flat"),
    "two-point polygon": (_set_mask(_first_polygon, lambda m: [m[0][:4]]), r"\[0\]\.instance_mask\[0\].*>= 3"),
    "polygon of strings": (_set_mask(_first_polygon, lambda m: [["a"] * 6]), r"\[0\]\.instance_mask\[0\]"),
    "mixed list": (_set_mask(_first_polygon, lambda m: [m[0], {"size": [900, 1600], "counts": "PXn[1"}]),
                   r"only polygons or only RLE"),
    "mask of another type": (_set_mask(_first_polygon, lambda m: "polygon"), r"\[0\]\.instance_mask.*got str"),
    "wrong filename": (_set(lambda r: 0, "filename", "samples/CAM_FRONT/other.jpg"), r"\[0\]\.filename.*other\.jpg"),
    "repeated pair": (lambda r: r.append(dict(r[0])), r"\[88\].*repeats the pair of record 0"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_records_fail_naming_the_file_and_field(keyframe, index, tmp_path, case):
    kf, _, _ = keyframe
    edit, pattern = BAD[case]
    records = json.loads(json.dumps(kf.records))
    edit(records)
    path = tmp_path / "nuinsseg.json"
    path.write_text(json.dumps(records))
    with pytest.raises(DataError, match=pattern) as e:
        convert(path, index)
    assert e.value.path == str(path)


def test_bad_tables_fail_naming_the_file(index, tmp_path):
    path = tmp_path / "nuinsseg.json"
    with pytest.raises(DataError, match="file not found"):
        convert(path, index)
    for text, pattern in (("[{", "invalid JSON"), ('{"token": "x"}', "list of records"), ("[]", "no records")):
        path.write_text(text)
        with pytest.raises(DataError, match=pattern):
            convert(path, index)


def test_a_table_of_another_version_is_refused(keyframe, index, tmp_path):
    kf, _, _ = keyframe
    records = [{**r, "sample_data_token": "0" * 32} for r in kf.records]
    path = tmp_path / "nuinsseg.json"
    path.write_text(json.dumps(records))
    with pytest.raises(DataError, match="none of the 88 records joins .*not a keyframe camera image"):
        convert(path, index)


def test_an_unknown_image_is_skipped_by_name(keyframe, index, tmp_path):
    kf, _, _ = keyframe
    records = json.loads(json.dumps(kf.records))
    records[5]["sample_data_token"] = "f" * 32
    path = tmp_path / "nuinsseg.json"
    path.write_text(json.dumps(records))
    _, s = convert(path, index)
    assert [(u.position, u.sample_data_token) for u in s.unjoined] == [(5, "f" * 32), (86, kf.records[86]["sample_data_token"])]
    assert s.masks == 83


def test_rle_run_lengths_match_pycocotools():
    rng = np.random.default_rng(0)
    for t in range(60):
        h, w = (int(v) for v in rng.integers(1, 60, 2))
        m = rng.random((h, w)) < rng.random() if t % 2 else np.zeros((h, w), bool)
        m[rng.integers(0, h):, rng.integers(0, w):] ^= t % 3 == 0
        runs = rle_run_lengths(mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))["counts"].decode())
        np.testing.assert_array_equal(np.repeat(np.arange(len(runs)) % 2, runs).astype(bool), m.ravel(order="F"))
    assert rle_run_lengths(EMPTY_RLE_COUNTS).tolist() == [H * W]     # the sentinel: one run of zeros


# ------------------------------------------------------------------------------------------- oracle painting
def test_oracle_painting_of_the_keyframe_follows_the_masks(keyframe):
    """Points that project into a mask carry its class; points seen outside every mask, background."""
    kf, _, _ = keyframe
    sample = NuScenesReader(kf.root, kf.version, nsweeps=1, use_cache=False).get(kf.sample_token)
    painted = paint(sample.points, views_from_sample(sample, OracleSource(kf.root, kf.version).score_maps(sample)))
    scores = painted[:, 5:]
    # the test's own projection: class bits of the masks each point falls in, over all cameras
    bits = np.zeros(len(sample.points), np.int64)
    seen = np.zeros(len(sample.points), bool)
    for name, cam in sample.cameras.items():
        uv, _, valid = project_points(sample.points, sample.lidar2img(name), cam.width, cam.height, min_depth=1.0)
        col, row = pixel_index(uv).T
        seen |= valid
        for e in (e for e in kf.expected if e.camera == name):
            inside = valid & (col >= e.rect.x1) & (col < e.rect.x2) & (row >= e.rect.y1) & (row < e.rect.y2)
            bits[inside] |= 1 << e.label
    n_classes = np.array([bin(b).count("1") for b in range(1 << 10)])[bits]
    one = n_classes == 1
    label = np.log2(np.where(one, bits, 1)).astype(int)
    background = seen & (bits == 0)
    # 1687 points in masks of one class, 168 in masks of several, 18343 background, 6216 unseen
    assert one.sum() > 1500 and background.sum() > 15000 and (~seen).sum() > 5000, (one.sum(), background.sum())
    np.testing.assert_array_equal(scores.sum(axis=1) > 0, seen)
    np.testing.assert_array_equal(scores[one].argmax(axis=1), label[one] + 1)
    assert (scores[one].max(axis=1) == 1).all()
    assert (scores[background, 0] == 1).all()
    assert (scores[~seen] == 0).all()
    # points in masks of two classes: one of them, never background
    several = n_classes > 1
    won = scores[several].argmax(axis=1) - 1
    assert (won >= 0).all() and ((bits[several] >> won) & 1).all()
    # the counts per class agree: painted vs projected (single-class points)
    painted_as = np.bincount(scores[seen & ~several].argmax(axis=1), minlength=11)
    assert painted_as.tolist() == np.bincount(np.where(one, label + 1, 0)[seen & ~several], minlength=11).tolist()
