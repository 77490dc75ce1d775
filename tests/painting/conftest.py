"""Painting test fixtures: the real keyframe with box-shaped score maps, and the tiny synthetic world."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def real_boxes(real_sample_dir):
    """(sample, camera_boxes, box-shaped full-resolution score maps per camera)."""
    from painting.sources import boxes_to_score_maps
    from scenes.sample_json import load_sample_json
    sample, cam_boxes = load_sample_json(real_sample_dir)
    maps = {}
    for name, cam in sample.cameras.items():
        bs = cam_boxes[name]
        maps[name] = boxes_to_score_maps(np.array([b.bbox_xyxy for b in bs]).reshape(-1, 4),
                                         np.array([b.label for b in bs], np.int64), np.array([b.depth for b in bs]),
                                         cam.width, cam.height)
    return sample, cam_boxes, maps


@pytest.fixture(scope="session")
def tiny_world_root(tmp_path_factory) -> Path:
    """The tiny synthetic world (configs/world/tiny.yaml, seed 0): 2 scenes x 3 keyframes, with GT masks."""
    from scenes.synthetic.config import load_world_config
    from scenes.synthetic.job import generate_dataset
    root = tmp_path_factory.mktemp("painting_tiny") / "tiny"
    summary = generate_dataset(load_world_config(REPO / "configs" / "world" / "tiny.yaml"), 0, root, workers=1,
                               progress=False)
    assert summary["tables_written"]
    return root
