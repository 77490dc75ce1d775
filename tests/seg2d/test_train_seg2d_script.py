"""scripts/train_seg2d.py --max-steps: it says where it stopped and prints a command that continues the run."""
from __future__ import annotations

import shlex

from helpers_seg2d import CONFIGS, TINY, TINY_TRAIN
from tests_common import load_script


def test_max_steps_prints_where_it_stopped_and_how_to_continue(seg2d_tiny_world, seg2d_label_cache, tmp_path,
                                                                capsys):
    out = tmp_path / "run"
    args = ["--config", str(CONFIGS / "boxinst.yaml"), "--data", str(seg2d_tiny_world), "--out", str(out),
            "--cache", str(seg2d_label_cache), "--quiet"]
    for kv in [*TINY, *TINY_TRAIN]:
        args += ["--set", kv]
    script = load_script("train_seg2d")
    assert script.main([*args, "--max-steps", "1"]) == 0
    printed = capsys.readouterr().out
    assert "stopped at iteration 1 of 4 (--max-steps)" in printed and not (out / "model_final.pt").exists()
    line = next(ln for ln in printed.splitlines() if ln.startswith("continue with: "))
    command = shlex.split(line.removeprefix("continue with: "))
    assert command[0] == "scripts/train_seg2d.py" and command[-1] == "--resume" and "--max-steps" not in command
    assert script.main(command[1:]) == 0                      # the printed command finishes the run
    assert capsys.readouterr().out.strip().endswith("model_final.pt") and (out / "model_final.pt").is_file()
