"""The `uncertain` flag's rule: expected error rate, shift, or (old checkpoints) uncertainty."""

from __future__ import annotations

import math

from curve_core.uncertain import UncertainRule


def test_a_checkpoint_with_a_shift_reference_flags_error_rate_or_shift() -> None:
    rule = UncertainRule.from_reference(
        {"uncertain_rule": {"error_rate": 0.2, "shift_threshold": 3.0}, "uncertainty_threshold": 0}
    )
    assert not rule.flags(0.05, uncertainty=9.0, shift=1.0)  # the old threshold is not used
    assert rule.flags(0.3, uncertainty=0.0, shift=1.0)  # wrong 30 % of the time either way
    assert rule.flags(0.75, uncertainty=0.0, shift=1.0)
    assert not rule.flags(0.85, uncertainty=0.0, shift=1.0)
    assert rule.flags(0.01, uncertainty=0.0, shift=3.5)


def test_an_old_checkpoint_keeps_its_uncertainty_percentile_and_no_reference_never_flags() -> None:
    rule = UncertainRule.from_reference({"uncertainty_threshold": 0.6})
    assert rule.error_rate == math.inf
    assert rule.flags(0.5, uncertainty=0.7, shift=None)
    assert not rule.flags(0.5, uncertainty=0.5, shift=None)
    assert not UncertainRule.from_reference(None).flags(0.5, uncertainty=99.0, shift=99.0)
