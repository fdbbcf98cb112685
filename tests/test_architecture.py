"""The folder tree is the data flow: a subpackage imports only the ones before it in `LAYERS`
(docs/contributing.md), and library code never imports the test scene builders."""

import ast
from pathlib import Path

import gendrive

PACKAGE = Path(gendrive.__file__).parent
LAYERS = (
    "geometry",
    "control",
    "data",
    "features",
    "models",
    "train",
    "planning",
    "sim",
    "report",
    "prefs",
    "demo",
    "cli",
)


def imported_gendrive_modules(path: Path) -> set[str]:
    """Absolute `gendrive.*` module names imported anywhere in a file (function-level imports included)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return {name for name in names if name.startswith("gendrive.")}


def layer_violations(package: Path) -> list[str]:
    """'file imports module' for every import that goes upstream or into `gendrive.testing`."""
    found = []
    for layer_index, layer in enumerate(LAYERS):
        allowed = set(LAYERS[: layer_index + 1])
        for path in sorted((package / layer).rglob("*.py")):
            for module in imported_gendrive_modules(path):
                target = module.split(".")[1]
                if target not in allowed:
                    found.append(f"{path.relative_to(package)} imports {module}")
    return found


def test_every_subpackage_is_a_known_layer():
    subpackages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert subpackages == set(LAYERS)


def test_imports_only_go_downstream():
    assert layer_violations(PACKAGE) == []


def test_an_upstream_import_is_reported(tmp_path):
    for layer in LAYERS:
        (tmp_path / layer).mkdir()
    (tmp_path / "sim" / "bad.py").write_text("def f():\n    from gendrive.report import render_gif\n")
    (tmp_path / "data" / "fixture.py").write_text("import gendrive.testing\n")
    (tmp_path / "report" / "fine.py").write_text("from gendrive.sim.evaluate import evaluate\n")
    assert layer_violations(tmp_path) == [
        "data/fixture.py imports gendrive.testing",
        "sim/bad.py imports gendrive.report",
    ]
