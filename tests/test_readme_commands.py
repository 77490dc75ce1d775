"""Every command of the README's fenced bash blocks runs as written: the quick-start commands for real, the
long ones (the experiment recipes, commands with [optional] parts) in their --help form, `make` targets as a
dry run. The commands run in a scratch folder that links the repository's scripts, configs, tests and .venv,
so nothing is written into the checkout."""
from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LINKED = ("scripts", "configs", "tests", ".venv")


def readme_commands() -> list[str]:
    """The commands of the README's ```bash blocks: continuation lines joined, comments dropped."""
    blocks = re.findall(r"```bash\n(.*?)```", (REPO / "README.md").read_text(), flags=re.S)
    commands = []
    for block in blocks:
        for cmd in block.replace("\\\n", " ").splitlines():
            cmd = re.sub(r"\s+#.*$", "", cmd).strip()
            if cmd and not cmd.startswith("#"):
                commands.append(" ".join(cmd.split()))
    return commands


def _is_long(cmd: str) -> bool:
    """Runs that take minutes to hours, or that need the user's own data: checked through --help."""
    return "run_experiment.py" in cmd or "[" in cmd


def _run(cmd: str, cwd: Path, timeout: int = 120) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    env["PATH"] = "/usr/bin:/bin"  # no interpreter on the PATH but what `source .venv/bin/activate` adds
    return subprocess.run(["bash", "-c", cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    if not (REPO / ".venv" / "bin" / "activate").is_file():
        pytest.skip("the README's commands run in .venv, which make creates")
    root = tmp_path_factory.mktemp("readme")
    for name in LINKED:
        (root / name).symlink_to(REPO / name)
    return root


def test_the_readme_has_the_commands_we_check():
    cmds = readme_commands()
    assert "make demo" in cmds and "make test" in cmds and "source .venv/bin/activate" in cmds
    assert sum(c.startswith("scripts/") for c in cmds) >= 6


def test_make_targets_exist():
    for cmd in readme_commands():
        if cmd.startswith("make "):
            proc = subprocess.run(["make", "-n", *cmd.split()[1:]], cwd=REPO, capture_output=True, text=True,
                                  timeout=60)
            assert proc.returncode == 0, f"{cmd}: {proc.stderr}"


def test_commands_run_as_written(scratch):
    activate = "source .venv/bin/activate"
    ran = []
    for cmd in readme_commands():
        if cmd.startswith("make ") or cmd == activate:
            continue
        words = shlex.split(cmd.replace("[", "").replace("]", ""))
        for w in words:  # the repository files a command names exist (e.g. its --config)
            if re.match(r"^(configs|scripts|tests)/", w) and "*" not in w and "{" not in w:
                assert (REPO / w).exists(), f"{cmd}: {w} does not exist"
        form = f"{words[0]} --help" if _is_long(cmd) else cmd
        proc = _run(f"{activate} && {form}", scratch)
        assert proc.returncode == 0, f"{form}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
        ran.append(form)
    print(f"README commands run: {len(ran)}", file=sys.stderr)
    assert (scratch / "data" / "tiny" / "v1.0-synthetic" / "sample.json").is_file()
    assert (scratch / "runs" / "painted_real" / "manifest.json").is_file()
    assert (scratch / "runs" / "painted_real.png").is_file()


def test_scripts_have_the_run_bit_and_their_help_intact(capsys):
    """Every script has the run bit and a python3 shebang (the shell runs it; the README commands above prove
    the shebang works), and --help prints its docstring line for line (examples keep their line breaks)."""
    import ast

    from tests_common import load_script
    for path in sorted((REPO / "scripts").glob("*.py")):
        assert os.access(path, os.X_OK), f"{path.name} lacks the run bit"
        assert path.read_text().startswith("#!/usr/bin/env python3\n"), path.name
        with pytest.raises(SystemExit) as e:
            load_script(path.stem, f"readme_{path.stem}").main(["--help"])
        out = capsys.readouterr().out
        assert e.value.code == 0, path.name
        for line in ast.get_docstring(ast.parse(path.read_text())).splitlines():
            assert line.rstrip() in out, f"{path.name} --help lost the line {line!r}"
