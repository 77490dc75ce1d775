"""The writer is deterministic; the reader's index is built once and then served from its cache."""
from __future__ import annotations

import dataclasses
import filecmp

import numpy as np
import pytest

import scenes.index
from scenes import NuScenesReader
from scenes.fixtures import write_fixture_dataset


def _tree(root):
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())


def test_same_seed_gives_byte_identical_dataset(tmp_path):
    a = write_fixture_dataset(tmp_path / "a", seed=7, scenes=1, points_per_sweep=200)
    b = write_fixture_dataset(tmp_path / "b", seed=7, scenes=1, points_per_sweep=200)
    c = write_fixture_dataset(tmp_path / "c", seed=8, scenes=1, points_per_sweep=200)
    assert _tree(a) == _tree(b)
    for rel in _tree(a):
        assert filecmp.cmp(a / rel, b / rel, shallow=False), rel
    assert any(not filecmp.cmp(a / r, c / r, shallow=False) for r in _tree(a) if (c / r).exists())


def test_index_is_cached(fixture_root, tmp_path, monkeypatch):
    first = NuScenesReader(fixture_root, "v1.0-fixture", cache_dir=tmp_path)
    assert list(tmp_path.glob("index-*.npz"))

    def boom(*a, **k):
        raise AssertionError("index rebuilt although the cache is valid")
    monkeypatch.setattr(scenes.index, "build_index", boom)
    second = NuScenesReader(fixture_root, "v1.0-fixture", cache_dir=tmp_path)
    assert second.sample_tokens == first.sample_tokens
    for f in dataclasses.fields(first.index):  # the pickle-free cache round-trips every field exactly
        a, b = getattr(first.index, f.name), getattr(second.index, f.name)
        assert (np.array_equal(a, b, equal_nan=a.dtype.kind == "f") if isinstance(a, np.ndarray) else a == b), f.name


def test_reader_does_not_open_images_or_points_until_asked(fixture_root, tmp_path, monkeypatch):
    import builtins
    opened = []
    real_open = builtins.open
    monkeypatch.setattr(builtins, "open", lambda f, *a, **k: (opened.append(str(f)), real_open(f, *a, **k))[1])
    reader = NuScenesReader(fixture_root, "v1.0-fixture", cache_dir=tmp_path)
    cams = reader.camera_frames(0)
    reader.boxes(0)
    assert not [f for f in opened if f.endswith((".jpg", ".pcd.bin"))]
    assert cams["CAM_FRONT"].image.shape == (90, 160, 3)


def test_split_order_is_scene_then_time(fixture_root, tmp_path):
    r = NuScenesReader(fixture_root, "v1.0-fixture", cache_dir=tmp_path)
    keys = [(s.scene_name, s.timestamp) for s in (r.load(int(i), with_points=False) for i in r._order)]
    assert keys == sorted(keys) and len(r) == 6
    with pytest.raises(IndexError):
        r[6]


def test_atomic_writes_get_normal_permissions(tmp_path):
    import os
    from scenes.fileio import atomic_write_bytes
    atomic_write_bytes(tmp_path / "x.bin", b"abc")
    with open(tmp_path / "y.bin", "wb") as f:
        f.write(b"abc")
    assert os.stat(tmp_path / "x.bin").st_mode & 0o777 == os.stat(tmp_path / "y.bin").st_mode & 0o777
    assert not list(tmp_path.glob("*.tmp"))
