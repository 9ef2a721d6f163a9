"""``curve diagnose``: the diagnostic sets measured on saved models, merged into a report.

Models are the checkpoints ``curve evaluate`` saves per run (``parts/*/models/*``) and the
shipped checkpoint; each is matched to its run in the report by variant (the run it was
shipped from, ``provenance.variant``, else the checkpoint's ``name``) and seed
(``provenance.seed``), so no model is retrained.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path

from curve_core.checkpoint import load_checkpoint, update_checkpoint_meta
from curve_core.config import CurveConfig
from curve_lab.diagnostics import build_diagnostic_sets, checkpoint_blocks, diagnose
from curve_lab.experiments import ProtocolSizes
from curve_lab.pipeline import finalise, publish
from curve_lab.results import EvaluationReport

log = logging.getLogger(__name__)


def _keep_in_part(model: Path, key: tuple[str, int], figures: dict) -> None:
    """A run model's figures also go into its own part (``<part>/models/<model>``), so merging
    the parts again (``curve report``) keeps them."""
    part = model.parent.parent / "evaluation.json"
    if model.parent.name != "models" or not part.is_file():
        return
    report = EvaluationReport.from_dict(json.loads(part.read_text()))
    for run in report.runs:
        if (run.variant, run.seed) == key:
            run.diagnostics = figures
    publish(finalise(report), part.parent, None)


def diagnose_report(
    report_path: Path, models: Sequence[Path], checkpoint: Path | None = None
) -> EvaluationReport:
    """Measure every model on the report's diagnostic sets; rewrite the report beside it.

    ``checkpoint`` (the shipped model, also one of the report's runs) gets its own
    figures as ``cue_effect`` and ``shift_decomposition`` in its JSON, and the merged tables.
    """
    report = EvaluationReport.from_dict(json.loads(report_path.read_text()))
    known = {f.name for f in fields(ProtocolSizes)}
    sizes = ProtocolSizes(**{k: v for k, v in report.sizes.items() if k in known})
    sets = build_diagnostic_sets(report.protocol, CurveConfig(), sizes)
    runs = {(r.variant, r.seed): r for r in report.runs}
    paths = [*models, *([checkpoint] if checkpoint is not None else [])]
    for path in paths:
        loaded = load_checkpoint(path)
        prov = loaded.meta.get("provenance", {})
        key = (prov.get("variant") or loaded.meta["name"], int(prov.get("seed", 0)))
        if key not in runs:
            raise ValueError(f"{path}: no run {key[0]} seed {key[1]} in {report_path}")
        figures = diagnose(loaded.model, sets)
        runs[key].diagnostics = figures
        _keep_in_part(path, key, figures)
        log.info("%s seed %d: cue logit effect %.3f", key[0], key[1], figures["cue_logit_effect"])
        if checkpoint is not None and path == checkpoint:
            update_checkpoint_meta(checkpoint, **checkpoint_blocks(figures, sets))
    report.diagnostic_sets = sets.describe()
    publish(finalise(report), report_path.parent, checkpoint)
    return report
