"""scripts/painted_store_accuracy.py: pooled keyframe-point accuracy of a painted store against the 3D boxes."""
from __future__ import annotations

import functools
import json

import numpy as np

from painting.config import PaintConfig
from painting.job import DatasetSpec, PaintJob, run_job
from painting.metrics import gt_channels, seen_and_argmax
from painting.sources import OracleSource
from painting.store import PaintedStore
from scenes.classes import DETECTION_CLASSES
from scenes.layout import RAW_FIELDS
from scenes.synthetic import VAL_SPLIT, VERSION
from tests_common import load_script


def test_bleed_and_recall_pool_the_keyframe_points(tiny_world_root, tmp_path, capsys):
    spec = DatasetSpec(str(tiny_world_root), VERSION, VAL_SPLIT, nsweeps=3)
    job = PaintJob(spec, str(tmp_path / "oracle"), PaintConfig(),
                   functools.partial(OracleSource, str(tiny_world_root), VERSION), progress=False)
    run_job(job)
    rc = load_script("painted_store_accuracy").main(["--store", str(tmp_path / "oracle"), "--data",
                                                     str(tiny_world_root), "--split", VAL_SPLIT])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["samples"] == 3
    # Recount independently: keyframe points only (time lag 0), against the keyframe boxes.
    store, dataset = PaintedStore(tmp_path / "oracle"), spec.open()
    bg_seen = bg_fg = 0
    for token in store.tokens:
        painted = store.load(token)
        painted = painted[painted[:, RAW_FIELDS.index("time_lag")] == 0]
        gt, _ = gt_channels(painted, dataset.load(token).boxes)
        seen, pred = seen_and_argmax(painted)
        bg_seen += int(((gt == 0) & seen).sum())
        bg_fg += int(((gt == 0) & seen & (pred > 0)).sum())
    assert out["bg_seen"] == bg_seen and out["bg_painted_fg"] == bg_fg
    assert out["bg_bleed"] == round(100.0 * bg_fg / bg_seen, 3)
    # GT masks paint object points right almost always; parallax makes some background bleed.
    assert out["fg_recall"] > 85.0 and 0.0 < out["bg_bleed"] < 20.0
    assert np.isclose(out["fg_precision"], 100.0 * out["pred_fg_right"] / out["pred_fg"], atol=1e-3)
    # per class: the counts add up to the pooled ones, and each ratio is its own counts'
    pc = out["per_class"]
    assert set(pc) == set(DETECTION_CLASSES)
    assert sum(c["seen"] for c in pc.values()) == out["fg_seen"]
    assert sum(c["painted"] for c in pc.values()) == out["pred_fg"]
    for c in pc.values():
        if c["seen"]:
            assert 0.0 <= c["recall"] <= 100.0
    right = sum(c["recall"] * c["seen"] / 100.0 for c in pc.values() if c["seen"])
    assert np.isclose(right, out["fg_right"], rtol=1e-4)
    bg = sum(c["bg_share"] * c["painted"] / 100.0 for c in pc.values() if c["painted"])
    assert np.isclose(bg, out["bg_painted_fg"], rtol=1e-4)
    # the confusion matrix holds every pooled count: its margins and diagonal are the numbers above
    conf = np.asarray(out["confusion"]["counts"])
    assert out["confusion"]["channels"] == ["background", *DETECTION_CLASSES] and conf.shape == (11, 11)
    assert conf[0].sum() == out["bg_seen"] and conf[0, 1:].sum() == out["bg_painted_fg"]
    assert conf[1:].sum() == out["fg_seen"] and np.trace(conf[1:, 1:]) == out["fg_right"]
    assert conf[:, 1:].sum() == out["pred_fg"]
    for i, c in enumerate(DETECTION_CLASSES, start=1):
        assert conf[i].sum() == pc[c]["seen"] and conf[:, i].sum() == pc[c]["painted"]
        assert conf[i, i] == round(pc[c]["recall"] * pc[c]["seen"] / 100.0) if pc[c]["seen"] else conf[i, i] == 0


