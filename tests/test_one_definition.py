"""Each contract has one definition (issue 16), read from the package sources: the point and score-map
layouts live in scenes.layout, provenance in scenes.provenance, ConfigError in scenes.config, the training base
(process group, checkpoint schema and loader, resume helpers) in trainbase; scripts import the installed
package; imports point one way (scenes below everything, trainbase below seg2d and det3d, painting never
imports seg2d/torch)."""
import ast
import re
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("scenes", "trainbase", "seg2d", "painting", "det3d", "experiment")
LAYOUT = REPO / "scenes" / "layout.py"


def _sources(*packages: str) -> list[Path]:
    return sorted(p for pkg in packages for p in (REPO / pkg).rglob("*.py"))


def _definitions(name: str) -> list[str]:
    """Files that define ``name`` at module level (a def or a class)."""
    found = []
    for path in _sources(*PACKAGES) + sorted((REPO / "scripts").glob("*.py")):
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and node.name == name:
                found.append(str(path.relative_to(REPO)))
    return found


@pytest.mark.parametrize("name, home", [
    ("git_commit", "scenes/provenance.py"), ("ConfigError", "scenes/config.py"),
    ("DistInfo", "trainbase/distributed.py"), ("setup", "trainbase/distributed.py"),
    ("reduce_mean", "trainbase/distributed.py"), ("global_sum", "trainbase/distributed.py"),
    ("Checkpoint", "trainbase/checkpoint.py"),
    ("load_checkpoint", "trainbase/checkpoint.py"), ("save_checkpoint", "trainbase/checkpoint.py"),
    ("truncate_log", "trainbase/resume.py"), ("check_same_config", "trainbase/resume.py"),
])
def test_defined_once(name, home):
    assert _definitions(name) == [home]


def test_checkpoints_and_process_groups_only_in_trainbase():
    """torch.save of a checkpoint, init_process_group and the old log cutters live in trainbase alone
    (torch.load stays legal for the pretrained-weight files seg2d's backbones read)."""
    needles = ("torch.save(", "init_process_group", "def _truncate_log", "def _rewrite_log", "load_payload")
    hits = [f"{p.relative_to(REPO)}: {n}" for p in _sources(*PACKAGES) + sorted((REPO / "scripts").glob("*.py"))
            if p.parent.name != "trainbase" for n in needles if n in p.read_text()]
    assert hits == []


def test_no_commit_lookup_outside_scenes_provenance():
    hits = [str(p.relative_to(REPO)) for p in _sources(*PACKAGES) + sorted((REPO / "scripts").glob("*.py"))
            if "rev-parse" in p.read_text() and p != REPO / "scenes" / "provenance.py"]
    assert hits == []


def test_scripts_import_the_installed_package():
    for path in sorted((REPO / "scripts").glob("*.py")):
        text = path.read_text()
        assert "sys.path.insert" not in text and "noqa: E402" not in text, path.name


# A channel count written as a number: the old literals and their arithmetic.
CHANNEL_LITERALS = [
    r"\bNS\s*=\s*\d", r"\b5\s*\+\s*(NUM_SCORE_CHANNELS|11)\b", r"\b1\s*\+\s*NUM_CLASSES\b",
    r"(NUM_SCORE_CHANNELS|PAINTED_DIMS|RAW_DIMS|RAW_CHANNELS|PAINTED_CHANNELS|POINT_DIMS)\s*=\s*\d",
    r"SCORE_CHANNELS[^=\n]*=\s*\(\s*\"background\"", r"\bchannels\s*[!=]=\s*(5|11|16)\b",
    r"\bnum_classes:\s*int\s*=\s*\d",
]


def test_no_channel_count_literal_outside_the_layout_module():
    bad = []
    for path in _sources("scenes", "seg2d", "painting", "det3d"):
        if path == LAYOUT:
            continue
        for i, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            bad += [f"{path.relative_to(REPO)}:{i}: {line.strip()}" for rx in CHANNEL_LITERALS if re.search(rx, code)]
    assert bad == []


def test_per_world_det3d_yamls_take_channels_from_the_input():
    for name in ("synthetic_raw", "nuscenes_raw", "synthetic_tiny"):
        points = yaml.safe_load((REPO / "configs" / "det3d" / f"{name}.yaml").read_text())["points"]
        assert "channels" not in points, name


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module.split(".")[0])
    return out


