"""The three layers hold: the core stays light, the service imports no lab code, one CLI."""

from __future__ import annotations

import argparse
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from curve_core.cli import build_parser, discover

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = {
    "serve", "train", "evaluate", "report", "diagnose", "plot", "replay", "loadtest", "sim",
    "bench", "openapi", "reference", "posthoc",
}  # fmt: skip
LAB_COMMANDS = {
    "train", "evaluate", "report", "diagnose", "plot", "sim", "bench", "reference", "posthoc",
}  # fmt: skip


def _python(code: str) -> str:
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    return done.stdout


def test_curve_help_lists_every_subcommand_and_imports_no_torch() -> None:
    out = _python(
        "import contextlib, io, sys\n"
        "from curve_core.cli import main\n"
        "buf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf), contextlib.suppress(SystemExit):\n"
        "    main(['--help'])\n"
        "heavy = sorted(m for m in ('torch', 'numpy', 'fastapi', 'sklearn') if m in sys.modules)\n"
        "print(buf.getvalue()); print('HEAVY', heavy)\n"
    )
    assert "HEAVY []" in out
    for name in COMMANDS:
        assert f"    {name} " in out, name


def test_creating_the_app_imports_no_lab_code() -> None:
    out = _python(
        "import sys\n"
        "from service.main import create_app\n"
        "from service.settings import Settings\n"
        "create_app(Settings())\n"
        "bad = ('sklearn', 'matplotlib', 'curve_lab')\n"
        "print(sorted(m for m in sys.modules if m.startswith(bad)))\n"
    )
    assert out.strip() == "[]"


def test_every_top_level_package_has_a_layer_contract() -> None:
    linter = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    packages = {p.parent.name for p in ROOT.glob("*/__init__.py")} - {"tests"}
    assert set(linter["root_packages"]) == packages
    sources = {m for c in linter["contracts"] for m in c["source_modules"]}
    assert sources == packages


def test_a_command_whose_package_is_not_installed_is_left_out() -> None:
    # The serve image ships no curve_lab: its `curve --help` lists only what it can run.
    out = _python(
        "import sys\n"
        "sys.modules['curve_lab'] = None  # as if the package were not installed\n"
        "from curve_core.cli import discover\n"
        "print(sorted(c.name for c in discover()))\n"
    )
    names = set(eval(out))
    assert names == COMMANDS - LAB_COMMANDS


def test_every_subcommand_is_registered_once() -> None:
    names = [c.name for c in discover()]
    assert sorted(names) == sorted(COMMANDS)


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_flag_has_help_and_shows_its_default(name: str) -> None:
    parser = build_parser([name], discover())
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    command = sub.choices[name]
    assert issubclass(command.formatter_class, argparse.ArgumentDefaultsHelpFormatter)
    for action in command._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help and action.help != argparse.SUPPRESS, (name, action.dest)


def test_curve_version() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "curve_core.cli", "--version"], capture_output=True, text=True
    )
    assert out.returncode == 0 and out.stdout.startswith("curve ")


def test_the_benchmark_apps_are_in_no_installed_package() -> None:
    """``benchmarks/`` (the echo and naive apps, one loading a checkpoint at import) stays out of
    the wheel and the image: the packages setuptools finds are the four layers' only."""
    from setuptools import find_packages

    include = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    packages = find_packages(ROOT, include=include["packages"]["find"]["include"])
    assert {p.partition(".")[0] for p in packages} == {
        "curve_core",
        "curve_lab",
        "service",
        "curve_client",
    }
    assert not any(p.endswith(".bench") and p.startswith("service") for p in packages)
    assert (ROOT / "benchmarks" / "echo_app.py").is_file()
    assert not (ROOT / "benchmarks" / "__init__.py").exists()
