"""Typed results of an evaluation: one record per trained run, per-variant summaries, the report.

``EvaluationReport.to_dict`` is what ``evaluation.json`` holds; ``from_dict`` reads it back
(``curve report`` merges such files). Summaries, noise and adaptation tables are derived from
the runs (:func:`curve_lab.pipeline.finalise`), so they are rebuilt, not read.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

Stat = dict[str, float]  # {"mean", "std", "n"}: :func:`curve_lab.experiments.mean_std`
Row = dict[str, Any]  # one row of a per-sigma or per-fraction table


@dataclass
class RunRecord:
    """One trained (or loaded) model of a variant and seed, evaluated.

    ``test``/``shifted`` hold Acc, AUC, MCC and the graph statistics; ``separation`` the mean
    uncertainty of correct and wrong predictions per split. Keys a newer run writes that this
    version does not know are kept in ``extra`` and written back unchanged.
    """

    variant: str
    seed: int
    tau: float
    best_epoch: int
    epochs_run: int
    train_seconds: float
    val_auc: float
    test: dict[str, float]
    shifted: dict[str, float]
    separation: dict[str, dict[str, float]]
    dota_zero_shot: dict[str, Any] | None = None
    noise: list[Row] | None = None
    adaptation: list[Row] | None = None
    health: dict[str, Any] | None = None  # :func:`curve_lab.pipeline.run_health`
    diagnostics: dict[str, Any] | None = None  # :mod:`curve_lab.diagnostics`
    calibration: dict[str, Any] | None = None  # :func:`curve_lab.posthoc.fit_posthoc`
    posthoc: dict[str, Any] | None = None  # :func:`curve_lab.posthoc.posthoc_figures`
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunRecord:
        known = {f.name for f in fields(cls)} - {"extra"}
        return cls(
            **{k: v for k, v in data.items() if k in known},
            extra={k: v for k, v in data.items() if k not in known},
        )

    def to_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in asdict(self).items() if k != "extra" and v is not None}
        return out | self.extra


@dataclass
class VariantSummary:
    """Mean ± std over the seeds of one variant."""

    seeds: list[int]
    test: dict[str, Stat]
    shifted: dict[str, Stat]
    separation: dict[str, dict[str, Stat]]
    dota_auc: Stat
    tau: list[float]
    train_seconds: list[float]
    epochs_run: list[int] = field(default_factory=list)
    best_epoch: list[int] = field(default_factory=list)
    # Mean ± std of the diagnostic figures (``"cue.cue_always.auc"``, ``"cue_logit_effect"``, …)
    # over the seeds that have them; per-seed health figures as lists.
    diagnostics: dict[str, Stat] = field(default_factory=dict)
    health: dict[str, list[Any]] = field(default_factory=dict)
    # Mean ± std of the post-hoc figures (``"test.ece"``, ``"shift_auroc.shift"``, …).
    posthoc: dict[str, Stat] = field(default_factory=dict)


@dataclass
class EvaluationReport:
    """Everything ``curve evaluate`` (or ``curve report``) writes to ``evaluation.json``."""

    protocol: str
    benchmark: dict[str, Any]
    train_config: dict[str, Any]
    sizes: dict[str, int]
    runs: list[RunRecord] = field(default_factory=list)
    merged_from: list[str] | None = None
    diagnostic_sets: dict[str, Any] | None = None  # sizes of the sets ``curve diagnose`` used
    # Derived from the runs by ``finalise``:
    summary: dict[str, VariantSummary] = field(default_factory=dict)
    noise: dict[str, list[Row]] = field(default_factory=dict)
    adaptation: dict[str, list[Row]] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EvaluationReport:
        """Read ``evaluation.json`` (derived tables as written; ``finalise`` rebuilds them)."""
        return cls(
            protocol=data["protocol"],
            benchmark=data["benchmark"],
            train_config=data["train_config"],
            sizes=data["sizes"],
            runs=[RunRecord.from_dict(r) for r in data["runs"]],
            merged_from=data.get("merged_from"),
            diagnostic_sets=data.get("diagnostic_sets"),
            summary={k: VariantSummary(**v) for k, v in data.get("summary", {}).items()},
            noise=data.get("noise", {}),
            adaptation=data.get("adaptation", {}),
        )

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "protocol": self.protocol,
            "benchmark": self.benchmark,
            "train_config": self.train_config,
            "sizes": self.sizes,
            "runs": [r.to_dict() for r in self.runs],
        }
        for key in ("merged_from", "diagnostic_sets"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        if self.summary:
            out["summary"] = {name: asdict(s) for name, s in self.summary.items()}
        for key in ("noise", "adaptation"):
            if getattr(self, key):
                out[key] = getattr(self, key)
        return out
