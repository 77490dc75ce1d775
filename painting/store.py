"""The painted store: one file per sample, a manifest, and ``PaintedStore`` to read it back (det3d uses it).

Layout of a store ``ROOT``:
- ``ROOT/samples/<sample token>.npy``: a structured .npy of N records ``{xyz: 3 x float32, intensity:
  float32, time_lag: float32, scores: NUM_SCORE_CHANNELS x float16}`` (42 bytes per point; scenes.layout). The raw channels are the
  reader's float32 values bit for bit (same nsweeps and min_distance); the scores are rounded to float16
  and renormalised in float32 on load, so a seen point's scores sum to 1 within float32 precision and an
  unseen one stays all zeros. ``np.save`` of a structured array writes no timestamp: the same input
  gives the same bytes.
- ``ROOT/manifest.json``: format, dataset (dataroot, version, split, nsweeps, min_distance, cameras),
  source description, paint config, ``config_hash``, the split's sample tokens, and per finished sample
  its file, sha256, point count and size; ``empty_samples`` lists the finished samples with 0 points (valid
  clouds that the min_distance filter emptied). It holds no time or host, so reruns reproduce it byte for byte.
- ``ROOT/journal/<shard>.jsonl``: while a job runs, one line per finished sample (appended after the
  sample's file is atomically in place); folded into the manifest, under ``ROOT/.lock``, when the job
  ends, then removed. A reader merges journals too, so a killed job's finished samples stay readable.

Every file is written atomically (``scenes.fileio``); a killed job leaves hidden ``.*.tmp`` files at most,
which the next run of the same shard removes.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping

import numpy as np

from painting.config import config_hash
from painting.kernels import decode_store_kernel, encode_store_kernel
from scenes.layout import NUM_SCORE_CHANNELS, PAINTED_DIMS, PAINTED_FIELDS, SCORES_START
from scenes.errors import DataError, UnknownTokenError
from scenes.fileio import atomic_write_bytes, file_lock, read_json

STORE_FORMAT = "lidarpaint-painted"
STORE_VERSION = 1
MANIFEST = "manifest.json"
SAMPLES_DIR = "samples"
JOURNAL_DIR = "journal"
LOCK_FILE = ".lock"
POINT_DTYPE = np.dtype([("xyz", "<f4", (3,)), ("intensity", "<f4"), ("time_lag", "<f4"),
                        ("scores", "<f2", (NUM_SCORE_CHANNELS,))])
CHANNELS = PAINTED_FIELDS   # the manifest's "channels" (scenes.layout)


# The decoder reads the records as native 16-bit words; the file format is little-endian.
assert np.little_endian, "painting.store decodes little-endian records as native words"
assert POINT_DTYPE.itemsize == 2 * (SCORES_START * 2 + NUM_SCORE_CHANNELS)


# ------------------------------------------------------------------------------------------ sample files

def encode_painted(painted: np.ndarray) -> bytes:
    """float32 [N, PAINTED_DIMS] painted points (other float dtypes are cast to float32 first) -> the bytes of
    a sample file. The records are built by a numba kernel; ``painting.reference.reference_encode`` is the
    numpy definition they equal."""
    if painted.ndim != 2 or painted.shape[1] != PAINTED_DIMS:
        raise DataError(None, "painted", f"expected [N, {PAINTED_DIMS}], got {painted.shape}")
    points = np.ascontiguousarray(painted, dtype=np.float32)
    words = np.empty((len(points), POINT_DTYPE.itemsize // 2), np.uint16)
    encode_store_kernel(points, words)
    rec = words.view(POINT_DTYPE).reshape(len(points))
    buf = io.BytesIO()
    np.save(buf, rec, allow_pickle=False)
    return buf.getvalue()


def decode_painted(path: str | Path) -> np.ndarray:
    """A sample file -> float32 [N, PAINTED_DIMS], scores renormalised (module docstring)."""
    path = Path(path)
    try:
        rec = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise DataError(path, "painted points", f"cannot read: {e}") from e
    if rec.dtype != POINT_DTYPE or rec.ndim != 1:
        raise DataError(path, "painted points", f"expected a 1-D {POINT_DTYPE} array, got {rec.dtype} {rec.shape}")
    bits = np.empty((len(rec), PAINTED_DIMS), np.uint32)
    words = rec.view(np.uint16).reshape(len(rec), POINT_DTYPE.itemsize // 2)
    decode_store_kernel(words, bits, bits.view(np.float32))
    return bits.view(np.float32)


def sample_relpath(token: str) -> str:
    return f"{SAMPLES_DIR}/{token}.npy"


def write_sample_file(root: str | Path, token: str, painted: np.ndarray, chash: str) -> dict[str, Any]:
    """Write one sample atomically; returns its journal record."""
    data = encode_painted(painted)
    rel = sample_relpath(token)
    atomic_write_bytes(Path(root) / rel, data)
    return {"token": token, "file": rel, "sha256": hashlib.sha256(data).hexdigest(), "num_points": len(painted),
            "bytes": len(data), "config_hash": chash}


# ------------------------------------------------------------------------------------------ manifest

def make_header(dataroot: str | Path, version: str, split: str | None, nsweeps: int, min_distance: float,
                cameras: Iterable[str], source: Mapping[str, Any], paint: Mapping[str, Any],
                sample_tokens: Iterable[str]) -> dict[str, Any]:
    """The manifest without its samples. ``config_hash`` covers everything that changes a sample's content:
    store format, dataset version, nsweeps, min_distance, cameras, the source and the paint config."""
    dataset = {"dataroot": str(Path(dataroot).resolve()), "version": version, "split": split,
               "nsweeps": int(nsweeps), "min_distance": float(min_distance), "cameras": list(cameras)}
    hashed = {"format_version": STORE_VERSION, "version": version, "nsweeps": dataset["nsweeps"],
              "min_distance": dataset["min_distance"], "cameras": dataset["cameras"], "source": dict(source),
              "paint": dict(paint)}
    return {"format": STORE_FORMAT, "format_version": STORE_VERSION, "dataset": dataset, "source": dict(source),
            "paint": dict(paint), "config_hash": config_hash(hashed), "channels": list(CHANNELS),
            "sample_tokens": list(sample_tokens), "samples": {}}


def _read_manifest(root: Path) -> dict[str, Any]:
    path = root / MANIFEST
    if not path.is_file():
        raise DataError(path, "manifest", "not a painted store: manifest.json is missing (run scripts/paint_dataset.py)")
    m = read_json(path, "manifest")
    if m.get("format") != STORE_FORMAT:
        raise DataError(path, "format", f"expected {STORE_FORMAT!r}, got {m.get('format')!r}")
    if m.get("format_version") != STORE_VERSION:
        raise DataError(path, "format_version", f"unsupported store version {m.get('format_version')!r}")
    for key in ("dataset", "config_hash", "sample_tokens", "samples"):
        if key not in m:
            raise DataError(path, key, "missing field")
    return m


def _journal_records(root: Path) -> Iterator[dict[str, Any]]:
    """Records of all journals; a torn last line (killed mid-append) is skipped."""
    jdir = root / JOURNAL_DIR
    if not jdir.is_dir():
        return
    for p in sorted(jdir.glob("*.jsonl")):
        for line in p.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(rec, dict) and {"token", "file", "sha256", "num_points", "bytes", "config_hash"} <= rec.keys():
                yield rec


def merged_samples(root: Path, manifest: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Finished samples of the manifest's configuration: its own records plus matching journal records,
    in split order, keeping only those whose file exists with the recorded size."""
    chash = manifest["config_hash"]
    recs = {t: r for t, r in manifest["samples"].items()}
    for r in _journal_records(root):
        if r["config_hash"] == chash:
            recs[r["token"]] = {k: r[k] for k in ("file", "sha256", "num_points", "bytes")}
    out = {}
    for t in manifest["sample_tokens"]:
        r = recs.get(t)
        if r is None:
            continue
        p = root / r["file"]
        if p.is_file() and p.stat().st_size == r["bytes"]:
            out[t] = r
    return out


