"""A file that is not a seg2d checkpoint is a DataError naming the path and what was expected; no code runs."""
from __future__ import annotations

import pytest
import torch

from scenes.errors import DataError
from seg2d.checkpoint import load_segmenter

from tests_common import CodePlant


def test_pickled_os_system_is_refused_naming_the_file(tmp_path):
    path, marker = tmp_path / "seg.pt", tmp_path / "code-ran"
    torch.save({"state_dict": CodePlant(marker), "config": {}}, path)
    with pytest.raises(DataError) as e:
        load_segmenter(path)
    msg = str(e.value)
    assert e.value.path == str(path) and "seg2d checkpoint" in msg and "weights_only=False" not in msg
    assert not marker.exists()


@pytest.mark.parametrize("payload, message", [([1, 2], "holds a list"), ({"model": {}}, "none of the keys"),
                                              ({"state_dict": {}}, r"lacks \['config'\]")])
def test_foreign_payloads(tmp_path, payload, message):
    path = tmp_path / "seg.pt"
    torch.save(payload, path)
    with pytest.raises(DataError, match=message) as e:
        load_segmenter(path)
    assert e.value.path == str(path)


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match="seg2d checkpoint not found"):
        load_segmenter(tmp_path / "nope.pt")
