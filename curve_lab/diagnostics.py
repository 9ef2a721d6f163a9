"""Evaluation sets that isolate CURVE's claim; the frozen presets stay.

- **Cue counterfactuals**: the protocol's source test split regenerated with the light/sign cue
  independent of the label (``cue_p_risky = cue_p_safe = 0.5``), always on (1/1) and always
  off (0/0). The cue is an observation knob, so the three sets share the episodes, windows and
  labels (and the detector noise, which is drawn before the clutter): they differ only in the
  clutter boxes. The **cue logit effect** is the mean logit of the collision probability on
  "always" minus on "never", over the same windows.
- **The shift decomposed**: the source test split seen through the shifted domain's camera
  only (resolution and mount), its weather only, or with the cue removed from the label
  (0.5/0.5), beside the zero-shot ``shifted`` set in full and restricted to the windows whose
  episode stages a conflict the source domain has (or none).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from curve_core.config import CurveConfig
from curve_core.model.curve import CurveModel
from curve_lab.dataset import SequenceTensors
from curve_lab.experiments import ProtocolSizes, shifted_test, source_test, to_tensors
from curve_lab.metrics import risk_metrics
from curve_lab.sim import get_preset
from curve_lab.train import predict

CUE_SETS: dict[str, float] = {"cue_independent": 0.5, "cue_always": 1.0, "cue_never": 0.0}
CAMERA_FIELDS = (
    "image_width",
    "image_height",
    "camera_height_m",
    "camera_pitch_deg",
    "camera_roll_deg",
    "camera_hfov_deg",
    "camera_forward_m",
)


def shift_overrides() -> dict[str, dict[str, Any]]:
    """Preset overrides of the source domain that apply one part of the shift each."""
    shifted = get_preset("shifted")
    return {
        "camera": {name: getattr(shifted, name) for name in CAMERA_FIELDS},
        "weather": {"weather_mix": dict(shifted.weather_mix)},
    }


def source_conflicts() -> frozenset[str]:
    """The scenarios the source domain stages: its conflict types and ordinary driving."""
    return frozenset(get_preset("source").conflict_mix) | {"none"}


@dataclass
class DiagnosticSets:
    """The counterfactual and shift-decomposition sets of one protocol (name -> data)."""

    cue: dict[str, SequenceTensors]
    shift: dict[str, SequenceTensors]

    def describe(self) -> dict[str, dict[str, object]]:
        def part(d: SequenceTensors) -> dict[str, object]:
            return {"sequences": len(d), "positive_ratio": round(float(d.label.float().mean()), 4)}

        return {
            "cue": {k: part(v) for k, v in self.cue.items()},
            "shift": {k: part(v) for k, v in self.shift.items()},
        }


def build_diagnostic_sets(
    protocol: str, config: CurveConfig, sizes: ProtocolSizes
) -> DiagnosticSets:
    """Generate every diagnostic set of ``protocol`` deterministically (same seeds as the
    benchmark's test splits)."""
    t = config.window

    def source(**overrides: Any) -> SequenceTensors:
        return to_tensors(source_test(protocol, sizes, t, **overrides), config)

    cue = {name: source(cue_p_risky=p, cue_p_safe=p) for name, p in CUE_SETS.items()}
    shifted = shifted_test(protocol, sizes, t)
    known = source_conflicts()
    shift = {name: source(**overrides) for name, overrides in shift_overrides().items()}
    shift["cue_removed"] = cue["cue_independent"]
    shift["shifted_source_conflicts"] = to_tensors(
        [s for s in shifted if s.meta["scenario"] in known], config
    )
    shift["shifted"] = to_tensors(shifted, config)
    return DiagnosticSets(cue, shift)


def diagnose(model: CurveModel, sets: DiagnosticSets) -> dict[str, Any]:
    """Acc/AUC/MCC and mean logit on every set, and the cue logit effect.

    Returns ``{"cue": {set: metrics}, "cue_logit_effect": float, "cue_logit_effect_std":
    float (std of the per-window differences), "cue_logit_effect_served": float (on the
    calibrated logit), "shift": {set: metrics}}``.
    """
    logits: dict[str, np.ndarray] = {}

    def measure(data: SequenceTensors, name: str) -> dict[str, float]:
        out = predict(model, data)
        assert out.logit is not None
        logits[name] = out.logit.astype(np.float64)
        metrics = risk_metrics(out.probability, out.label)
        return metrics | {"mean_logit": float(logits[name].mean())}

    cue = {name: measure(data, name) for name, data in sets.cue.items()}
    shift = {
        name: cue["cue_independent"] if name == "cue_removed" else measure(data, name)
        for name, data in sets.shift.items()
    }
    paired = logits["cue_always"] - logits["cue_never"]  # same windows, clutter differs
    return {
        "cue": cue,
        "cue_logit_effect": float(paired.mean()),
        "cue_logit_effect_std": float(paired.std()),
        # On the logit of the probability the service returns (Platt's a times the raw effect).
        "cue_logit_effect_served": float(paired.mean()) * model.config.calibration_scale,
        "shift": shift,
    }


def checkpoint_blocks(figures: dict[str, Any], sets: DiagnosticSets) -> dict[str, Any]:
    """The checkpoint JSON's ``cue_effect`` and ``shift_decomposition`` from :func:`diagnose`."""
    described = sets.describe()
    return {
        "cue_effect": {
            "logit_effect": figures["cue_logit_effect"],
            "logit_effect_std": figures["cue_logit_effect_std"],
            "served_logit_effect": figures.get("cue_logit_effect_served"),
            "sets": {k: v | described["cue"][k] for k, v in figures["cue"].items()},
        },
        "shift_decomposition": {k: v | described["shift"][k] for k, v in figures["shift"].items()},
    }
