"""The behavioural ship gate: the shipped checkpoint's fast-suite results, held as a ratchet.

Whatever ``service/settings.py`` serves by default is the checkpoint judged here. Every row it
passes must keep passing; the rows it fails are listed below by name, for that checkpoint's
sha256 only, with the value measured when it shipped (``curve bench behaviour CHECKPOINT
--fast``). A listed row that starts passing fails the gate too, so the list only shrinks. A new
checkpoint starts with no list: it ships when it passes every row, or with its own list and the
card saying so. The thresholds are the suite's (``curve_lab/behaviour/suite.py``) and are not
relaxed here.
"""

from __future__ import annotations

import pytest

from curve_core.checkpoint import load_checkpoint
from curve_lab.behaviour.scorer import ModelScorer
from curve_lab.behaviour.suite import FAST, run_suite
from curve_lab.bench.behaviour import table
from tests.curve_lab.behaviour.helpers import SHIPPED_CHECKPOINT

# curve-v3 (weights/README.md, "Behavioural suite"): the rows it fails, as measured at shipping.
KNOWN_FAILURES: dict[str, frozenset[tuple[str, str]]] = {
    "5e0b8fb33b81e8b776c227cdd308bd58cb0dd2e7ac1737f01b2c92b116cb63ff": frozenset(
        {
            ("closing_lead > steady_traffic", "AUC"),  # 0.689
            ("closing_lead > passing_vehicle", "AUC"),  # 0.299
            ("closing_lead > parked_cars", "AUC"),  # 0.604
            ("closing_lead > stopped_traffic", "AUC"),  # 0.512
            ("braking_lead > steady_traffic", "AUC"),  # 0.822
            ("braking_lead > passing_vehicle", "AUC"),  # 0.411
            ("braking_lead > parked_cars", "AUC"),  # 0.638
            ("braking_lead > stopped_traffic", "AUC"),  # 0.654
            ("cut_in_right > parked_cars", "AUC"),  # 0.838
            ("crossing_pedestrian > passing_vehicle", "AUC"),  # 0.375
            ("crossing_pedestrian > parked_cars", "AUC"),  # 0.605
            ("crossing_pedestrian > stopped_traffic", "AUC"),  # 0.701
            ("faster_approach", "share higher"),  # 0.062
            ("smaller_gap", "share higher"),  # 0.875
        }
    ),
}


@pytest.mark.ship_gate
def test_the_shipped_checkpoint_holds_its_behavioural_results() -> None:
    checkpoint = load_checkpoint(SHIPPED_CHECKPOINT)
    known = KNOWN_FAILURES.get(checkpoint.sha256, frozenset())
    rows = run_suite(ModelScorer(checkpoint.model), checkpoint.config.window, FAST)
    regressed = [r for r in rows if not r.passed and (r.name, r.metric) not in known]
    assert not regressed, (
        f"{SHIPPED_CHECKPOINT.name} fails {len(regressed)} behavioural tests it is not known to "
        f"fail (curve bench behaviour {SHIPPED_CHECKPOINT} --fast):\n" + "\n".join(table(regressed))
    )
    fixed = sorted(
        key for key in known if any(r.passed and (r.name, r.metric) == key for r in rows)
    )
    assert not fixed, f"now passing, remove from KNOWN_FAILURES: {fixed}"
    assert {(r.name, r.metric) for r in rows} >= known, "a known failure names no test of the suite"