def test_only_the_split_s_samples_are_pooled_and_a_store_lacking_one_is_named(tiny_world_root, tmp_path, capsys):
    """A store painted over both scenes (a split file), scored on the val split, pools the val samples alone,
    and equals a val-only store's numbers; scored on a split it does not cover, the error names the store."""
    import pytest
    from scenes import NuScenesReader
    from scenes.errors import DataError

    both = tmp_path / "both.json"
    both.write_text(json.dumps(NuScenesReader(tiny_world_root, VERSION, "synthetic_train").index.scene_names))
    script = load_script("painted_store_accuracy")
    outs = {}
    for name, split in (("both", str(both)), ("val", VAL_SPLIT)):
        spec = DatasetSpec(str(tiny_world_root), VERSION, split, nsweeps=1)
        run_job(PaintJob(spec, str(tmp_path / name), PaintConfig(),
                         functools.partial(OracleSource, str(tiny_world_root), VERSION), progress=False))
        assert script.main(["--store", str(tmp_path / name), "--data", str(tiny_world_root), "--split", VAL_SPLIT]) == 0
        outs[name] = json.loads(capsys.readouterr().out)
    assert len(PaintedStore(tmp_path / "both").tokens) == 6 and outs["both"]["samples"] == 3
    assert {k: v for k, v in outs["both"].items() if k != "store"} == {k: v for k, v in outs["val"].items() if k != "store"}
    with pytest.raises(DataError, match="lacks 3 of the 3 samples"):
        script.main(["--store", str(tmp_path / "val"), "--data", str(tiny_world_root), "--split", "synthetic_train"])


def test_bleed_sources_add_up_and_a_reference_takes_its_own(tiny_world_root, tmp_path, capsys):
    """The oracle scored against itself: all its bleed is the reference's; alone, it splits into near and far,
    and a store of other points is refused as a reference, naming it."""
    import pytest
    from scenes import NuScenesReader
    from scenes.errors import DataError

    script = load_script("painted_store_accuracy")
    for name, split, nsweeps, cut in (("oracle", VAL_SPLIT, 1, 1.0), ("oracle3", VAL_SPLIT, 3, 1.0),
                                      ("train", "synthetic_train", 1, 1.0), ("cut", VAL_SPLIT, 1, 3.0)):
        spec = DatasetSpec(str(tiny_world_root), VERSION, split, nsweeps=nsweeps, min_distance=cut)
        run_job(PaintJob(spec, str(tmp_path / name), PaintConfig(),
                         functools.partial(OracleSource, str(tiny_world_root), VERSION), progress=False))
    base = ["--store", str(tmp_path / "oracle"), "--data", str(tiny_world_root), "--split", VAL_SPLIT]
    outs = {}
    for key, extra in (("alone", []), ("self", ["--reference", str(tmp_path / "oracle")]),
                       ("wide", ["--margin", "3"]), ("sky", ["--ground-height", "1e4"]),
                       ("none", ["--ground-height=-1e4"])):
        assert script.main(base + extra) == 0
        outs[key] = json.loads(capsys.readouterr().out)
    alone, itself, wide = (outs[k]["bleed_sources"] for k in ("alone", "self", "wide"))
    total = outs["alone"]["bg_painted_fg"]
    assert total > 0 and set(alone["counts"]) == {"near", "far"}
    assert sum(alone["counts"].values()) == total == sum(itself["counts"].values()) == itself["counts"]["reference"]
    assert np.isclose(sum(alone["percent_of_bg_seen"].values()), outs["alone"]["bg_bleed"], atol=2e-3)
    assert wide["counts"]["near"] >= alone["counts"]["near"] and wide["margin_m"] == 3.0
    # the ground split: a subset per source; every point is below 10 km and none below -10 km
    assert all(alone["on_ground"]["counts"][n] <= c for n, c in alone["counts"].items())
    assert outs["sky"]["bleed_sources"]["on_ground"]["counts"] == alone["counts"]
    assert set(outs["none"]["bleed_sources"]["on_ground"]["counts"].values()) == {0}
    # recount the ground bleed independently: keyframe points below 0.3 m in the ego frame
    reader, store, ground = NuScenesReader(tiny_world_root, VERSION, VAL_SPLIT), PaintedStore(tmp_path / "oracle"), 0
    for token in reader.sample_tokens:
        sample = reader.load(reader.index.sample_lookup[token], with_points=False)
        painted = store.load(token)
        painted = painted[painted[:, RAW_FIELDS.index("time_lag")] == 0]
        gt, _ = gt_channels(painted, sample.boxes)
        seen, pred = seen_and_argmax(painted)
        ego = np.c_[painted[:, :3], np.ones(len(painted))] @ sample.lidar2ego.T
        ground += int(((gt == 0) & seen & (pred > 0) & (ego[:, 2] < 0.3)).sum())
    assert sum(alone["on_ground"]["counts"].values()) == ground > 0
    # the 3-sweep store has the same keyframe points, so it is a valid reference; one of another split is not
    assert script.main(base + ["--reference", str(tmp_path / "oracle3")]) == 0
    assert json.loads(capsys.readouterr().out)["bleed_sources"]["counts"]["reference"] == total
    with pytest.raises(DataError, match=r"train.*lacks 3 of the 3 samples"):
        script.main(base + ["--reference", str(tmp_path / "train")])
    # a store painted with another near-range cut holds other points: refused, naming it and the sample
    with pytest.raises(DataError, match=r"cut.*sample \w+: its \d+ keyframe points are not the store's"):
        script.main(base + ["--reference", str(tmp_path / "cut")])


