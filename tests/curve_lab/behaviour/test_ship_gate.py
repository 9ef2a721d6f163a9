"""The behavioural ship gate: the shipped checkpoint passes every test of the fast suite.

Whatever ``service/settings.py`` serves by default is the checkpoint judged here; a checkpoint
that fails any row does not ship. The thresholds are the suite's (``curve_lab/behaviour/suite.py``)
and are not relaxed here.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from curve_core.checkpoint import load_checkpoint
from curve_lab.behaviour.scorer import ModelScorer
from curve_lab.behaviour.suite import FAST, run_suite
from curve_lab.bench.behaviour import table
from service.settings import Settings

SHIPPED_CHECKPOINT = Path(Settings.model_fields["checkpoint"].default)


@pytest.mark.ship_gate
def test_the_shipped_checkpoint_passes_the_behavioural_gate() -> None:
    checkpoint = load_checkpoint(SHIPPED_CHECKPOINT)
    rows = run_suite(ModelScorer(checkpoint.model), checkpoint.config.window, FAST)
    failed = [r for r in rows if not r.passed]
    report = "\n".join(table(failed))
    assert not failed, (
        f"{SHIPPED_CHECKPOINT.name} fails {len(failed)} of {len(rows)} behavioural tests "
        f"(curve bench behaviour {SHIPPED_CHECKPOINT} --fast):\n{report}"
    )
