"""Where a result came from: the git commit of this checkout and whether it had uncommitted changes.

The one provenance function every stage records (det3d's model.pt and run.json, seg2d's checkpoints, the
experiment's stage records and report). It lives in ``scenes`` because it needs no torch and every package
sits above ``scenes``; ``experiment`` could not hold it, as it imports seg2d and det3d.
"""
from __future__ import annotations

import subprocess
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Commit:
    """``sha``: HEAD, or "unknown" outside a git checkout; ``dirty``: tracked files differ from HEAD (None
    outside git)."""

    sha: str
    dirty: bool | None

    @property
    def label(self) -> str:
        """``sha``, with ``-dirty`` appended when the checkout had uncommitted changes (det3d's record)."""
        return self.sha + ("-dirty" if self.dirty else "")

    def as_dict(self) -> dict:
        """``{"commit", "dirty"}``, as the experiment's records hold it (dirty False outside git)."""
        return {"commit": self.sha, "dirty": bool(self.dirty)}


def _git(root: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def git_commit(root: str | Path = REPO_ROOT) -> Commit:
    """The commit of the checkout holding ``root`` (default: this repository) and its dirty flag."""
    root = Path(root)
    sha = _git(root, "rev-parse", "HEAD")
    if not sha:
        return Commit("unknown", None)
    status = _git(root, "status", "--porcelain", "--untracked-files=no")
    return Commit(sha, None if status is None else bool(status))


__all__ = ["Commit", "git_commit", "REPO_ROOT"]
