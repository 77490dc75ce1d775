"""Fuzz: seeded mutations of the tiny world, each of a kind a careful reader must detect, each read back with
``scenes.validate.validate_dataset`` (the reader's own functions over every table and file).

Kinds: a file truncated at a random offset; a JSON file made invalid; a table record with a field removed,
of the wrong type, or with an unknown token; a NaN or inf written into a point cloud; a JPEG whose markers
or end are damaged. Every case must end in a ``scenes.errors`` error naming the mutated file: not a
success, not a bare numpy/json/cv2 traceback. Left out by design: a float payload changed to another
finite value, and a point file cut at a whole point (20 bytes), which is a valid smaller cloud.
"""
from __future__ import annotations

import json
import os
import shutil
import time
from collections import Counter
from pathlib import Path

import numpy as np

from scenes.errors import DataError
from scenes.schema import REFERENCES, TABLES
from scenes.synthetic import VERSION
from scenes.validate import validate_dataset

CASES = 245
SEED = 15
INSERTS = list('{}[],:"')
WRONG = {str: 12345, int: "7", bool: "yes", list: "x"}


def _files(root: Path) -> dict[str, list[str]]:
    rel = lambda p: str(p.relative_to(root))  # noqa: E731
    version = root / VERSION
    return {"json": sorted(rel(p) for p in version.glob("*.json")),
            "tables": sorted(f"{VERSION}/{t}.json" for t in TABLES),
            "points": sorted(rel(p) for p in root.glob("s*/LIDAR_TOP/*.pcd.bin")),
            "jpeg": sorted(rel(p) for p in root.glob("samples/CAM_*/*.jpg")),
            "png": sorted(rel(p) for p in root.glob("maps/*.png"))}


def _invalid(data: bytes) -> bool:
    try:
        json.loads(data)
    except ValueError:
        return True
    return False


def truncate(rng, files, root):
    rel = str(rng.choice(files["json"] + files["points"] + files["jpeg"] + files["png"]))
    data = (root / rel).read_bytes()
    cut = int(rng.integers(1, len(data)))
    if rel.endswith(".pcd.bin") and cut % 20 == 0:
        cut -= 1                                      # a cut at a whole point leaves a valid cloud
    return rel, data[:cut], f"truncate {rel} at {cut} of {len(data)}"


def invalid_json(rng, files, root):
    rel = str(rng.choice(files["json"]))
    data = (root / rel).read_bytes()
    while True:
        at = int(rng.integers(0, len(data)))
        new = data[:at] + rng.choice(INSERTS).encode() + data[at:] if rng.random() < 0.7 else data[:at] + data[at + 1:]
        if _invalid(new):
            return rel, new, f"invalid JSON in {rel} at byte {at}"


def _record(rng, files, root, tables):
    rel = f"{VERSION}/{rng.choice(tables)}.json"
    records = json.loads((root / rel).read_bytes())
    return rel, records, int(rng.integers(len(records)))


def _dump(records) -> bytes:
    return json.dumps(records, indent=0).encode()


def field_removed(rng, files, root):
    rel, records, i = _record(rng, files, root, sorted(TABLES))
    table = Path(rel).stem
    name = str(rng.choice(sorted(TABLES[table])))
    del records[i][name]
    return rel, _dump(records), f"{table}[{i}].{name} removed"


def wrong_type(rng, files, root):
    rel, records, i = _record(rng, files, root, sorted(TABLES))
    table = Path(rel).stem
    name = str(rng.choice(sorted(TABLES[table])))
    records[i][name] = WRONG[TABLES[table][name][0]]
    return rel, _dump(records), f"{table}[{i}].{name} = {records[i][name]!r}"


def unknown_token(rng, files, root):
    pairs = sorted(REFERENCES)
    table, name = pairs[int(rng.integers(len(pairs)))]
    rel = f"{VERSION}/{table}.json"
    records = json.loads((root / rel).read_bytes())
    i = int(rng.integers(len(records)))
    token = "".join(rng.choice(list("0123456789abcdef"), 32))
    records[i][name] = [token] if isinstance(records[i][name], list) else token
    return rel, _dump(records), f"{table}[{i}].{name} = unknown {token[:8]}"


