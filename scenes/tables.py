"""Direct access to the nuScenes JSON tables (no devkit): lazy loading, validation, token lookup."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from scenes.errors import DataError, UnknownTokenError
from scenes.fileio import read_json
from scenes.schema import EMPTY_ALLOWED, REFERENCES, TABLES, check_record


def version_dir(dataroot: str | Path, version: str) -> Path:
    """``dataroot/version``, checked: a missing data root is reported as such, not as a missing file in it."""
    root = Path(dataroot)
    if not root.is_dir():
        raise DataError(root, "dataroot", "data root not found: no such folder (check --data / data.dataroot)")
    folder = root / version
    if not folder.is_dir():
        raise DataError(folder, "version", f"dataset version {version!r} not found under {root}")
    return folder


class NuScenesTables:
    """The tables of one dataset version, each loaded and validated on first use.

    ``get(table, token)`` raises ``UnknownTokenError`` naming the table file for tokens it lacks.
    """

    def __init__(self, dataroot: str | Path, version: str):
        self.dataroot = Path(dataroot)
        self.version = version
        self.table_root = version_dir(self.dataroot, version)
        self._tables: dict[str, list[dict[str, Any]]] = {}
        self._index: dict[str, dict[str, int]] = {}

    def path(self, table: str) -> Path:
        return self.table_root / f"{table}.json"

    def table(self, name: str) -> list[dict[str, Any]]:
        if name not in TABLES:
            raise DataError(self.table_root, "table", f"unknown table {name!r}")
        if name not in self._tables:
            path = self.path(name)
            if not path.is_file():
                raise DataError(path, name, "table file not found")
            records = read_json(path, name)
            if not isinstance(records, list):
                raise DataError(path, name, "a table must be a JSON list of records")
            for r in records:
                check_record(name, r, str(path))
            self._tables[name] = records
        return self._tables[name]

    def index(self, name: str) -> dict[str, int]:
        if name not in self._index:
            idx = {r["token"]: i for i, r in enumerate(self.table(name))}
            if len(idx) != len(self.table(name)):
                raise DataError(self.path(name), f"{name}.token", "duplicate tokens")
            self._index[name] = idx
        return self._index[name]

    def get(self, name: str, token: str) -> dict[str, Any]:
        try:
            return self.table(name)[self.index(name)[token]]
        except KeyError:
            raise UnknownTokenError(self.path(name), f"{name}.token",
                                    f"unknown token {token!r}") from None

    def check_references(self) -> None:
        """Every token field names a record of its target table (``schema.REFERENCES``).

        The error names the referencing record and field (``sample_data[<token>].ego_pose_token``) and the
        table that lacks the token. Pairs whose table files are absent (e.g. no visibility.json) are skipped.
        """
        for (name, fld), target in REFERENCES.items():
            if not (self.path(name).is_file() and self.path(target).is_file()):
                continue
            known = self.index(target)
            for r in self.table(name):
                value = r[fld]
                for tok in value if isinstance(value, list) else (value,):
                    if tok not in known and not (tok == "" and fld in EMPTY_ALLOWED):
                        raise UnknownTokenError(self.path(name), f"{name}[{r['token']}].{fld}",
                                                f"unknown {target} token {tok!r} (no record of {self.path(target)})")

    def has(self, name: str, token: str) -> bool:
        return token in self.index(name)

    def fingerprint(self) -> list[tuple[str, int, int]]:
        """(file, size, mtime_ns) of every table present: changes whenever a table file does."""
        out = []
        for name in sorted(TABLES):
            p = self.path(name)
            if p.is_file():
                st = p.stat()
                out.append((name, st.st_size, st.st_mtime_ns))
        return out
