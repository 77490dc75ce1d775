"""Constants shared by test modules (importable because pytest puts tests/ on sys.path via rootdir conftest)."""
FIXTURE_VERSION = "v1.0-fixture"

import importlib.util  # noqa: E402
import os  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def load_script(name: str, module_name: str | None = None):
    """``scripts/<name>.py`` imported as a module, so a test can call its ``main(argv)`` in process."""
    spec = importlib.util.spec_from_file_location(module_name or name, REPO / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class CodePlant:
    """A pickle payload that runs ``os.system("touch MARKER")`` when unpickled: the marker proves code ran."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def child_pids(pid: int) -> list[int]:
    """The live children of ``pid`` (Linux /proc), e.g. a pool's workers."""
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(c) for c in f.read().split()]
    except FileNotFoundError:
        return []


def pid_alive(pid: int) -> bool:
    """Whether ``pid`` runs (Linux /proc); a zombie awaiting its reaper counts as dead."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