def nonfinite_point(rng, files, root):
    rel = str(rng.choice(files["points"]))
    pts = np.frombuffer((root / rel).read_bytes(), np.float32).copy()
    at = int(rng.integers(len(pts)))
    pts[at] = rng.choice([np.nan, np.inf, -np.inf])
    return rel, pts.tobytes(), f"{pts[at]} at float {at} of {rel}"


def _header_markers(data: bytes) -> list[int]:
    """Offsets of the markers from SOI up to and including the first SOS."""
    out, pos = [0], 2
    while data[pos + 1] != 0xDA:
        out.append(pos)
        pos += 2 + int.from_bytes(data[pos + 2:pos + 4], "big")
    return out + [pos]


def jpeg_damage(rng, files, root):
    rel = str(rng.choice(files["jpeg"]))
    data = bytearray((root / rel).read_bytes())
    how = int(rng.integers(3))
    if how == 2:                                      # the end: EOI overwritten
        new = rng.integers(0, 256, 2).astype(np.uint8).tobytes()
        while new == b"\xff\xd9":
            new = rng.integers(0, 256, 2).astype(np.uint8).tobytes()
        data[-2:] = new
        return rel, bytes(data), f"EOI of {rel} -> {new.hex()}"
    at = int(rng.choice(_header_markers(bytes(data))))
    if how == 0:                                      # the marker's 0xFF
        data[at] = int(rng.integers(0, 255))
    else:                                             # the marker code -> a reserved one
        data[at + 1] = int(rng.integers(0x02, 0xC0))
    return rel, bytes(data), f"marker at byte {at} of {rel} ({'0xFF' if how == 0 else 'code'})"


KINDS = (truncate, invalid_json, field_removed, wrong_type, unknown_token, nonfinite_point, jpeg_damage)


def test_every_mutation_ends_in_a_data_error_naming_the_file(tiny_world, tmp_path, capsys):
    src, _ = tiny_world
    root = tmp_path / "tiny"
    shutil.copytree(src, root, copy_function=os.link)  # hard links: a mutation replaces the file, never edits it
    validate_dataset(root, VERSION)                    # the unmutated world passes
    files = _files(root)
    rng = np.random.default_rng(SEED)
    problems, counts, t0 = [], Counter(), time.perf_counter()
    for case in range(CASES):
        kind = KINDS[case % len(KINDS)]
        rel, data, what = kind(rng, files, root)
        path = root / rel
        path.unlink()
        path.write_bytes(data)
        try:
            validate_dataset(root, VERSION, only=() if rel.endswith(".json") else (rel,))
            problems.append(f"case {case} ({what}): no error")
        except DataError as e:
            if e.path is None or Path(e.path) != path:
                problems.append(f"case {case} ({what}): the error names {e.path}, not the file: {e}")
        except Exception as e:  # noqa: BLE001  (any other exception is what this test exists to catch)
            problems.append(f"case {case} ({what}): {type(e).__name__}: {e}")
        finally:
            path.unlink()
            os.link(src / rel, path)
        counts[kind.__name__] += 1
    seconds = time.perf_counter() - t0
    with capsys.disabled():
        print(f"\nfuzz over the tiny world: {CASES} seeded mutations (seed {SEED}) in {seconds:.1f} s: {dict(counts)}")
    assert not problems, f"{len(problems)} of {CASES} cases:\n" + "\n".join(problems[:20])
    assert CASES >= 200 and seconds < 60


def test_validate_command_line(tiny_world, tmp_path, capsys):
    from scenes.validate import main
    src, _ = tiny_world
    assert main([str(src), VERSION]) == 0 and "valid; 6 samples" in capsys.readouterr().out
    root = tmp_path / "tiny"
    shutil.copytree(src, root, copy_function=os.link)
    cloud = next(root.glob("sweeps/LIDAR_TOP/*.pcd.bin"))
    data = cloud.read_bytes()
    cloud.unlink()
    cloud.write_bytes(data[:-3])
    assert main([str(root), VERSION]) == 2 and str(cloud) in capsys.readouterr().err
