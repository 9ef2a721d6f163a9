"""`curve bench behaviour`: a table row per test, a summary, the JSON rows and the exit code."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from curve_core.checkpoint import save_checkpoint
from curve_core.cli import main as cli_main
from curve_core.model.curve import CurveModel
from curve_lab.bench import behaviour
from curve_lab.commands import BENCHES
from tests.factories import tiny_config

ROW = re.compile(r"^\| (?:[^|\\]|\\\|)+( \| (?:[^|\\]|\\\|)+){5} \|$")  # six cells, \| escaped


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(3)
    path = tmp_path_factory.mktemp("weights") / "tiny"
    save_checkpoint(CurveModel(tiny_config()).eval(), path, name="tiny", version="0.0.1")
    return path


def test_the_bench_is_registered() -> None:
    assert BENCHES["behaviour"] == "curve_lab.bench.behaviour"


@pytest.mark.slow  # the suite on a checkpoint, in a subprocess
def test_it_prints_a_row_per_test_and_writes_them(
    tiny_checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rows.json"
    assert behaviour.main([str(tiny_checkpoint), "--fast", "--json", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    document = json.loads(out.read_text())
    rows = document["rows"]
    assert document["suite"] == "fast" and document["sha256"]
    assert lines[1] == "| test | family | metric | value | threshold | pass |"
    table = lines[3 : 3 + len(rows)]
    assert len(rows) == 39 and all(ROW.match(line) for line in table), table
    assert "mean \\|Δlogit\\|" in "\n".join(table)
    passed = sum(r["passed"] for r in rows)
    assert lines[-1].startswith(f"{passed}/{len(rows)} passed (functionality ")
    assert set(rows[0]) == {"name", "family", "metric", "value", "threshold", "bound", "passed"}


@pytest.mark.slow  # the suite twice, in subprocesses
def test_strict_exits_1_exactly_when_a_test_fails(tiny_checkpoint: Path, tmp_path: Path) -> None:
    out = tmp_path / "rows.json"
    assert behaviour.main([str(tiny_checkpoint), "--fast", "--strict", "--json", str(out)]) == 1
    assert not all(r["passed"] for r in json.loads(out.read_text())["rows"])
    # Through `curve bench`, which runs the module as a script: the status reaches the shell.
    command = ["bench", "behaviour", str(tiny_checkpoint), "--fast", "--strict"]
    completed = subprocess.run(
        [sys.executable, "-m", "curve_core.cli", *command], capture_output=True, text=True
    )
    assert completed.returncode == 1, completed.stderr
    assert "FAILED" in completed.stdout.splitlines()[-1]


def test_its_usage_names_the_command_typed(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        cli_main(["bench", "behaviour", "--help"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith("usage: curve bench behaviour ")
