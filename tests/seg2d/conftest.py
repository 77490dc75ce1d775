"""seg2d tests run on shared 2-core machines: one intra-op torch thread per seg2d test, restored after."""
import pytest
import torch


@pytest.fixture(autouse=True)
def _one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
