"""scripts/seg2d_paint_threshold.py: painting's min_score and cross-class suppression against the 3D boxes, on
the tiny world's val scene."""
from __future__ import annotations

import json

from scenes.synthetic import VAL_SPLIT, VERSION
from tests_common import load_script

from helpers_seg2d import tiny_config, tiny_model

# An untrained model whose every location starts confident (prior_prob), and score_thresh 0 keeps them: its
# instances paint points foreground at the low thresholds, inside and outside the boxes
ACCEPTING = ("fcos.score_thresh=0.0", "fcos.max_detections=20", "fcos.prior_prob=0.999")


def test_counts_per_threshold_obey_the_score_rule(seg2d_tiny_world, tmp_path, capsys):
    from seg2d.checkpoint import save_segmenter

    save_segmenter(tmp_path / "seg.pt", tiny_model("lwsis", ACCEPTING), tiny_config("lwsis", ACCEPTING), {})
    rc = load_script("seg2d_paint_threshold").main([
        "--ckpt", str(tmp_path / "seg.pt"), "--data", str(seg2d_tiny_world), "--version", VERSION,
        "--split", VAL_SPLIT, "--thresholds", "0.0", "0.05", "1.1", "--cross-class-ious", "1.0", "0.3", "--out", str(tmp_path / "out"), "--threads", "1"])
    assert rc == 0
    doc = json.loads((tmp_path / "out" / "paint_threshold.json").read_text())
    assert doc["samples"] == 3 and doc["split"] == VAL_SPLIT and (tmp_path / "out" / "paint_threshold.png").is_file()
    assert "**best balance**" in capsys.readouterr().out
    for occ in ("occlusion off", "occlusion on"):
        rows = sorted((r for r in doc["rows"] if r["occlusion"] == occ and r["cross_class_iou"] == 1.0),
                      key=lambda r: r["min_score"])
        assert [r["min_score"] for r in rows] == [0.0, 0.05, 1.1]
        # which points a camera sees does not depend on the scores
        assert len({(r["bg_seen"], r["fg_seen"]) for r in rows}) == 1 and rows[0]["bg_seen"] > 0
        # a higher threshold only removes instances, so a point painted foreground at t was so at every lower t
        assert rows[0]["bg_fg"] >= rows[1]["bg_fg"] >= rows[2]["bg_fg"]
        assert rows[0]["bg_fg"] > 0 and rows[0]["fg_right"] > 0          # the confident masks paint
        assert rows[2]["bg_fg"] == 0 and rows[2]["fg_right"] == 0         # no score reaches 1.1: all background
        assert rows[2]["bg_bleed"] == 0.0 and rows[2]["balanced"] == 50.0
        # background only; with the filter on, the occluded points are in view but painted nothing (score 0)
        assert rows[2]["fg_own_score"] == 0.0
        assert abs(rows[2]["bg_score"] - 100.0) < 1e-6 if occ == "occlusion off" else 50 < rows[2]["bg_score"] < 100
        r = rows[0]
        assert abs(r["bg_bleed"] - 100 * r["bg_fg"] / r["bg_seen"]) < 1e-9
        assert abs(r["balanced"] - (r["fg_recall"] + 100 - r["bg_bleed"]) / 2) < 1e-9
        assert r["fg_right"] + r["fg_other_class"] <= r["fg_seen"] and r["fg_other_class"] > 0  # classes overlap here
        assert abs(r["fg_other"] - 100 * r["fg_other_class"] / r["fg_seen"]) < 1e-9
        assert 0 < r["fg_own_score"] < 100
        assert abs(r["soft_balanced"] - (r["fg_own_score"] + r["bg_score"]) / 2) < 1e-9
        # fewer instances leave less foreground mass, so the background score can only grow with t
        assert rows[0]["bg_score"] <= rows[1]["bg_score"] + 1e-9 <= rows[2]["bg_score"] + 2e-9
        # suppression also only removes instances: never more background painted foreground, same points seen
        sup = {x["min_score"]: x for x in doc["rows"] if x["occlusion"] == occ and x["cross_class_iou"] == 0.3}
        for r in rows:
            s = sup[r["min_score"]]
            assert (s["bg_seen"], s["fg_seen"]) == (r["bg_seen"], r["fg_seen"]) and s["bg_fg"] <= r["bg_fg"]
        assert sup[0.0]["bg_fg"] < rows[0]["bg_fg"]  # and here it removes some
    # painting nothing (balance 50%) beats painting everything foreground (bleed 100%)
    assert doc["best_balance"]["occlusion off"]["min_score"] == 1.1
    assert doc["best_balance"]["occlusion on"]["min_score"] == 1.1


