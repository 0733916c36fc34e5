"""Architecture contract (docs/architecture.md, "Packages"): which package may import which.

engine ← sfm ← lighting ← app.pipeline ← app.cli / app.editor: a package imports only those to its
left; only app.editor imports Qt; every import names the installed package ``panocomp.…``.
"""
import ast
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("app", "engine", "sfm", "lighting", "resources")
QT = ("PySide6", "PyQt5", "PyQt6", "shiboken6", "pytestqt", "qtpy", "superqt")
MAY_IMPORT = {            # package → the panocomp packages it may import (besides itself)
    "engine": set(),
    "sfm": {"engine"},
    "lighting": {"engine", "sfm"},
    "app.pipeline": {"engine", "sfm", "lighting"},
    "app.cli": {"engine", "sfm", "lighting", "app.pipeline"},
    "app.editor": {"engine", "sfm", "lighting", "app.pipeline"},
}


def module_of(path: Path) -> list[str]:
    """Dotted name of a source file under ROOT, as installed (without the ``panocomp.`` prefix)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def imported_modules(path: Path):
    """(line, absolute module name) of every import in the file, relative imports resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module_of(path)
    if path.name != "__init__.py":
        package = package[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                yield node.lineno, "panocomp." + ".".join(base + ([node.module] if node.module else []))
            elif node.module:
                yield node.lineno, node.module


def layer_of(parts: list[str]) -> str | None:
    """The MAY_IMPORT key of a dotted panocomp name (parts without the prefix)."""
    if not parts:
        return None
    if parts[0] == "app":
        return "app." + parts[1] if len(parts) > 1 and f"app.{parts[1]}" in MAY_IMPORT else "app"
    return parts[0]


def source_files(*packages: str):
    for package in packages:
        yield from sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("layer", sorted(MAY_IMPORT))
def test_each_package_imports_only_the_layers_below_it(layer):
    bad = []
    folder = ROOT.joinpath(*layer.split("."))
    for path in sorted(folder.rglob("*.py")) if folder.is_dir() else []:
        for lineno, name in imported_modules(path):
            parts = name.split(".")
            if parts[0] in QT and layer != "app.editor":
                bad.append(f"{path.relative_to(ROOT)}:{lineno} imports Qt ({name}): only app/editor may")
            if parts[0] != "panocomp":
                continue
            target = layer_of(parts[1:])
            if target not in (layer, None, "resources") and target not in MAY_IMPORT[layer]:
                bad.append(f"{path.relative_to(ROOT)}:{lineno} imports {name}: {layer} may import "
                           f"{sorted(MAY_IMPORT[layer]) or 'no other panocomp package'}")
    assert not bad, "\n".join(bad)


def test_every_app_module_belongs_to_a_layer():
    """A module directly in app/ (besides the package files) would escape the layering above."""
    stray = [p.name for p in (ROOT / "app").glob("*.py") if p.name not in ("__init__.py", "__main__.py")]
    assert not stray, f"app/ modules outside app.cli / app.pipeline / app.editor: {stray}"


def test_imports_name_the_installed_package():
    """``import engine`` works from a checkout but not once installed (the folders install as
    panocomp.engine …), and would pick up another distribution's ``engine``."""
    bad = []
    for path in source_files(*SOURCES, "tests", "bench", "tools"):
        for lineno, name in imported_modules(path):
            if name.split(".")[0] in SOURCES:
                bad.append(f"{path.relative_to(ROOT)}:{lineno} imports {name}")
    assert not bad, "\n".join(bad)


def test_pyproject_installs_every_package_folder():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    folders = {"panocomp." + ".".join(module_of(p)) for p in source_files(*SOURCES) if p.name == "__init__.py"}
    assert set(cfg["packages"]) == folders
    assert cfg["package-dir"] == {f"panocomp.{s}": s for s in SOURCES}


def test_no_pickle_in_product_code():
    bad = []
    for path in source_files("app", "engine", "sfm", "lighting"):
        text = path.read_text(encoding="utf-8")
        for needle in ("pickle.load", "allow_pickle=True", "torch.load("):
            if needle in text:
                bad.append(f"{path.relative_to(ROOT)}: {needle}")
    assert not bad, "\n".join(bad)


def test_no_source_file_over_600_lines():
    long = [f"{p.relative_to(ROOT)}: {n}" for p in source_files(*SOURCES, "tests", "bench", "tools")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > 600]
    assert not long, "\n".join(long)


def test_readme_starts_with_the_two_setup_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("```bash", 1)[1].split("```", 1)[0].strip().splitlines()
    assert len(block) == 2
    assert block[0].startswith("bash tools/setup.sh ") and "panocomp demo" in block[0]
    assert block[1].startswith("bash tools/setup.sh --dev ") and "pytest" in block[1]
    assert "grep -m1 -E '^bash tools/setup.sh --dev '" in (ROOT / ".ci" / "run").read_text()
