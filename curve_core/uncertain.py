"""When a prediction is flagged ``uncertain``: a stated target, not a percentile of the output.

A prediction is uncertain when either holds:

- its expected error rate exceeds ``error_rate``: with a calibrated probability ``p``, the
  decision at 0.5 is wrong with probability ``min(p, 1 - p)``;
- its window lies outside the training distribution, where the calibration was not measured:
  the shift score is above ``shift_threshold``, the ``shift_quantile`` of the source reference
  (the checkpoint's ``reference["shift"]``).

Checkpoints without a shift reference (curve-v1, curve-v2) keep their rule: the aleatoric
uncertainty above the reference's 90th percentile (``reference["uncertainty_threshold"]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

ERROR_RATE = 0.2  # the expected error rate above which a prediction is flagged
SHIFT_QUANTILE = 0.99  # of the source reference's shift scores


@dataclass(frozen=True)
class UncertainRule:
    """The ``uncertain`` flag's thresholds (``inf``: that test never flags)."""

    error_rate: float = math.inf
    shift_threshold: float = math.inf
    uncertainty_threshold: float = math.inf

    @classmethod
    def from_reference(cls, reference: dict[str, Any] | None) -> UncertainRule:
        """The rule a checkpoint's ``reference`` block states (no reference: never flags)."""
        block = reference or {}
        rule = block.get("uncertain_rule")
        if rule is not None:
            return cls(float(rule["error_rate"]), float(rule["shift_threshold"]))
        threshold = block.get("uncertainty_threshold")
        return cls(uncertainty_threshold=math.inf if threshold is None else float(threshold))

    def flags(self, probability: float, uncertainty: float, shift: float | None) -> bool:
        """Whether one prediction is uncertain."""
        if min(probability, 1.0 - probability) > self.error_rate:
            return True
        if shift is not None and shift > self.shift_threshold:
            return True
        return uncertainty > self.uncertainty_threshold
