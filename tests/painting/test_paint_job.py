"""The dataset job and the painted store: resume after SIGKILL, shards, workers, configuration changes."""
from __future__ import annotations

import functools
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from painting.config import PaintConfig
from painting.job import DatasetSpec, PaintJob, run_job
from painting.sources import DirectorySource, ScoreMapWriter
from painting.reference import reference_decode, reference_encode
from painting.store import POINT_DTYPE, PaintedStore, decode_painted, encode_painted
from scenes.errors import DataError
from scenes.fixtures import write_fixture_dataset
from scenes.layout import NUM_SCORE_CHANNELS, PAINTED_DIMS, SCORES_START
from scenes.reader import NuScenesReader
from tests_common import child_pids, load_script, pid_alive

REPO = Path(__file__).resolve().parents[2]
VERSION = "v1.0-fixture"


def _write_random_scores(root: Path, out: Path, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    writer = ScoreMapWriter(out, {"kind": "test-random", "seed": seed})
    reader = NuScenesReader(root, VERSION, nsweeps=1)
    for s in range(len(reader.index.sample_tokens)):
        for cam in reader.camera_frames(s).values():
            m = rng.random((11, -(-cam.height // 2), -(-cam.width // 2)), dtype=np.float32) ** 3
            writer.write(cam.token, m / m.sum(axis=0))
    return out


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A 10-sample fixture dataset, its score maps, and one uninterrupted painting of it."""
    base = tmp_path_factory.mktemp("paintjob")
    root = write_fixture_dataset(base / "data", VERSION, seed=1, scenes=2, samples_per_scene=5)
    scores = _write_random_scores(root, base / "scores")
    ref = base / "reference"
    report = run_job(_job(root, scores, ref))
    assert report.painted == report.total == 10
    return root, scores, ref


def _job(root, scores, out, **kw) -> PaintJob:
    return PaintJob(DatasetSpec(str(root), VERSION, kw.pop("split", None), 10, 1.0), str(out),
                    kw.pop("paint", PaintConfig()), functools.partial(DirectorySource, str(scores)),
                    progress=False, **kw)


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_store_holds_the_readers_points_exactly(world):
    root, _, ref = world
    store = PaintedStore(ref, version=VERSION, nsweeps=10, min_distance=1.0)
    reader = NuScenesReader(root, VERSION, nsweeps=10, min_distance=1.0)
    assert store.complete and store.tokens == reader.sample_tokens
    for token in store.tokens:
        painted = store.load(token, verify=True)
        points = reader.get(token).points
        assert painted.dtype == np.float32 and painted.shape == (len(points), 16)
        assert np.array_equal(painted[:, :5].view(np.uint32), points.view(np.uint32))
        seen = painted[:, 5:].sum(axis=1) > 0
        np.testing.assert_allclose(painted[seen, 5:].sum(axis=1), 1.0, atol=1e-6)
        assert (painted[~seen, 5:] == 0).all() and seen.mean() > 0.2
    assert sorted(_tree(ref)) == [".lock", "manifest.json"] + [f"samples/{t}.npy" for t in sorted(store.tokens)]


def test_rerun_skips_and_a_config_change_repaints(world, tmp_path):
    root, scores, ref = world
    out = tmp_path / "store"
    shutil.copytree(ref, out)
    again = run_job(_job(root, scores, out))
    assert again.painted == 0 and again.skipped == 10
    assert _tree(out) == _tree(ref)
    mean = run_job(_job(root, scores, out, paint=PaintConfig(policy="mean")))
    assert mean.painted == 10 and mean.config_hash != again.config_hash
    store = PaintedStore(out, config_hash=mean.config_hash)
    assert store.complete and store.manifest["paint"]["policy"] == "mean"


def test_killed_run_resumes_to_identical_bytes(world, tmp_path):
    root, scores, ref = world
    out = tmp_path / "killed"
    cmd = [sys.executable, str(REPO / "scripts" / "paint_dataset.py"), "--data", str(root), "--version", VERSION,
           "--scores", str(scores), "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd + ["--throttle", "0.4"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    journal = out / "journal" / "shard-0-of-1.jsonl"
    deadline = time.time() + 90
    while time.time() < deadline and proc.poll() is None:
        if journal.exists() and journal.read_text().count("\n") >= 3:
            break
        time.sleep(0.02)
    assert proc.poll() is None, proc.stderr.read().decode()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    # no partial file: every sample file present is complete (equal to the uninterrupted run's)
    done = sorted((out / "samples").glob("*.npy"))
    assert 3 <= len(done) < 10
    for p in done:
        assert p.read_bytes() == (ref / "samples" / p.name).read_bytes()
    # what a kill can leave besides: a torn journal line and a temporary file
    with open(journal, "a") as f:
        f.write('{"token": "torn')
    (out / "samples" / f".{done[0].stem}.npy.x1y2.tmp").write_bytes(b"partial")
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr
    assert '"painted": ' in rerun.stdout and '"skipped": 0' not in rerun.stdout
    assert _tree(out) == _tree(ref)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG and /proc are Linux-only")
def test_pool_workers_die_with_a_sigkilled_job(world, tmp_path):
    """A SIGKILLed ``--workers 2`` job (a killed recipe's die_with_parent) takes its workers along at once,
    rather than leaving them to paint on beside the run that resumes it. Each worker sleeps 10 s after
    its first sample, so a worker without its own parent-death signal would outlive the kill by seconds."""
    root, scores, _ = world
    out = tmp_path / "pool"
    cmd = [sys.executable, str(REPO / "scripts" / "paint_dataset.py"), "--data", str(root), "--version", VERSION,
           "--scores", str(scores), "--out", str(out), "--quiet", "--workers", "2", "--throttle", "10"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.time() + 90
        while time.time() < deadline and proc.poll() is None and len(list((out / "samples").glob("*.npy"))) < 2:
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode()
        workers = child_pids(proc.pid)
        assert len(workers) >= 2, workers
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.time() + 3
        while any(pid_alive(w) for w in workers) and time.time() < deadline:
            time.sleep(0.05)
        assert not any(pid_alive(w) for w in workers)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_shards_and_workers_give_the_same_store(world, tmp_path):
    root, scores, ref = world
    out = tmp_path / "sharded"
    first = run_job(_job(root, scores, out, shard=(0, 2)))
    assert first.painted == 5
    store = PaintedStore(out)
    assert len(store.tokens) == 5 and len(store.missing) == 5 and not store.complete
    with pytest.raises(DataError, match="not painted yet"):
        store.load(store.missing[0])
    second = run_job(_job(root, scores, out, shard=(1, 2), workers=2))
    assert second.painted == 5
    assert _tree(out) == _tree(ref)


def test_store_errors_name_the_problem(world, tmp_path):
    root, _, ref = world
    with pytest.raises(DataError, match="manifest.json is missing"):
        PaintedStore(tmp_path)
    with pytest.raises(DataError, match=r"dataset\.nsweeps.*nsweeps=10, expected 5"):
        PaintedStore(ref, nsweeps=5)
    with pytest.raises(DataError, match="split"):
        PaintedStore(ref, split="fixture_val")
    with pytest.raises(DataError, match="not in the store"):
        PaintedStore(ref).load("no-such-token")
    out = tmp_path / "damaged"
    shutil.copytree(ref, out)
    store = PaintedStore(out)
    a, b = store.tokens[:2]
    data = bytearray(store.path(a).read_bytes())
    data[-1] ^= 0xFF                                  # same size, different content
    store.path(a).write_bytes(bytes(data))
    with pytest.raises(DataError, match="sha256"):
        PaintedStore(out).load(a, verify=True)
    store.path(b).write_bytes(store.path(b).read_bytes()[:100])   # truncated: no longer counts as painted
    assert b in PaintedStore(out).missing
    with pytest.raises(DataError, match="dataset.split"):        # another split into the same store
        run_job(_job(root, world[1], out, split="fixture_val"))


def test_sample_file_roundtrip_is_exact_and_deterministic():
    rng = np.random.default_rng(0)
    painted = np.zeros((500, 16), np.float32)
    painted[:, :5] = rng.normal(size=(500, 5)).astype(np.float32)
    s = rng.random((500, 11)).astype(np.float32)
    painted[:400, 5:] = s[:400] / s[:400].sum(axis=1, keepdims=True)
    data = encode_painted(painted)
    assert data == encode_painted(painted.copy())
    assert len(data) == 192 + 42 * 500     # .npy header + 42 bytes per point
    with tempfile.NamedTemporaryFile(suffix=".npy") as f:
        f.write(data)
        f.flush()
        back = decode_painted(f.name)
    assert np.array_equal(back[:, :5].view(np.uint32), painted[:, :5].view(np.uint32))
    np.testing.assert_allclose(back[:, 5:], painted[:, 5:], atol=1e-3)
    np.testing.assert_allclose(back[:400, 5:].sum(axis=1), 1.0, atol=1e-6)
    assert (back[400:, 5:] == 0).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sample_decoder_equals_the_numpy_decode_bit_for_bit(tmp_path, seed):
    """Raw channels of any bit pattern but NaN, scores from float16 subnormals to 1, unseen rows, and rows
    whose score sum rounds differently left to right than numpy's pairwise order (the seeds vary them)."""
    rng = np.random.default_rng(seed)
    n = 5000
    rec = np.zeros(n, POINT_DTYPE)
    raw = rng.integers(0, 2**32, size=(n, SCORES_START), dtype=np.uint32).view(np.float32)
    raw[np.isnan(raw)] = 0.0
    rec["xyz"], rec["intensity"], rec["time_lag"] = raw[:, :3], raw[:, 3], raw[:, 4]
    scale = np.float32(10.0) ** rng.uniform(-7, 0, size=(n, NUM_SCORE_CHANNELS)).astype(np.float32)
    rec["scores"] = (rng.random((n, NUM_SCORE_CHANNELS), dtype=np.float32) * scale).astype(np.float16)
    rec["scores"][: n // 10] = 0   # unseen points stay all zeros
    path = tmp_path / "sample.npy"
    np.save(path, rec)
    got = decode_painted(path)
    assert got.dtype == np.float32 and got.shape == (n, PAINTED_DIMS)
    assert np.array_equal(got.view(np.uint32), reference_decode(rec).view(np.uint32))
    np.save(path, rec[:0])
    assert decode_painted(path).shape == (0, PAINTED_DIMS)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sample_encoder_equals_the_numpy_encode_bit_for_bit(seed):
    """Raw channels of any bit pattern (NaN too: they are copied as bits), and scores of any non-NaN float32:
    float16 subnormals, values that underflow to zero or overflow to inf, and exact ties between two float16
    values (round half to even). A NaN score encodes as a float16 NaN."""
    rng = np.random.default_rng(seed)
    n = 6000
    painted = rng.integers(0, 2**32, size=(n, PAINTED_DIMS), dtype=np.uint32).view(np.float32)
    scores = painted[:, SCORES_START:]
    scale = np.float32(10.0) ** rng.uniform(-9, 0, size=scores.shape).astype(np.float32)
    scores[: n // 3] = rng.random(scores[: n // 3].shape, dtype=np.float32) * scale[: n // 3]
    halves = rng.integers(0, 0x7C00, size=(n // 3, NUM_SCORE_CHANNELS), dtype=np.uint16).view(np.float16)
    ties = halves.astype(np.float32).view(np.uint32) + np.uint32(1 << 12)   # halfway to the next float16
    scores[n // 3 : 2 * n // 3] = ties.view(np.float32)
    scores[: n // 10] = 0.0                                                 # unseen points
    nan = np.isnan(scores)
    assert nan.any() and (~nan).sum() > n * NUM_SCORE_CHANNELS // 2
    data = encode_painted(painted)
    got = np.load(io.BytesIO(data), allow_pickle=False)
    want = reference_encode(painted)
    assert got.dtype == POINT_DTYPE and len(got) == n
    for name in ("xyz", "intensity", "time_lag"):
        assert np.array_equal(got[name].view(np.uint32), want[name].view(np.uint32))
    assert np.array_equal(got["scores"].view(np.uint16)[~nan], want["scores"].view(np.uint16)[~nan])
    assert np.isnan(got["scores"][nan]).all()
    assert encode_painted(painted[:0]) == encode_painted(np.zeros((0, PAINTED_DIMS), np.float32))


def test_decoder_bench_times_a_store_and_checks_identity(tmp_path, capsys):
    samples = tmp_path / "store" / "samples"
    samples.mkdir(parents=True)
    rng = np.random.default_rng(3)
    for k in range(2):
        painted = np.zeros((300, PAINTED_DIMS), np.float32)
        painted[:, SCORES_START:] = rng.random((300, NUM_SCORE_CHANNELS), dtype=np.float32)
        (samples / f"t{k}.npy").write_bytes(encode_painted(painted))
    bench = load_script("bench_painting")
    assert bench.main(["--store", str(tmp_path / "store"), "--samples", "2", "--runs", "1"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["identical"] and row["samples"] == 2 and row["points_per_sample"] == 300


def test_directory_source_errors(world, tmp_path):
    root, scores, _ = world
    with pytest.raises(DataError, match="score_maps.json"):
        DirectorySource(tmp_path)
    src = DirectorySource(scores)
    reader = NuScenesReader(root, VERSION, nsweeps=1)
    sample = reader[0]
    broken = tmp_path / "broken"
    shutil.copytree(scores, broken)
    os.remove(broken / f"{sample.cameras['CAM_BACK'].token}.npy")
    with pytest.raises(DataError, match=sample.cameras["CAM_BACK"].token):
        DirectorySource(broken).score_maps(sample)
    np.save(broken / f"{sample.cameras['CAM_FRONT'].token}.npy", np.zeros((3, 4, 4), np.float16))
    with pytest.raises(DataError, match=r"\(11, h, w\)"):
        DirectorySource(broken).score_maps(sample)
    assert set(src.score_maps(sample)) == set(sample.cameras)


# ------------------------------------------------------------------------ the pipelined job (reader/writer threads)

class _ImageReadingSource(DirectorySource):
    """A directory source that, like the segmenter's, reads the camera images ahead (``prepare``)."""

    def prepare(self, sample):
        for cam in sample.cameras.values():
            cam.image


def _run_with_deadline(job: PaintJob, seconds: float = 120.0):
    """run_job in a thread: a hang fails the test instead of blocking it; returns the report or raises."""
    import threading
    box: dict = {}

    def target():
        try:
            box["report"] = run_job(job)
        except BaseException as e:
            box["error"] = e
    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"run_job did not return within {seconds} s"
    if "error" in box:
        raise box["error"]
    return box["report"]


def test_pipelined_and_sequential_jobs_write_the_same_store(world, tmp_path):
    root, scores, ref = world
    seq = _run_with_deadline(_job(root, scores, tmp_path / "seq", pipeline=False))
    pipe = _run_with_deadline(_job(root, scores, tmp_path / "pipe", pipeline=True))
    images = _run_with_deadline(PaintJob(DatasetSpec(str(root), VERSION, None, 10, 1.0), str(tmp_path / "img"),
                                         PaintConfig(), functools.partial(_ImageReadingSource, str(scores)),
                                         progress=False, pipeline=True))
    order = NuScenesReader(root, VERSION, nsweeps=1).sample_tokens
    for report in (seq, pipe, images):
        assert report.painted == 10 and report.tokens_painted == order
    assert _tree(tmp_path / "seq") == _tree(tmp_path / "pipe") == _tree(tmp_path / "img") == _tree(ref)


def test_pipelined_reader_error_names_the_file_and_resumes(world, tmp_path):
    root, scores, ref = world
    data = tmp_path / "data"
    shutil.copytree(root, data)
    reader = NuScenesReader(data, VERSION, nsweeps=1)
    bad = reader[4].lidar_path                              # the fifth sample's keyframe sweep
    good = bad.read_bytes()
    bad.write_bytes(good[:-3])                              # not a whole number of points
    out = tmp_path / "store"
    with pytest.raises(DataError, match=bad.name):
        _run_with_deadline(_job(data, scores, out))
    store = PaintedStore(out)                               # the four before it are written, and journalled
    assert store.tokens == reader.sample_tokens[:4]
    bad.write_bytes(good)
    again = _run_with_deadline(_job(data, scores, out))
    assert again.skipped == 4 and again.painted == 6
    assert {k: v for k, v in _tree(out).items() if k != "manifest.json"} == \
        {k: v for k, v in _tree(ref).items() if k != "manifest.json"}   # the manifest names the other dataroot


def test_pipelined_image_error_names_the_file(world, tmp_path):
    root, scores, _ = world
    data = tmp_path / "data"
    shutil.copytree(root, data)
    jpeg = NuScenesReader(data, VERSION, nsweeps=1)[2].cameras["CAM_FRONT_LEFT"].path
    jpeg.write_bytes(jpeg.read_bytes()[:-200])              # truncated: no end-of-image marker
    job = PaintJob(DatasetSpec(str(data), VERSION, None, 10, 1.0), str(tmp_path / "store"), PaintConfig(),
                   functools.partial(_ImageReadingSource, str(scores)), progress=False)
    with pytest.raises(DataError, match=rf"{jpeg.name}.*truncated JPEG"):
        _run_with_deadline(job)
    assert len(PaintedStore(tmp_path / "store").tokens) == 2


def test_pipelined_writer_error_is_raised(world, tmp_path):
    root, scores, _ = world
    out = tmp_path / "store"
    third = NuScenesReader(root, VERSION, nsweeps=1).sample_tokens[2]
    (out / "samples" / f"{third}.npy").mkdir(parents=True)   # the rename onto it fails
    with pytest.raises(OSError):
        _run_with_deadline(_job(root, scores, out))
    assert len(PaintedStore(out).tokens) == 2