def store_lock(root: Path) -> contextlib.AbstractContextManager[None]:
    """Exclusive advisory lock on the store (serialises manifest updates of concurrent shards)."""
    root.mkdir(parents=True, exist_ok=True)
    return file_lock(root / LOCK_FILE)


def empty_samples(samples: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Finished samples with no points: valid clouds that the min_distance filter emptied."""
    return [t for t, r in samples.items() if r["num_points"] == 0]


def write_manifest(root: Path, manifest: Mapping[str, Any]) -> None:
    """Write the manifest with its ``empty_samples`` list kept in step with its samples."""
    out = {**manifest, "empty_samples": empty_samples(manifest["samples"])}
    atomic_write_bytes(root / MANIFEST, (json.dumps(out, indent=1) + "\n").encode())


# ------------------------------------------------------------------------------------------ reading

class PaintedStore:
    """Read access to a painted store.

    Pass any of ``version``, ``split``, ``nsweeps``, ``min_distance``, ``config_hash`` to assert that the
    store was painted that way (a ``DataError`` names the manifest field that differs).
    """

    def __init__(self, root: str | Path, *, version: str | None = None, split: str | None = None,
                 nsweeps: int | None = None, min_distance: float | None = None, config_hash: str | None = None):
        self.root = Path(root)
        self.manifest = _read_manifest(self.root)
        ds = self.manifest["dataset"]
        for key, want in (("version", version), ("split", split), ("nsweeps", nsweeps), ("min_distance", min_distance)):
            if want is not None and ds.get(key) != want:
                raise DataError(self.root / MANIFEST, f"dataset.{key}",
                                f"manifest mismatch: the store was painted with {key}={ds.get(key)!r}, expected {want!r}")
        if config_hash is not None and self.manifest["config_hash"] != config_hash:
            raise DataError(self.root / MANIFEST, "config_hash",
                            f"manifest mismatch: store config {self.manifest['config_hash']}, expected {config_hash}")
        self._samples = merged_samples(self.root, self.manifest)

    @property
    def config_hash(self) -> str:
        """What the samples were painted with (dataset, score source, paint config): the manifest's hash."""
        return str(self.manifest["config_hash"])

    @property
    def channels(self) -> int:
        """Channels per point, from the manifest's ``channels`` (which must name the scenes.layout fields)."""
        fields = self.manifest.get("channels", [])
        if tuple(fields) != PAINTED_FIELDS:
            raise DataError(self.root / MANIFEST, "channels", f"expected {list(PAINTED_FIELDS)}, got {fields}")
        return len(fields)

    @property
    def tokens(self) -> list[str]:
        """Finished sample tokens, in split order."""
        return list(self._samples)

    @property
    def expected_tokens(self) -> list[str]:
        return list(self.manifest["sample_tokens"])

    @property
    def missing(self) -> list[str]:
        return [t for t in self.manifest["sample_tokens"] if t not in self._samples]

    @property
    def complete(self) -> bool:
        return not self.missing

    def __len__(self) -> int:
        return len(self._samples)

    def __contains__(self, token: str) -> bool:
        return token in self._samples

    def path(self, token: str) -> Path:
        return self.root / self._record(token)["file"]

    def _record(self, token: str) -> dict[str, Any]:
        r = self._samples.get(token)
        if r is None:
            known = token in set(self.manifest["sample_tokens"])
            why = ("is not painted yet" if known else "is not in the store's split "
                   f"{self.manifest['dataset'].get('split')!r}")
            raise UnknownTokenError(self.root / MANIFEST, "samples",
                                    f"sample {token!r} {why} ({len(self._samples)} of "
                                    f"{len(self.manifest['sample_tokens'])} painted; rerun scripts/paint_dataset.py)")
        return r

    def load(self, token: str, verify: bool = False) -> np.ndarray:
        """float32 [N, PAINTED_DIMS] painted points of a sample. ``verify`` checks the file's sha256 first."""
        r = self._record(token)
        path = self.root / r["file"]
        if verify:
            with open(path, "rb") as f:
                digest = hashlib.sha256(f.read()).hexdigest()
            if digest != r["sha256"]:
                raise DataError(path, "sha256", f"file hash {digest[:12]}... differs from the manifest's {r['sha256'][:12]}...")
        pts = decode_painted(path)
        if len(pts) != r["num_points"]:
            raise DataError(path, "num_points", f"file has {len(pts)} points, the manifest says {r['num_points']}")
        return pts


def remove_stale_temporaries(root: Path, tokens: Iterable[str]) -> int:
    """Delete hidden ``.<token>.npy.*.tmp`` files a killed job left for these tokens; returns the count."""
    sdir = root / SAMPLES_DIR
    if not sdir.is_dir():
        return 0
    want = set(tokens)
    n = 0
    for name in os.listdir(sdir):
        if name.startswith(".") and name.endswith(".tmp"):
            token = name[1:].split(".npy.", 1)[0]
            if token in want:
                os.remove(sdir / name)
                n += 1
    return n
