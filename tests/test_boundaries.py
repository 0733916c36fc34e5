"""Architecture contract: the headless libraries never import Qt or the app package."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = ("PySide6", "PyQt5", "PyQt6", "shiboken6", "app", "pytestqt")


def imported_modules(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module


@pytest.mark.parametrize("package", ["engine", "sfm", "lighting"])
def test_headless_packages_do_not_import_ui(package):
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for lineno, name in imported_modules(path):
            if name.split(".")[0] in FORBIDDEN:
                bad.append(f"{path.relative_to(ROOT)}:{lineno} imports {name}")
    assert not bad, "\n".join(bad)


def test_no_pickle_in_product_code():
    bad = []
    for package in ("app", "engine", "sfm", "lighting"):
        for path in (ROOT / package).rglob("*.py"):
            text = path.read_text(encoding="utf-8")
            for needle in ("pickle.load", "allow_pickle=True", "torch.load("):
                if needle in text:
                    bad.append(f"{path.relative_to(ROOT)}: {needle}")
    assert not bad, "\n".join(bad)


def test_readme_starts_with_the_two_setup_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("```bash", 1)[1].split("```", 1)[0].strip().splitlines()
    assert len(block) == 2
    assert block[0].startswith("bash tools/setup.sh ") and "panocomp demo" in block[0]
    assert block[1].startswith("bash tools/setup.sh --dev ") and "pytest" in block[1]
    assert "grep -m1 -E '^bash tools/setup.sh --dev '" in (ROOT / ".ci" / "run").read_text()
