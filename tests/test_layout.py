"""The tests' own house rules: a test module imports helpers, never another test module; a
fixture shared by the whole suite is defined once; no package imports the tests."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"
PACKAGES = ("curve_core", "curve_lab", "service", "curve_client")


def imported_modules(path: Path) -> Iterator[str]:
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and node.module is not None and node.level == 0:
            yield node.module
        elif isinstance(node, ast.ImportFrom):  # relative: ``from .test_x import y``
            yield "." * node.level + (node.module or "")
        elif isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)


def is_test_module(module: str) -> bool:
    return module.rpartition(".")[2].startswith("test_")


def test_no_test_module_imports_another() -> None:
    offenders = [
        f"{path.relative_to(ROOT)} imports {module}"
        for path in sorted(TESTS.rglob("*.py"))
        for module in imported_modules(path)
        if is_test_module(module)
    ]
    assert offenders == [], "shared code belongs in a helpers module or a conftest.py"


def test_the_detector_sees_an_import_of_a_test_module(tmp_path: Path) -> None:
    module = tmp_path / "test_example.py"
    module.write_text("from tests.service.test_limits import x\nfrom .test_other import y\n")
    assert [m for m in imported_modules(module) if is_test_module(m)] == [
        "tests.service.test_limits",
        ".test_other",
    ]


def test_anyio_backend_is_defined_once() -> None:
    defined = [
        path.relative_to(ROOT)
        for path in sorted(TESTS.rglob("*.py"))
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.FunctionDef) and node.name == "anyio_backend"
    ]
    assert defined == [Path("tests/conftest.py")]


@pytest.mark.parametrize("package", PACKAGES)
def test_no_package_imports_the_tests(package: str) -> None:
    offenders = [
        str(path.relative_to(ROOT))
        for path in sorted((ROOT / package).rglob("*.py"))
        if any(m == "tests" or m.startswith("tests.") for m in imported_modules(path))
    ]
    assert offenders == []
