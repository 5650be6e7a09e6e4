"""The numeric core takes arrays and returns arrays: no I/O, clocks or logging."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import companion

CORE_ROOT = Path(companion.__file__).parent
CORE_PARTS = ["estimation", "geometry", "prediction", "terrain", "pipeline.py", "samples.py"]
ALLOWED_TOP_LEVEL = {"__future__", "numpy", "scipy", "filterpy", "math", "dataclasses", "enum",
                     "typing", "collections", "functools", "itertools", "abc", "companion",
                     "pymap3d", "warnings"}
FORBIDDEN_COMPANION = ("companion.link", "companion.service")


def _core_files() -> list[Path]:
    files = []
    for part in CORE_PARTS:
        path = CORE_ROOT / part
        if path.is_dir():
            files.extend(sorted(path.rglob("*.py")))
        elif path.exists():
            files.append(path)
    return files


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.append(node.module)
    return names


@pytest.mark.parametrize("path", _core_files(), ids=lambda p: str(p.relative_to(CORE_ROOT)))
def test_core_module_imports_only_numeric_libraries(path: Path) -> None:
    for name in _imports(path):
        top = name.split(".")[0]
        assert top in ALLOWED_TOP_LEVEL, f"{path.name} imports {name}"
        assert not name.startswith(FORBIDDEN_COMPANION), f"{path.name} imports the shell: {name}"


def test_core_has_modules_to_check() -> None:
    assert len(_core_files()) >= 2