def _swept_rows(world, tmp_path, *axis: str) -> list[dict]:
    """The rows of a sweep at min_score 0 over ``axis`` (a flag and its values) with the accepting model."""
    from seg2d.checkpoint import save_segmenter

    save_segmenter(tmp_path / "seg.pt", tiny_model("lwsis", ACCEPTING), tiny_config("lwsis", ACCEPTING), {})
    rc = load_script("seg2d_paint_threshold").main([
        "--ckpt", str(tmp_path / "seg.pt"), "--data", str(world), "--version", VERSION,
        "--split", VAL_SPLIT, "--thresholds", "0.0", *axis, "--out", str(tmp_path / "out"), "--threads", "1"])
    assert rc == 0
    return json.loads((tmp_path / "out" / "paint_threshold.json").read_text())["rows"]


def test_the_depth_gate_refuses_points_without_changing_what_is_in_view(seg2d_tiny_world, tmp_path):
    rows = _swept_rows(seg2d_tiny_world, tmp_path, "--depth-gate-margins", "off", "0", "1000")
    for occ in ("occlusion off", "occlusion on"):
        by = {r["depth_gate"]: r for r in rows if r["occlusion"] == occ}
        assert set(by) == {None, 0.0, 1000.0}
        # the denominators are the points in view, gated or not
        assert len({(r["bg_seen"], r["fg_seen"]) for r in by.values()}) == 1
        # a gate only refuses points: never more painted foreground, and at 0 m it refuses some here
        assert by[0.0]["bg_fg"] < by[None]["bg_fg"] and by[0.0]["fg_right"] <= by[None]["fg_right"]
        assert by[0.0]["bg_fg"] <= by[1000.0]["bg_fg"] <= by[None]["bg_fg"]


def test_a_bad_depth_gate_margin_is_refused_by_name(capsys):
    import pytest

    with pytest.raises(SystemExit) as e:
        load_script("seg2d_paint_threshold").main(["--ckpt", "x.pt", "--data", "d", "--split", "s", "--out", "o",
                                                   "--depth-gate-margins", "off", "-1"])
    assert e.value.code == 2 and "--depth-gate-margins" in capsys.readouterr().err


def test_the_ground_filter_only_drops_instances(seg2d_tiny_world, tmp_path):
    rows = _swept_rows(seg2d_tiny_world, tmp_path, "--ground-heights", "off", "0", "100")
    for occ in ("occlusion off", "occlusion on"):
        by = {r["ground_height"]: r for r in rows if r["occlusion"] == occ}
        assert set(by) == {None, 0.0, 100.0}
        assert len({(r["bg_seen"], r["fg_seen"]) for r in by.values()}) == 1
        # nothing lies below the ground: the filter at 0 m changes nothing
        assert {k: v for k, v in by[0.0].items() if k != "ground_height"} == \
            {k: v for k, v in by[None].items() if k != "ground_height"}
        # at 100 m every instance with points in its mask goes: less painted foreground
        assert by[100.0]["bg_fg"] < by[None]["bg_fg"] and by[100.0]["fg_right"] <= by[None]["fg_right"]