def test_in_view_rates_keep_the_points_a_filter_refuses(tiny_world_root, tmp_path, capsys):
    """Without a filter the points in view are the seen ones; with the occlusion filter the seen set shrinks
    but the points in view stay those of the unfiltered store, so the in-view rates count refused points as
    painted nothing."""
    from painting.config import load_paint_config

    script = load_script("painted_store_accuracy")
    outs = {}
    for name, cfg in (("plain", PaintConfig()), ("occ", load_paint_config(None, ["occlusion.enabled=true"]))):
        spec = DatasetSpec(str(tiny_world_root), VERSION, VAL_SPLIT, nsweeps=1)
        run_job(PaintJob(spec, str(tmp_path / name), cfg,
                         functools.partial(OracleSource, str(tiny_world_root), VERSION), progress=False))
        assert script.main(["--store", str(tmp_path / name), "--data", str(tiny_world_root), "--split", VAL_SPLIT]) == 0
        outs[name] = json.loads(capsys.readouterr().out)
    plain, occ = outs["plain"], outs["occ"]
    assert plain["in_view"]["min_depth_m"] == 1.0
    assert (plain["in_view"]["bg_in_view"], plain["in_view"]["fg_in_view"]) == (plain["bg_seen"], plain["fg_seen"])
    assert plain["in_view"]["bg_bleed"] == plain["bg_bleed"] and plain["in_view"]["fg_recall"] == plain["fg_recall"]
    assert (occ["in_view"]["bg_in_view"], occ["in_view"]["fg_in_view"]) == (plain["bg_seen"], plain["fg_seen"])
    assert occ["bg_seen"] < plain["bg_seen"]                      # the filter refuses some points here
    assert occ["in_view"]["bg_bleed"] == round(100.0 * occ["bg_painted_fg"] / plain["bg_seen"], 3)
    assert occ["in_view"]["fg_recall"] == round(100.0 * occ["fg_right"] / plain["fg_seen"], 3) <= occ["fg_recall"]
