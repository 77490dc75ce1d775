"""scripts/paint_dataset.py on bad input: a truncated camera JPEG under --seg, --oracle with a data root that
does not exist, and a valid keyframe that the min_distance filter empties (counted and printed)."""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from scenes.fixtures import write_fixture_dataset
from scenes.reader import NuScenesReader
from scenes.synthetic import VAL_SPLIT, VERSION

from tests_common import load_script

FIXTURE = "v1.0-fixture"


def _linked_copy(src: Path, dst: Path) -> Path:
    """A copy of a dataset made of hard links (cheap); replace a file before damaging it."""
    shutil.copytree(src, dst, copy_function=os.link)
    return dst


def test_truncated_jpeg_under_seg_is_an_error_naming_the_file(tiny_world_root, tmp_path, capsys):
    torch = pytest.importorskip("torch")
    from seg2d.checkpoint import save_segmenter
    from seg2d.config import Seg2DConfig
    from seg2d.model import build_model
    root = _linked_copy(tiny_world_root, tmp_path / "tiny")
    cam = NuScenesReader(root, VERSION, VAL_SPLIT, nsweeps=1)[0].cameras["CAM_FRONT"]
    data = cam.path.read_bytes()
    cam.path.unlink()
    cam.path.write_bytes(data[:3000])          # the case: the first 3,000 bytes of the JPEG
    torch.manual_seed(0)
    cfg = Seg2DConfig()
    save_segmenter(tmp_path / "seg.pt", build_model(cfg), cfg)
    out = tmp_path / "store"
    rc = load_script("paint_dataset").main(["--data", str(root), "--version", VERSION, "--split", VAL_SPLIT, "--seg",
                         str(tmp_path / "seg.pt"), "--seg-input-scale", "0.25", "--shard", "0/3", "--out", str(out),
                         "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and str(cam.path) in err and "truncated JPEG" in err
    assert not list((out / "samples").glob("*.npy"))  # nothing painted from the grey-filled image


def test_oracle_with_a_missing_dataroot_says_so(tmp_path, capsys):
    missing = tmp_path / "no-such-root"
    rc = load_script("paint_dataset").main(["--data", str(missing), "--version", VERSION, "--split", VAL_SPLIT, "--oracle",
                         "--out", str(tmp_path / "store"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "data root not found" in err and str(missing) in err
    assert "instance_masks.json" not in err


def test_sample_emptied_by_filtering_is_counted_and_printed(tmp_path, capsys):
    from painting.sources import ScoreMapWriter
    root = write_fixture_dataset(tmp_path / "data", FIXTURE, seed=3, scenes=1, samples_per_scene=2,
                                 points_per_sweep=200, image_size=(32, 18))
    reader = NuScenesReader(root, FIXTURE, nsweeps=1)
    writer = ScoreMapWriter(tmp_path / "scores", {"kind": "test-uniform"})
    for s in range(len(reader)):
        for cam in reader.camera_frames(s).values():
            writer.write(cam.token, np.full((11, cam.height, cam.width), 1 / 11, np.float32))
    first = reader[0]
    close = np.zeros((500, 5), np.float32)
    close[:, :2] = np.random.default_rng(0).uniform(-0.9, 0.9, (500, 2))   # a valid cloud, all within 1 m
    close[:, 4] = np.arange(500) % 32
    close.tofile(first.lidar_path)
    out = tmp_path / "store"
    rc = load_script("paint_dataset").main(["--data", str(root), "--version", FIXTURE, "--scores", str(tmp_path / "scores"),
                         "--nsweeps", "1", "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert rc == 0
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["painted"] == 2 and summary["empty_samples"] == 1
    assert "1 sample(s) hold no points" in captured.err and first.token in captured.err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["empty_samples"] == [first.token] and manifest["samples"][first.token]["num_points"] == 0
