"""A file that is not a det3d checkpoint (pickled code, a torn file, another program's payload) is a DataError
naming the path and what was expected: no code runs, and no advice to load it with weights_only=False."""
from __future__ import annotations

import pytest
import torch

from det3d.train import read_detector
from scenes.errors import DataError

from tests_common import CodePlant


def test_pickled_os_system_is_refused_naming_the_file(tmp_path):
    path, marker = tmp_path / "model.pt", tmp_path / "code-ran"
    torch.save({"format": 1, "model": CodePlant(marker)}, path)
    with pytest.raises(DataError) as e:
        read_detector(path)
    msg = str(e.value)
    assert e.value.path == str(path) and "det3d checkpoint" in msg and "posix.system" in msg
    assert "weights_only=False" not in msg and "weights_only` set to `False" not in msg
    assert e.value.__cause__ is None and e.value.__suppress_context__  # no torch traceback chained to it
    assert not marker.exists()


@pytest.mark.parametrize("content", [b"", b"hello", b"PK\x03\x04 torn zip"])
def test_torn_or_foreign_files_name_the_path(tmp_path, content):
    path = tmp_path / "model.pt"
    path.write_bytes(content)
    with pytest.raises(DataError, match="not a valid det3d checkpoint") as e:
        read_detector(path)
    assert e.value.path == str(path)


def test_a_plain_payload_without_our_keys(tmp_path):
    path = tmp_path / "weights.pt"
    torch.save({"weight": torch.zeros(2)}, path)
    with pytest.raises(DataError, match=r"not a det3d checkpoint: it has none of the keys 'schema_version'.*"
                                         r"its keys are \['weight'\]") as e:
        read_detector(path)
    assert e.value.path == str(path)
