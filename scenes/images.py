"""Camera images: the one place that reads an image file, strictly.

OpenCV's decoder accepts a truncated or damaged JPEG: libjpeg prints a warning on stderr and returns the
rows it could decode above grey fill, which painting would then paint and store as if it were real. So a
JPEG's marker structure is walked first (start marker, a frame header, every segment inside the file, no
unknown marker, an end-of-image marker), then it is decoded and its size compared with its frame header
and with the size its ``sample_data`` record states. PNG files must end with their ``IEND`` chunk (libpng
itself refuses bad checksums). Every failure is a ``DataError`` naming the file.
"""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from scenes.errors import DataError

_SOI, _EOI, _SOS = 0xD8, 0xD9, 0xDA
_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}   # frame headers (DHT, JPG and DAC excluded)
_STANDALONE = frozenset(range(0xD0, 0xD8)) | {0x01}        # RSTn and TEM carry no length
# Markers that may appear between SOI and EOI, besides RSTn inside scans.
_SEGMENTS = _SOF | {0xC4, 0xCC, 0xDA, 0xDB, 0xDC, 0xDD, 0xDE, 0xDF, 0xFE} | frozenset(range(0xE0, 0xF0))
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"


def _next_marker(buf: np.ndarray, start: int) -> int:
    """Offset of the next real marker at or after ``start`` in entropy-coded data, or -1.

    Inside a scan 0xFF is followed by 0x00 (a stuffed data byte), another 0xFF (fill) or RSTn; any other
    byte after 0xFF starts a marker.
    """
    ff = np.flatnonzero(buf[start:-1] == 0xFF) + start
    nxt = buf[ff + 1]
    real = (nxt != 0x00) & (nxt != 0xFF) & ((nxt < 0xD0) | (nxt > 0xD7))
    hits = ff[real]
    return int(hits[0]) if len(hits) else -1


def _segment_end(buf: np.ndarray, pos: int, path: Path) -> int:
    """End offset of the length-prefixed segment whose marker sits at ``pos``."""
    if pos + 4 > len(buf):
        raise DataError(path, "image", f"truncated JPEG: the file ends inside the marker at byte {pos}")
    length = int(buf[pos + 2]) << 8 | int(buf[pos + 3])
    if length < 2 or pos + 2 + length > len(buf):
        raise DataError(path, "image", f"truncated or corrupt JPEG: the segment at byte {pos} (marker "
                                       f"0x{buf[pos + 1]:02X}) claims {length} bytes, the file has {len(buf) - pos - 2}")
    return pos + 2 + length


def _marker_code(buf: np.ndarray, pos: int, path: Path) -> int:
    if buf[pos] != 0xFF:
        raise DataError(path, "image", f"corrupt JPEG: expected a marker at byte {pos}, found 0x{buf[pos]:02X}")
    code = int(buf[pos + 1])
    if code not in _SEGMENTS and code not in _STANDALONE and code != _EOI:
        raise DataError(path, "image", f"corrupt JPEG: unknown marker 0xFF{code:02X} at byte {pos}")
    return code


def check_jpeg(data: bytes, path: str | os.PathLike) -> tuple[int, int]:
    """Walk a JPEG's markers (module docstring); return the (width, height) of its frame header."""
    path = Path(path)
    buf = np.frombuffer(data, np.uint8)
    if len(buf) < 4 or buf[0] != 0xFF or buf[1] != _SOI:
        raise DataError(path, "image", "not a JPEG: the start-of-image marker 0xFFD8 is missing")
    pos, size, in_scan = 2, None, False
    while True:
        if in_scan:
            pos = _next_marker(buf, pos)
            if pos < 0:
                raise DataError(path, "image", "truncated JPEG: the end-of-image marker 0xFFD9 is missing")
        elif pos + 2 > len(buf):
            raise DataError(path, "image", "truncated JPEG: the file ends before its first scan")
        if buf[pos] == 0xFF and buf[pos + 1] == 0xFF:   # a fill byte before a marker
            pos += 1
            continue
        code = _marker_code(buf, pos, path)
        if code == _EOI:
            break
        if code in _STANDALONE:
            pos += 2
            continue
        end = _segment_end(buf, pos, path)
        if code in _SOF:
            if size is not None or end - pos < 10:
                raise DataError(path, "image", f"corrupt JPEG: bad or second frame header at byte {pos}")
            size = (int(buf[pos + 7]) << 8 | int(buf[pos + 8]), int(buf[pos + 5]) << 8 | int(buf[pos + 6]))
        elif code == _SOS and size is None:
            raise DataError(path, "image", f"corrupt JPEG: a scan at byte {pos} before any frame header")
        in_scan = in_scan or code == _SOS
        pos = end
    if not in_scan:
        raise DataError(path, "image", "corrupt JPEG: no image data (no scan before the end marker)")
    return size


def _check_png(data: bytes, path: Path) -> None:
    if not data.endswith(_PNG_END):
        raise DataError(path, "image", "truncated PNG: the IEND chunk is missing")


def decode_rgb(data: bytes, path: str | os.PathLike, size: tuple[int, int] | None = None) -> np.ndarray:
    """Decode JPEG or PNG bytes read from ``path`` to H x W x 3 uint8 RGB (module docstring).

    ``size`` (width, height) is the size the dataset records for the image; a mismatch is an error.
    """
    path = Path(path)
    header_size = None
    if data[:2] == b"\xff\xd8":
        header_size = check_jpeg(data, path)
    elif data[:8] == _PNG_SIGNATURE:
        _check_png(data, path)
    else:
        raise DataError(path, "image", "not a JPEG or PNG file (unknown signature)")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise DataError(path, "image", "cannot decode image")
    got = (img.shape[1], img.shape[0])
    if header_size is not None and got != header_size:
        raise DataError(path, "image", f"decoded {got[0]}x{got[1]}, the frame header says {header_size[0]}x{header_size[1]}")
    if size is not None and got != tuple(int(v) for v in size):
        raise DataError(path, "image", f"the image is {got[0]}x{got[1]}, its record says {size[0]}x{size[1]}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_rgb(path: str | os.PathLike | None, size: tuple[int, int] | None = None) -> np.ndarray:
    """Read an image file strictly as H x W x 3 uint8 RGB; ``size`` as in :func:`decode_rgb`."""
    if path is None:
        raise DataError(None, "image", "camera frame has neither a path nor a loader")
    p = Path(path)
    if not p.is_file():
        raise DataError(p, "image", "image file not found")
    return decode_rgb(p.read_bytes(), p, size)
