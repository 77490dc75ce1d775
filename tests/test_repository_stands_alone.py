"""The repository stands alone: no code, help text, test or doc names a path outside it, and every document
it cites (CONVENTIONS, BENCHMARKS, README, ...) exists in it. A fresh clone anywhere passes `make test`."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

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


def _candidates(name: str, source: Path) -> list[Path]:
    """Where a cited document may be: as written from the repo root or the citing file's folder, or (a bare
    name) in docs/ or at the root."""
    rel = name + ".md"
    out = [REPO / rel, source.parent / rel]
    if "/" not in name:
        out += [REPO / "docs" / rel]
    return out


def _git_ignored(paths: list[Path]) -> set[Path]:
    """The paths git ignores (a run folder's files): a fresh clone does not have them. Empty outside a git
    checkout."""
    if not (REPO / ".git").exists() or not paths:
        return set()
    import subprocess

    rels = sorted({str(p.resolve().relative_to(REPO)) for p in paths if p.resolve().is_relative_to(REPO)})
    res = subprocess.run(["git", "check-ignore", "--stdin"], cwd=REPO, input="\n".join(rels), text=True,
                         capture_output=True)
    return {(REPO / line).resolve() for line in res.stdout.splitlines() if line}


def test_every_cited_document_exists():
    """Every cited document exists in a fresh clone: a file that exists here only because git ignores it (a run
    folder's) does not count, so citing one fails here as it does in CI (it did once: a rule file under runs/)."""
    cited = []
    for p in _scanned():
        if p == Path(__file__).resolve():
            continue
        for n, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            for m in CITED_DOC.finditer(line):
                found = [c for c in _candidates(m.group(1).removesuffix(".md"), p) if c.is_file()]
                cited.append((f"{p.relative_to(REPO)}:{n}: {m.group(1)}", found))
    ignored = _git_ignored([c for _, found in cited for c in found])
    missing = [where for where, found in cited if not any(c.resolve() not in ignored for c in found)]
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


def test_the_license_ships_with_the_package():
    """The licence is an SPDX expression naming a file the clone has (PEP 639): setuptools ends its support for
    the older table form on 2027-02-18, after which an install from a clean clone would fail."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+; the package itself supports 3.10
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["license"] == "Apache-2.0"
    assert project["license-files"] == ["LICENSE"]
    text = (REPO / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text and "END OF TERMS AND CONDITIONS" in text
