"""The test session's caches stay under pytest's temp dirs, not the user's ~/.cache/lidarpaint."""
from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def cache_seen_by_module_fixture() -> str | None:
    """What a module-scoped fixture (a tiny recipe's run, a world's index) sees: it runs before any test's
    monkeypatch."""
    return os.environ.get("LIDARPAINT_CACHE")


def test_a_test_gets_its_own_cache(tmp_path):
    assert Path(os.environ["LIDARPAINT_CACHE"]) == tmp_path / "cache"


def test_module_fixtures_do_not_write_to_the_home_cache(cache_seen_by_module_fixture):
    assert cache_seen_by_module_fixture is not None, "module fixtures would write to ~/.cache/lidarpaint"
    seen = Path(cache_seen_by_module_fixture)
    home = Path.home() / ".cache" / "lidarpaint"
    assert seen != home and home not in seen.parents
    assert seen.name.startswith("session_cache")
