"""seg2d tests run on shared 2-core machines: one intra-op torch thread per seg2d test, restored after."""
import pytest
import torch


@pytest.fixture(autouse=True)
def _one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def seg2d_tiny_world(tmp_path_factory):
    """The tiny synthetic world (configs/world/tiny.yaml, seed 0): 1 train + 1 val scene of 3 keyframes, 320x180."""
    from pathlib import Path

    from scenes.synthetic.config import load_world_config
    from scenes.synthetic.job import generate_dataset

    repo = Path(__file__).resolve().parents[2]
    root = tmp_path_factory.mktemp("seg2d_tiny") / "tiny"
    summary = generate_dataset(load_world_config(repo / "configs" / "world" / "tiny.yaml"), 0, root, workers=1,
                               progress=False)
    assert summary["tables_written"]
    return root


@pytest.fixture(scope="session")
def seg2d_label_cache(tmp_path_factory):
    """One prepared-image cache for the whole session (the per-test LIDARPAINT_CACHE would redo it per test)."""
    return tmp_path_factory.mktemp("seg2d_label_cache")
