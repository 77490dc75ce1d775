"""seg2d.ablation.results_json: the published docs/results layout (percent, one value per seed)."""
from __future__ import annotations

import json

from seg2d.ablation import results_json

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
