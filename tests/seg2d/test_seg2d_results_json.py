"""seg2d.ablation.results_json: the published docs/results layout (percent, one value per seed)."""
from __future__ import annotations

import json

import pytest

from scenes.errors import DataError
from seg2d.ablation import merge_results, results_json
from tests_common import load_script

METRICS = ("AP", "AP50", "AP75", "APs", "APm", "APl")


def _run(tmp_path, variant, seed, ap, commit="abc"):
    run = tmp_path / f"{variant}_s{seed}"
    (run / "eval").mkdir(parents=True)
    m = {k: ap + i for i, k in enumerate(METRICS)}
    m.update(variant=variant, seed=seed, git_commit=commit, per_class={"car": ap * 2, "bicycle": None})
    (run / "eval" / "metrics.json").write_text(json.dumps(m))
    return run


def test_rows_hold_one_value_per_seed_in_seed_order(tmp_path):
    runs = [_run(tmp_path, "lwsis", 1, 4.0), _run(tmp_path, "boxinst", 0, 1.0), _run(tmp_path, "lwsis", 0, 3.0),
            _run(tmp_path, "boxinst_pla", 0, 2.0)]
    out = results_json(runs, "seg2d_ablation", "benchmark, world_seed 0")
    assert out["table"] == "seg2d_ablation" and out["unit"] == "percent" and out["commit"] == "abc"
    assert list(out["rows"]) == ["boxinst", "boxinst_pla", "lwsis"]  # Table 4 order, not input order
    lw = out["rows"]["lwsis"]
    assert lw["seeds"] == [0, 1] and lw["AP"] == [3.0, 4.0] and lw["AP75"] == [5.0, 6.0]
    assert lw["per_class"] == {"car": [6.0, 8.0], "bicycle": [None, None]}
    t1 = results_json(runs, "seg2d_table1", "benchmark, world_seed 0")
    assert list(t1["rows"]) == ["boxinst", "lwsis"]  # Table 1 has no boxinst_pla row


def _publish(tmp_path, runs, name="published.json"):
    """A published file from ``runs``, with a key of its own that a merge must keep."""
    out = results_json(runs, "seg2d_ablation", "benchmark, world_seed 0")
    out["superseded"] = {"lwsis_old": {"seeds": [0], "AP": [1.5]}}
    path = tmp_path / name
    path.write_text(json.dumps(out, indent=1))
    return path


def test_merge_adds_rows_in_table_order_and_keeps_the_rest(tmp_path):
    old = tmp_path / "old"
    published = json.loads(_publish(tmp_path, [_run(old, "boxinst", 0, 1.0, "c1"), _run(old, "lwsis", 0, 3.0, "c1")])
                           .read_text())
    new = results_json([_run(tmp_path, "boxinst_gcr_img", 1, 2.5, "c2"), _run(tmp_path, "boxinst_gcr_img", 0, 2.0, "c2")],
                       "seg2d_ablation", "benchmark, world_seed 0")
    merged = merge_results(published, new)
    assert list(merged["rows"]) == ["boxinst", "boxinst_gcr_img", "lwsis"]  # Table 4 order
    assert merged["rows"]["boxinst_gcr_img"]["AP"] == [2.0, 2.5] and merged["rows"]["lwsis"] == published["rows"]["lwsis"]
    assert merged["commit"] == ["c1", "c2"] and merged["superseded"] == published["superseded"]
    assert merged["sources"][:2] == published["sources"] and len(merged["sources"]) == 4


def test_merge_refuses_a_published_row_or_another_world(tmp_path):
    published = json.loads(_publish(tmp_path, [_run(tmp_path / "old", "boxinst", 0, 1.0)]).read_text())
    again = results_json([_run(tmp_path, "boxinst", 1, 1.2)], "seg2d_ablation", "benchmark, world_seed 0")
    with pytest.raises(DataError, match="boxinst already published"):
        merge_results(published, again)
    other = results_json([_run(tmp_path / "w1", "boxinst_pla", 0, 1.2)], "seg2d_ablation", "benchmark, world_seed 1")
    with pytest.raises(DataError, match="world"):
        merge_results(published, other)


def test_eval_script_merges_into_the_published_file_or_writes_nothing(tmp_path):
    script = load_script("eval_seg2d")
    path = _publish(tmp_path, [_run(tmp_path / "old", "boxinst", 0, 1.0)])
    before = path.read_bytes()
    clash = _run(tmp_path / "clash", "boxinst", 1, 1.1)
    args = ["--out", str(tmp_path / "table"), "--results", "seg2d_ablation", "benchmark, world_seed 0",
            "--merge-into", str(path), "--quiet"]
    assert script.main(["--table", str(clash), *args]) != 0
    assert path.read_bytes() == before
    assert script.main(["--table", str(_run(tmp_path, "boxinst_gcr_geo", 0, 2.0)), *args]) == 0
    assert list(json.loads(path.read_text())["rows"]) == ["boxinst", "boxinst_gcr_geo"]
