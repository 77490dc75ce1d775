"""File I/O shared by every stage: atomic writes, safe paths under a data root, LiDAR point files."""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from scenes.errors import DataError
from scenes.layout import FILE_DIMS, FILE_FIELDS

POINT_DIMS = FILE_DIMS  # nuScenes .pcd.bin: float32 x, y, z, intensity, ring index (scenes.layout)
MAX_RING = 127  # the ring column holds integers 0..MAX_RING (nuScenes: 0..31; headroom for denser sensors)
_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    A killed job therefore leaves either the old file or the new one, never a partial file. The
    temporary name carries ``.tmp`` so that resumable jobs can sweep leftovers.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; outputs get the permissions open() would give
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


@contextlib.contextmanager
def file_lock(path: str | os.PathLike, on_wait: Callable[[], None] | None = None) -> Iterator[None]:
    """Exclusive advisory lock (flock) on ``path``, created if missing, held for the ``with`` block. The
    kernel drops it when the holder dies, so a killed process leaves none. ``on_wait`` is called once
    before blocking when another process holds it."""
    with open(path, "a") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if on_wait is not None:
                on_wait()
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int | None = 0) -> None:
    """Write JSON atomically; ``indent=0`` matches the layout of the official nuScenes tables."""
    atomic_write_bytes(path, json.dumps(obj, indent=indent).encode())


def atomic_save(path: str | os.PathLike, save: Callable[[Path], None]) -> None:
    """Run ``save(tmp_path)`` and rename the result onto ``path`` (for torch.save, np.save, cv2...)."""
    with atomic_path(path) as tmp:
        save(tmp)


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 22) -> str:
    """Hex SHA-256 of a file's bytes, read in chunks (what manifests record to identify their inputs)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def read_json(path: str | os.PathLike, what: str = "file") -> Any:
    path = Path(path)
    if not path.is_file():
        raise DataError(path, what, "file not found")
    try:
        with open(path, "rb") as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        raise DataError(path, what, f"invalid JSON: {e}") from None
    except UnicodeDecodeError as e:  # json.load of bytes decodes them first
        raise DataError(path, what, f"invalid JSON: not UTF-8 text ({e.reason} at byte {e.start})") from None


def resolve_under(root: str | os.PathLike, relpath: str, field: str, source: str | os.PathLike | None = None) -> Path:
    """Join ``relpath`` to ``root``, refusing absolute paths and paths that climb out of ``root``.

    The check is lexical on purpose: real nuScenes roots often symlink ``samples/`` to another disk,
    which a realpath-based check would wrongly reject. ``source`` names the file the path came from.
    """
    if not isinstance(relpath, str) or not relpath:
        raise DataError(source or root, field, f"expected a relative file name, got {relpath!r}")
    if os.path.isabs(relpath) or relpath.startswith(("/", "\\")):
        raise DataError(source or root, field, f"absolute path {relpath!r} is not allowed; it must lie under the data root {root}")
    norm = os.path.normpath(relpath)
    if norm == ".." or norm.startswith(".." + os.sep) or norm.startswith("../"):
        raise DataError(source or root, field, f"path {relpath!r} escapes the data root {root}")
    return Path(root) / norm


def load_points(path: str | os.PathLike, dims: int = POINT_DIMS, allow_empty: bool = False) -> np.ndarray:
    """Load a ``.pcd.bin`` as float32 [N, dims], validating size, values and (for 5 columns) the layout.

    ``dims=5`` is the nuScenes layout, x, y, z, intensity, ring; ``dims=4`` reads a KITTI-style cloud
    (x, y, z, reflectance). A file's size alone cannot tell the two apart when its float count is a
    multiple of 20, so a 5-column cloud must carry an integral ring index in 0..MAX_RING.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "points", "point file not found")
    size = path.stat().st_size
    itemsize = 4 * dims
    if size % itemsize:
        raise DataError(path, "points", f"truncated or corrupt: {size} bytes is not a multiple of {itemsize} "
                                        f"({dims} float32 per point)")
    pts = np.fromfile(path, dtype=np.float32).reshape(-1, dims)
    if len(pts) == 0 and not allow_empty:
        raise DataError(path, "points", "empty point cloud")
    bad = ~np.isfinite(pts)
    if bad.any():
        rows, cols = np.nonzero(bad)
        names = list(FILE_FIELDS) + [f"c{i}" for i in range(FILE_DIMS, dims)]
        raise DataError(path, f"points[:, {names[cols[0]]}]",
                        f"{len(np.unique(rows))} points hold NaN or inf (first at row {rows[0]})")
    if dims == POINT_DIMS:
        _check_ring_column(pts, path)
    return pts


def _check_ring_column(pts: np.ndarray, path: Path) -> None:
    """Refuse a 5-column read whose ring column is not an integral index: a sign of another layout."""
    ring = pts[:, 4]
    bad = (ring != np.round(ring)) | (ring < 0) | (ring > MAX_RING)
    if bad.any():
        first = int(np.argmax(bad))
        raise DataError(path, "points[:, ring]",
                        f"not a nuScenes 5-float cloud (x, y, z, intensity, ring): {int(bad.sum())} of {len(pts)} "
                        f"ring values are not integers in 0..{MAX_RING} (row {first}: {float(ring[first])}). A 4-float "
                        "cloud (KITTI: x, y, z, reflectance) needs num_features 4 (sample.json lidar.num_features, "
                        "or load_points(dims=4); docs/REAL_NUSCENES.md)")


def save_points(path: str | os.PathLike, points: np.ndarray) -> None:
    """Write float32 [N, dims] points as ``.pcd.bin``, atomically."""
    pts = np.ascontiguousarray(points, dtype=np.float32)
    if pts.ndim != 2:
        raise DataError(path, "points", f"expected a 2-D array, got shape {pts.shape}")
    atomic_write_bytes(path, pts.tobytes())
