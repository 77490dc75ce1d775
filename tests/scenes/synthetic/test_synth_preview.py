"""``make_synthetic.py --preview`` on an existing world: resumes instantly and writes the picture."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2

REPO = Path(__file__).resolve().parents[3]
TINY = REPO / "configs" / "world" / "tiny.yaml"


def test_preview_png(tiny_world, tiny_cfg, tmp_path):
    root = tiny_world[0]
    before = (root / "v1.0-synthetic" / "sample_annotation.json").read_bytes()
    png = tmp_path / "preview.png"
    subprocess.run([sys.executable, str(REPO / "scripts" / "make_synthetic.py"), "--config", str(TINY), "--seed", "0",
                    "--out", str(root), "--quiet", "--preview", str(png)], check=True, capture_output=True)
    assert (root / "v1.0-synthetic" / "sample_annotation.json").read_bytes() == before
    img = cv2.imread(str(png))
    h, w = 2 * tiny_cfg.camera.height, 3 * tiny_cfg.camera.width + 2 * tiny_cfg.camera.height
    assert img.shape == (h, w, 3)
    assert img.std() > 20  # a picture, not a blank canvas
