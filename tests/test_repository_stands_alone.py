"""The repository stands alone: no code, help text, test or doc names a path outside it, and every document
it cites (CONVENTIONS, BENCHMARKS, README, ...) exists in it. A fresh clone anywhere passes `make test`."""
from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCANNED_DIRS = ("scenes", "seg2d", "painting", "det3d", "experiment", "scripts", "tests", "docs", "configs")
SCANNED_FILES = ("README.md", "Makefile", "pyproject.toml")
TEXT_SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".json", ".txt", ".cfg"}
# Workspace- or machine-specific locations. (A placeholder for the user's own nuScenes download, such as
# /data/nuscenes, is not one of them.) Spelt in pieces so that this file does not match itself.
OUTSIDE = re.compile("|".join([r"\.\./" + "shared", "shared/" + "realdata", r"(?<![\w.])/" + "work/",
                               r"(?<![\w.])/" + r"home/\w", r"(?<![\w.])/" + "tmp/", r"(?<![\w.])/" + "root/"]))
# A cited document: NAME.md with an optional folder, or a bare CONVENTIONS / ANCHORS (as "CONVENTIONS order").
CITED_DOC = re.compile(r"(?<![\w/.-])((?:[\w-]+/)*[A-Z][A-Z_]+\.md|CONVENTIONS|ANCHORS)\b")


def _scanned() -> list[Path]:
    files = [REPO / f for f in SCANNED_FILES]
    for d in SCANNED_DIRS:
        files += [p for p in (REPO / d).rglob("*") if p.is_file() and p.suffix in TEXT_SUFFIXES
                  and "__pycache__" not in p.parts and ".pytest_cache" not in p.parts]
    return [p for p in files if p.is_file() and p.stat().st_size < 2_000_000]


def test_no_path_outside_the_repository():
    hits = []
    for p in _scanned():
        for n, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            if OUTSIDE.search(line):
                hits.append(f"{p.relative_to(REPO)}:{n}: {line.strip()[:100]}")
    assert not hits, "paths outside the repository:\n" + "\n".join(hits)


def _resolves(name: str, source: Path) -> bool:
    """A cited document exists: as written from the repo root or the citing file's folder, or (a bare name)
    in docs/ or at the root."""
    rel = name + ".md"
    candidates = [REPO / rel, source.parent / rel]
    if "/" not in name:
        candidates += [REPO / "docs" / rel]
    return any(c.is_file() for c in candidates)


def test_every_cited_document_exists():
    missing = []
    for p in _scanned():
        if p == Path(__file__).resolve():
            continue
        for n, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            for m in CITED_DOC.finditer(line):
                if not _resolves(m.group(1).removesuffix(".md"), p):
                    missing.append(f"{p.relative_to(REPO)}:{n}: {m.group(1)}")
    assert not missing, "citations of documents the repository does not have:\n" + "\n".join(missing)


def test_conventions_page_matches_the_code():
    from scenes.classes import DETECTION_CLASSES
    from scenes.layout import SCORE_CHANNELS
    from scenes.fileio import MAX_RING, POINT_DIMS
    from scenes.schema import CAMERAS
    text = " ".join((REPO / "docs" / "CONVENTIONS.md").read_text().split())
    assert ", ".join(DETECTION_CLASSES) in text
    assert SCORE_CHANNELS[0] == "background" and "[background, car, …, barrier]" in text
    assert f"0..{MAX_RING}" in text and f"float32 ×{POINT_DIMS}" in text
    assert "front, front right, back right, back, back left, front left" in text and len(CAMERAS) == 6
    for section in ("## Frames and transforms", "## Boxes", "## Classes", "## Points", "## Images and score maps",
                    "## Files", "## Results JSON", "**Checkpoints**"):  # the sections code cites
        assert section in text, section