# What each package may import of the project's own packages (Architecture: imports point downward only).
ALLOWED = {"scenes": {"scenes"}, "trainbase": {"scenes", "trainbase"}, "painting": {"scenes", "painting"},
           "seg2d": {"scenes", "trainbase", "seg2d"}, "det3d": {"scenes", "trainbase", "painting", "det3d"}}


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_point_one_way(package):
    ours = set(PACKAGES)
    for path in _sources(package):
        wrong = (_imports(path) & ours) - ALLOWED[package]
        assert not wrong, f"{path.relative_to(REPO)} imports {sorted(wrong)}"
    if package in ("scenes", "painting"):
        assert not any("torch" in _imports(p) for p in _sources(package)), f"{package} must stay torch-free"


# Ways to run a file as a module, or to make scripts/ importable: only tests_common.load_script may use them.
PATH_LOADERS = {"spec_from_file_location", "module_from_spec", "exec_module", "SourceFileLoader", "run_path",
                "syspath_prepend"}
SCRIPT_NAMES = {p.stem for p in (REPO / "scripts").glob("*.py")}


def _script_misuse(source: str) -> list[str]:
    """Where a test module reaches a script other than through ``load_script(name).main``: a file loader, a
    sys.path change, an import of a script by its module name, or a loaded script used for more than main."""
    tree = ast.parse(source)
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    bad, held = [], set()

    def is_main(node: ast.AST) -> bool:
        up = parents.get(node)
        return isinstance(up, ast.Attribute) and up.attr == "main"

    for node in ast.walk(tree):
        name = node.attr if isinstance(node, ast.Attribute) else node.id if isinstance(node, ast.Name) else None
        if name in PATH_LOADERS:
            bad.append(f"{node.lineno}: {name}")
        if isinstance(node, ast.Attribute) and node.attr in ("insert", "append") and ast.unparse(node.value) == "sys.path":
            bad.append(f"{node.lineno}: sys.path.{node.attr}")
        if isinstance(node, ast.Import):
            bad += [f"{node.lineno}: import {a.name}" for a in node.names if a.name.split(".")[0] in SCRIPT_NAMES | {"runpy"}]
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in SCRIPT_NAMES | {"scripts"}:
            bad.append(f"{node.lineno}: from {node.module} import")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "load_script":
            up = parents.get(node)
            if isinstance(up, ast.Assign) and len(up.targets) == 1 and isinstance(up.targets[0], ast.Name):
                held.add(up.targets[0].id)
            elif not is_main(node):
                bad.append(f"{node.lineno}: load_script(...) used for more than its main")
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id in held and isinstance(node.ctx, ast.Load) and not is_main(node):
            bad.append(f"{node.lineno}: {node.id} (a loaded script) used for more than its main")
    return bad


def test_tests_reach_scripts_only_through_their_cli():
    """Library code is never loaded from a script file: tests call a script's main(argv) via load_script."""
    helper = REPO / "tests" / "tests_common.py"
    found = {str(p.relative_to(REPO)): _script_misuse(p.read_text()) for p in sorted((REPO / "tests").rglob("*.py"))
             if p != helper}
    assert {k: v for k, v in found.items() if v} == {}
    assert sum("load_script(" in (REPO / k).read_text() for k in found) >= 5   # the check sees the real callers


@pytest.mark.parametrize("source, ok", [
    ('s = load_script("paint_dataset")\nassert s.main(["-h"]) == 0\n', True),
    ('assert load_script("eval_det3d").main([]) == 0\n', True),
    ('from tests_common import REPO\nspec = importlib.util.spec_from_file_location("x", REPO / "scripts" / "x.py")\n', False),
    ('s = load_script("eval_det3d")\ndiff = s.summary_differences\n', False),
    ('monkeypatch.setattr(load_script("run_seg2d_ablation"), "run", print)\n', False),
    ('import sys\nsys.path.insert(0, "scripts")\nimport paint_dataset\n', False),
    ('from paint_dataset import main\n', False),
    ('def f(monkeypatch):\n    monkeypatch.syspath_prepend("scripts")\n', False),
])
def test_the_script_check_tells_cli_use_from_library_use(source, ok):
    assert (_script_misuse(source) == []) == ok
