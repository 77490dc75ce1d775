"""scripts/publish_painting_bleed.py: painted stores' accuracy into the results layout, and the published file."""
from __future__ import annotations

import functools
import json
from pathlib import Path

from painting.config import PaintConfig, load_paint_config
from painting.job import DatasetSpec, PaintJob, run_job
from painting.sources import OracleSource
from scenes.synthetic import VAL_SPLIT, VERSION
from tests_common import load_script

REPO = Path(__file__).resolve().parents[2]


def _scored(world, tmp_path, capsys, name: str, cfg: PaintConfig) -> Path:
    """An oracle store of the val split painted with ``cfg``, scored; the path of its saved accuracy JSON."""
    spec = DatasetSpec(str(world), VERSION, VAL_SPLIT, nsweeps=1)
    run_job(PaintJob(spec, str(tmp_path / name), cfg, functools.partial(OracleSource, str(world), VERSION),
                     progress=False))
    assert load_script("painted_store_accuracy").main(["--store", str(tmp_path / name), "--data", str(world),
                                                       "--split", VAL_SPLIT]) == 0
    out = tmp_path / f"{name}.json"
    out.write_text(capsys.readouterr().out)
    return out


def test_rows_carry_each_seed_s_numbers_and_the_store_s_identity(tiny_world_root, tmp_path, capsys):
    plain = _scored(tiny_world_root, tmp_path, capsys, "plain", PaintConfig())
    occ = _scored(tiny_world_root, tmp_path, capsys, "occ", load_paint_config(None, ["occlusion.enabled=true"]))
    out = tmp_path / "bleed.json"
    script = load_script("publish_painting_bleed")
    assert script.main(["--row", "oracle", VAL_SPLIT, "-", str(plain), "--row", "twice", VAL_SPLIT, "0", str(plain),
                        "--row", "twice", VAL_SPLIT, "1", str(plain), "--note", "test", "--out", str(out)]) == 0
    assert script.main(["--row", "oracle_occlusion", VAL_SPLIT, "-", str(occ), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["table"] == "painting_bleed" and doc["unit"] == "percent" and doc["note"] == "test"
    assert set(doc["rows"]) == {"oracle", "twice", "oracle_occlusion"}      # a later call adds, keeps the others
    acc_plain, acc_occ = json.loads(plain.read_text()), json.loads(occ.read_text())
    row = doc["rows"]["oracle"]
    assert row["seeds"] == [None] and row["split"] == VAL_SPLIT and row["nsweeps"] == 1
    assert row["source"]["kind"] == "oracle" and not row["occlusion_filter"]
    assert row["bg_bleed"] == [acc_plain["bg_bleed"]] and row["fg_recall"] == [acc_plain["fg_recall"]]
    assert row["bg_bleed_in_view"] == [acc_plain["in_view"]["bg_bleed"]] and "bleed_sources" not in row
    assert doc["rows"]["twice"]["seeds"] == [0, 1] and doc["rows"]["twice"]["bg_bleed"] == 2 * [acc_plain["bg_bleed"]]
    filtered = doc["rows"]["oracle_occlusion"]
    assert filtered["occlusion_filter"] and filtered["fg_recall_in_view"] == [acc_occ["in_view"]["fg_recall"]]
    assert all("/" not in str(v) for v in filtered["source"].values())      # no local paths


def test_unlike_stores_in_one_row_and_old_scores_are_refused_by_name(tiny_world_root, tmp_path, capsys):
    plain = _scored(tiny_world_root, tmp_path, capsys, "plain", PaintConfig())
    occ = _scored(tiny_world_root, tmp_path, capsys, "occ", load_paint_config(None, ["occlusion.enabled=true"]))
    script = load_script("publish_painting_bleed")
    out = tmp_path / "bleed.json"
    assert script.main(["--row", "mixed", VAL_SPLIT, "0", str(plain), "--row", "mixed", VAL_SPLIT, "1", str(occ),
                        "--out", str(out)]) == 2
    assert "painted alike" in capsys.readouterr().err and not out.exists()
    old = json.loads(plain.read_text())
    del old["in_view"]
    (tmp_path / "old.json").write_text(json.dumps(old))
    assert script.main(["--row", "old", VAL_SPLIT, "0", str(tmp_path / "old.json"), "--out", str(out)]) == 2
    assert "in_view" in capsys.readouterr().err and not out.exists()


def test_the_published_file_keeps_the_layout():
    doc = json.loads((REPO / "docs" / "results" / "painting_bleed.json").read_text())
    assert doc["table"] == "painting_bleed" and doc["unit"] == "percent" and doc["commit"]
    for name, row in doc["rows"].items():
        n = len(row["seeds"])
        for key in ("bg_bleed", "fg_recall", "fg_precision", "bg_bleed_in_view", "fg_recall_in_view", "samples"):
            assert len(row[key]) == n, (name, key)
        assert all(0.0 <= v <= 100.0 for k in ("bg_bleed", "fg_recall", "bg_bleed_in_view") for v in row[k])
        # refused points only add to the in-view denominators: the in-view rates never exceed the painted ones
        assert all(a <= b + 1e-9 for a, b in zip(row["bg_bleed_in_view"], row["bg_bleed"])), name
        for s, vals in row.get("bleed_sources", {}).items():
            assert len(vals) == n, (name, s)
        if "bleed_sources" in row:   # the sources add up to the bleed
            sums = [sum(v) for v in zip(*row["bleed_sources"].values())]
            assert all(abs(a - b) < 0.01 for a, b in zip(sums, row["bg_bleed"])), name
