"""The tiny synthetic world, generated once per test session (seed 0, one worker, with debug renders)."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
TINY = REPO / "configs" / "world" / "tiny.yaml"


@pytest.fixture(scope="session")
def tiny_cfg():
    from scenes.synthetic.config import load_world_config
    return load_world_config(TINY)


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory, tiny_cfg):
    """(dataroot, summary): summary["generated"][k] holds scene k's stats, "world" and "debug"."""
    from scenes.synthetic.job import generate_dataset
    root = tmp_path_factory.mktemp("synthetic") / "tiny"
    summary = generate_dataset(tiny_cfg, 0, root, workers=1, progress=False, debug=True)
    assert summary["tables_written"]
    return root, summary
