"""A resumed world checks the files its scene records name, and regenerates a scene whose files are damaged
(before, "scenes_generated 0": resume trusted its records and the damaged file stayed)."""
from __future__ import annotations

import json
import os
import shutil

from scenes.synthetic.job import generate_dataset, part_path


def test_damaged_file_makes_its_scene_regenerate(tiny_world, tiny_cfg, tmp_path):
    src, _ = tiny_world
    root = tmp_path / "tiny"
    shutil.copytree(src, root, copy_function=os.link)  # hard links: replace a file before changing it
    part = json.loads(part_path(root, tiny_cfg, 1).read_text())
    image = next(n for n in part["files"] if n.endswith(".jpg"))
    cloud = next(n for n in part["files"] if n.endswith(".pcd.bin"))
    good = (root / image).read_bytes()
    (root / image).unlink()
    (root / image).write_bytes(good[: len(good) // 2])
    (root / cloud).unlink()
    summary = generate_dataset(tiny_cfg, 0, root, workers=1, progress=False)
    assert [s["name"] for s in summary["generated"]] == [part["name"]]   # only the damaged scene
    assert (root / image).read_bytes() == good and (src / cloud).read_bytes() == (root / cloud).read_bytes()
    assert summary["tables_written"]
    again = generate_dataset(tiny_cfg, 0, root, workers=1, progress=False)
    assert again["generated"] == []                                      # intact now: nothing to redo


def test_parts_record_size_and_hash_of_every_file(tiny_world, tiny_cfg):
    root, _ = tiny_world
    part = json.loads(part_path(root, tiny_cfg, 0).read_text())
    names = [r["filename"] for t in ("sample_data", "map") for r in part["tables"][t]]
    assert sorted(part["files"]) == sorted(names)
    size, digest = part["files"][names[0]]
    assert size == (root / names[0]).stat().st_size and len(digest) == 64
