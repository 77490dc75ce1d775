"""Shared fixtures: the real nuScenes keyframe and a small dataset written in the nuScenes schema."""
from __future__ import annotations

import os
from pathlib import Path

# Before torch loads: OpenMP threads that wait passively instead of spinning. make test runs two workers on
# two cores, so a test with 2 intra-op threads shares its cores; spinning threads then starve each other
# (a 2-thread seg2d training ran 2x slower beside one busy core). Results do not depend on it.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import pytest  # noqa: E402

# The real nuScenes keyframe ships with the repository (tests/data/nuscenes_sample, CC BY-NC-SA 4.0; see its
# README), so a clone anywhere finds it and nothing outside the repository is read.
REAL_SAMPLE = Path(__file__).resolve().parent / "data" / "nuscenes_sample"

FIXTURE_VERSION = "v1.0-fixture"


@pytest.fixture(scope="session")
def real_sample_dir() -> Path:
    if not (REAL_SAMPLE / "sample.json").is_file():
        pytest.fail(f"the real nuScenes sample is missing at {REAL_SAMPLE} (it is part of the repository)")
    return REAL_SAMPLE


@pytest.fixture(scope="session")
def fixture_root(tmp_path_factory) -> Path:
    """A 2-scene, 3-samples-per-scene dataset with sweeps, written once per test session (read-only use)."""
    from scenes.fixtures import write_fixture_dataset
    return write_fixture_dataset(tmp_path_factory.mktemp("fixture") / "data", FIXTURE_VERSION, seed=0)


@pytest.fixture()
def fixture_copy(tmp_path, fixture_root) -> Path:
    """A private copy of the fixture, for tests that corrupt it."""
    import shutil
    dst = tmp_path / "data"
    shutil.copytree(fixture_root, dst)
    return dst


@pytest.fixture(scope="session", autouse=True)
def _session_cache(tmp_path_factory):
    """Session- and module-scoped fixtures (a tiny recipe's run, a world's index) run before any test's
    monkeypatch: without this they wrote index and image caches to ~/.cache/lidarpaint, a few new entries per
    run that nothing removed."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("LIDARPAINT_CACHE", str(tmp_path_factory.mktemp("session_cache")))
        yield


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LIDARPAINT_CACHE", str(tmp_path / "cache"))


# Property tests run the same examples on every machine (a CI failure must reproduce locally), with no
# per-example deadline (the first call of a numba kernel compiles). HYPOTHESIS_PROFILE=explore searches anew.
from hypothesis import settings as _hyp_settings  # noqa: E402

_hyp_settings.register_profile("repeatable", derandomize=True, deadline=None, print_blob=True)
_hyp_settings.register_profile("explore", deadline=None, print_blob=True)
_hyp_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))
