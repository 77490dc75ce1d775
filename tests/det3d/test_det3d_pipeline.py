"""End to end: the tiny world overfit (the whole chain learns: >= 0.9 mAP with our nuScenes metric on
the training keyframes), and the train script on painted input from a real painting store."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from det3d.config import load_detector_config
from det3d.eval import read_results
from det3d.pipeline import DataSpec, evaluate_detector, load_model, train_detector
from det3d_testlib import write_box_world, write_painted_store
from scenes.reader import NuScenesReader

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "configs" / "det3d"


@pytest.fixture(scope="module")
def tiny_world(tmp_path_factory):
    from scenes.synthetic.config import load_world_config
    from scenes.synthetic.job import generate_dataset
    root = tmp_path_factory.mktemp("det3d_tiny") / "tiny"
    assert generate_dataset(load_world_config(REPO / "configs" / "world" / "tiny.yaml"), 0, root, workers=1,
                            progress=False)["tables_written"]
    return root


@pytest.mark.slow
def test_overfit_tiny_world(tiny_world, tmp_path):
    from scenes.synthetic import TRAIN_SPLIT, VERSION
    cfg = load_detector_config(CONFIGS / "synthetic_tiny.yaml")
    spec = DataSpec(str(tiny_world), VERSION, TRAIN_SPLIT)
    result = train_detector(cfg, spec, tmp_path / "run")
    assert result.finished
    summary = evaluate_detector(load_model(tmp_path / "run" / "model.pt"), spec, tmp_path / "run", progress=False)
    assert summary["mean_ap"] >= 0.9, summary["mean_dist_aps"]
    # the official results file is complete and valid, and the metrics file matches it
    reader = NuScenesReader(tiny_world, VERSION, TRAIN_SPLIT, cameras=())
    preds, meta = read_results(tmp_path / "run" / f"results_{TRAIN_SPLIT}.json", reader.sample_tokens)
    assert meta["use_lidar"] and not meta["use_camera"] and len(preds) > 0
    saved = json.loads((tmp_path / "run" / f"metrics_{TRAIN_SPLIT}.json").read_text())
    assert saved["mean_ap"] == pytest.approx(summary["mean_ap"])
    # predictions are global-frame boxes near the global GT
    gt = reader[0].boxes.transform(reader[0].lidar2global)
    p0 = preds.translation[preds.sample_idx == 0]
    near = np.linalg.norm(p0[:, None, :2] - gt.centers[None, :, :2], axis=2).min(axis=0)
    assert np.median(near[reader[0].boxes.num_lidar_pts > 20]) < 0.5


def test_train_script_on_painted_store(tmp_path):
    version = "v1.0-fixture"
    data = write_box_world(tmp_path / "data", version, seed=3, samples_per_scene=3)
    for split in ("fixture_train", "fixture_val"):
        write_painted_store(tmp_path / "painted" / split, NuScenesReader(data, version, split, nsweeps=1, cameras=()), split)
    from det3d_testlib import SMALL_CFG
    import yaml
    cfg = {**SMALL_CFG, "points": {"channels": 16, "nsweeps": 1},
           "augment": {"gt_sampling": True, "gt_sample_counts": {"car": 4}}, "train": {**SMALL_CFG["train"], "epochs": 1}}
    (tmp_path / "painted.yaml").write_text(yaml.safe_dump(cfg))
    args = [sys.executable, str(REPO / "scripts" / "train_det3d.py"), "--config", str(tmp_path / "painted.yaml"),
            "--data", str(data), "--version", version, "--train-split", "fixture_train", "--val-split", "fixture_val",
            "--out", str(tmp_path / "run")]
    # painted config without a store: a clear error naming the key
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "points.channels" in r.stderr
    r = subprocess.run(args + ["--painted", str(tmp_path / "painted")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    out = tmp_path / "run"
    assert (out / "model.pt").is_file() and (out / "config.yaml").is_file()
    run = json.loads((out / "run.json").read_text())
    assert run["epochs_done"] == 1 and run["commit"] and "mean_ap" in run
    # run.json names its input: the training split and the painting store that covered it
    assert run["input"]["split"] == "fixture_train" and run["val_split"] == "fixture_val"
    assert run["input"]["painted"]["store"] == str((tmp_path / "painted" / "fixture_train").resolve())
    preds, meta = read_results(out / "results_fixture_val.json")
    assert meta["use_camera"] and meta["use_lidar"]
    # the GT database was cut from the painted training clouds: every object point carries scores
    from det3d.gt_sampling import GTDatabase
    db = GTDatabase.load(out / "gt_database")
    assert db.channels == 16 and len(db) > 0
    assert np.allclose(np.asarray(db.points[:, 5:]).sum(axis=1), 1.0)
    assert (np.asarray(db.points[:, 6:]).sum(axis=1) > 0.99).mean() > 0.9       # mostly foreground-painted


def test_gt_database_is_rebuilt_when_the_store_at_its_path_is_repainted(tmp_path):
    """The recipe repaints a store in place when its source changes (the old one moves to .old); the GT
    database of the painted rows is keyed on the store's config hash, not only its path, so the objects it
    pastes carry the new scores, and an unchanged store reuses the database."""
    import yaml

    from det3d.gt_sampling import GTDatabase
    from det3d.pipeline import open_painted, open_reader, prepare_gt_database
    from det3d_testlib import SMALL_CFG
    from painting.store import PaintedStore
    from trainbase.distributed import DistInfo

    version = "v1.0-fixture"
    data = write_box_world(tmp_path / "data", version, seed=3, samples_per_scene=3)
    reader = NuScenesReader(data, version, "fixture_train", nsweeps=1, cameras=())
    store = write_painted_store(tmp_path / "painted" / "fixture_train", reader, "fixture_train")
    (tmp_path / "c.yaml").write_text(yaml.safe_dump({**SMALL_CFG, "points": {"channels": 16, "nsweeps": 1},
                                                     "augment": {"gt_sampling": True, "gt_sample_counts": {"car": 4}}}))
    cfg = load_detector_config(tmp_path / "c.yaml")
    spec = DataSpec(str(data), version, "fixture_train", str(tmp_path / "painted"))

    def build():
        r = open_reader(spec, cfg)
        db = prepare_gt_database(cfg, r, open_painted(spec, r, cfg), tmp_path / "db", DistInfo(), spec)
        return GTDatabase.read_meta(tmp_path / "db")["key"], np.asarray(db.points[:, 5:]).copy()

    key0, scores0 = build()
    assert build()[0] == key0                          # same store: reused
    # repaint in place: same path, another score source, every point's scores moved to background
    from painting.store import make_header, write_manifest, write_sample_file
    header = make_header(reader.dataroot, reader.version, "fixture_train", reader.nsweeps, reader.min_distance, [],
                         {"kind": "det3d-test-background"}, {}, reader.sample_tokens)
    old = PaintedStore(store)
    assert header["config_hash"] != old.config_hash
    for token in reader.sample_tokens:
        pts = old.load(token).copy()
        pts[:, 5], pts[:, 6:] = 1.0, 0.0
        rec = write_sample_file(store, token, pts, header["config_hash"])
        header["samples"][token] = {k: rec[k] for k in ("file", "sha256", "num_points", "bytes")}
    write_manifest(store, header)
    key1, scores1 = build()
    assert key1 != key0
    assert (scores0[:, 1:].sum(axis=1) > 0.99).mean() > 0.9 and np.all(scores1[:, 0] == 1.0)
