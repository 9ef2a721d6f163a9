"""``curve train`` and ``curve evaluate``: the shipped checkpoint and the paper's tables."""

from __future__ import annotations

import itertools
import json
import logging
import math
import platform
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from curve_core.checkpoint import (
    load_checkpoint,
    read_checkpoint_json,
    save_checkpoint,
    update_checkpoint_meta,
)
from curve_core.config import CurveConfig
from curve_lab.dataset import SequenceTensors
from curve_lab.diagnostics import build_diagnostic_sets, checkpoint_blocks, diagnose
from curve_lab.dota import load_clips
from curve_lab.evaluation import (
    adaptation,
    ci_check,
    dota_zero_shot,
    noise_robustness,
    reference_distribution,
)
from curve_lab.experiments import (
    ABLATIONS,
    BASELINES,
    VARIANTS,
    Benchmark,
    ProtocolSizes,
    Run,
    build_benchmark,
    mean_std,
    to_tensors,
    train_run,
)
from curve_lab.health import graph_health, relation_spread, training_health
from curve_lab.progress import epoch_bar, runs_bar
from curve_lab.report import (
    ablation_table,
    calibration_table,
    cell,
    cue_table,
    curve_rows,
    health_table,
    main_table,
    separation_table,
    shift_signal_table,
    shift_table,
    spread_table,
)
from curve_lab.results import EvaluationReport, Row, RunRecord, Stat, VariantSummary
from curve_lab.sim import generate_sequences, get_preset
from curve_lab.sim.config import GENERATOR_VERSION
from curve_lab.train import TrainConfig, TrainResult, predict

log = logging.getLogger(__name__)

NOISE_METHODS = ("curve", "rs2g_0.25")  # the paper's noise table: CURVE vs RS2G
ADAPTATION_METHODS = ("curve", "rs2g_0.25", "rule_based")
# curve-v3: config version 4, the shift score on input statistics (docs/model.md)
CHECKPOINT_VERSION = "3.1.0"
# What a model trained here calls itself: not the shipped one (``curve posthoc --ship`` writes
# the shipped checkpoint's plain version).
LOCAL_VERSION = CHECKPOINT_VERSION + "+local"


@dataclass
class TrainJob:
    """Everything ``curve train`` needs; CLI flags parse into it."""

    out: Path = Path("weights/curve-v3")
    protocol: str = "windows"
    seed: int = 0
    sizes: ProtocolSizes = field(default_factory=ProtocolSizes)
    train: TrainConfig = field(default_factory=TrainConfig)
    dota: bool = True
    diagnostics: bool = True  # cue counterfactuals and the shift decomposition


def provenance(job_train: TrainConfig, bench: Benchmark, seconds: float, **extra: Any) -> dict:
    return {
        "generator_version": GENERATOR_VERSION,
        "presets": {"train": "source", "zero_shot": "shifted"},
        "benchmark": bench.describe(),
        "train_config": job_train.to_dict(),
        "training_wall_seconds": round(seconds, 1),
        "machine": f"{platform.machine()}, {torch.get_num_threads()} torch threads",
        "torch": torch.__version__,
        **extra,
    }


def run_metrics(run: Run) -> dict[str, Any]:
    """The checkpoint's ``metrics`` block: the evaluation part of the run's record."""
    record = run.summary()
    keys = ("test", "shifted", "val_auc", "separation", "posthoc")
    return {k: record[k] for k in keys if k in record}


def run_health(run: Run, bench: Benchmark) -> dict[str, Any]:
    """The training-health figures of a run (:mod:`curve_lab.health`): KL and validation AUC
    over the epochs, the train-vs-eval graph on validation, and (CURVE's graph) the spread of
    sigma_ij and alpha_ij on source validation against zero-shot shifted frames."""
    health: dict[str, Any] = {
        **training_health(run.result.history),
        **graph_health(run.model, bench.val),
    }
    if run.model.config.graph_builder == "curve":
        health["relation_spread"] = {
            "source": relation_spread(run.model, bench.val),
            "shifted": relation_spread(run.model, bench.shifted),
        }
    return health


def dota_figure(run: Run) -> dict[str, Any] | None:
    try:
        clips = load_clips()
    except FileNotFoundError as exc:
        log.warning("DoTA clips not found (%s): no real-world figure", exc)
        return None
    return dota_zero_shot(run.model, clips)


def train_shipped(job: TrainJob) -> dict[str, Any]:
    """Train CURVE on the service's windows, fit its post-hoc outputs, write the checkpoint
    (version ``LOCAL_VERSION``: a model trained here is not the shipped one)."""
    start = time.monotonic()
    config = CurveConfig()
    bench = build_benchmark(job.protocol, config, job.sizes)
    log.info("benchmark: %s", json.dumps(bench.describe()))
    with epoch_bar(f"curve seed {job.seed}", job.train.epochs) as on_epoch:
        run = train_run("curve", job.seed, bench, job.train, config, on_epoch=on_epoch)
    meta = shipped_meta(run, bench, job, time.monotonic() - start)
    save_checkpoint(run.model, job.out, name="curve", version=LOCAL_VERSION, meta=meta)
    return meta


def shipped_meta(run: Run, bench: Benchmark, job: TrainJob, seconds: float) -> dict[str, Any]:
    """Everything a shipped checkpoint's JSON records of its run beside the weights."""
    meta: dict[str, Any] = {
        "provenance": provenance(
            job.train,
            bench,
            run.result.seconds,
            seed=job.seed,
            best_epoch=run.result.best_epoch,
            epochs_run=run.result.epochs_run,
            total_wall_seconds=round(seconds, 1),
        ),
        "metrics": run_metrics(run),
        "calibration": run.calibration,
        "reference": reference_distribution(run.model, job.sizes),
        "ci_check": ci_check(run.model),
        # Training health: is the graph path learning, and on what graph.
        "health": run_health(run, bench),
        "history": run.result.history,
    }
    if job.dota and (figure := dota_figure(run)) is not None:
        meta["dota_zero_shot"] = figure
    if job.diagnostics:
        sets = build_diagnostic_sets(job.protocol, run.model.config, job.sizes)
        meta |= checkpoint_blocks(diagnose(run.model, sets), sets)
    return meta


@dataclass
class EvaluateJob:
    out: Path = Path("reports")
    protocol: str = "paper"
    seeds: tuple[int, ...] = (0, 1, 2)
    variants: tuple[str, ...] = tuple(VARIANTS)
    sizes: ProtocolSizes = field(default_factory=ProtocolSizes)
    train: TrainConfig = field(default_factory=TrainConfig)
    noise: bool = True
    adaptation: bool = True
    adaptation_sequences: int = 1000
    fine_tune_epochs: int = 50  # paper: 50
    oracle_epochs: int = 200  # paper: 200
    # Evaluate this checkpoint as the `curve` run (unless curve is retrained) and merge the
    # baselines/ablations into its JSON.
    checkpoint: Path | None = None
    # Write every trained run's weights to <out>/models/<variant>-seed<N> (safetensors + JSON),
    # so later evaluations (``curve diagnose``) need not retrain.
    save_models: bool = True
    # Start each run from a saved model instead of a fresh initialisation (fine-tuning): a path
    # with ``{variant}`` and ``{seed}`` in it, e.g. parts/curve_paper-seed{seed}/models/...
    init_from: str | None = None

    def init_path(self, variant: str, seed: int) -> Path | None:
        if self.init_from is None:
            return None
        return Path(self.init_from.format(variant=variant, seed=seed))


def summarise_runs(runs: list[RunRecord]) -> VariantSummary:
    """Mean ± std over the seeds of one variant."""

    def over(split: str) -> dict[str, Stat]:
        first = getattr(runs[0], split)
        return {k: mean_std([getattr(r, split)[k] for r in runs]) for k in first}

    dota = [r.dota_zero_shot["auc_peak_probability"] for r in runs if r.dota_zero_shot]
    return VariantSummary(
        seeds=[r.seed for r in runs],
        test=over("test"),
        shifted=over("shifted"),
        separation={
            split: {
                k: mean_std([r.separation[split][k] for r in runs]) for k in ("mu_cor", "mu_wro")
            }
            for split in ("test", "shifted")
        },
        dota_auc=mean_std(dota),
        tau=[r.tau for r in runs],
        train_seconds=[r.train_seconds for r in runs],
        epochs_run=[r.epochs_run for r in runs],
        best_epoch=[r.best_epoch for r in runs],
        diagnostics=_mean_figures([flatten(r.diagnostics) for r in runs if r.diagnostics]),
        posthoc=_mean_figures(
            [flatten({"calibration": r.calibration, **r.posthoc}) for r in runs if r.posthoc]
        ),
        health={
            key: [(r.health or {}).get(key) for r in runs]
            for key in HEALTH_KEYS
            if any(r.health and key in r.health for r in runs)
        },
    )


HEALTH_KEYS = (
    "kl_passes_epoch",
    "low_auc_epochs",
    "jaccard",
    "type_entropy",
    "clutter_out_degree",
    "clutter_silenced",
    "relation_spread",
)


def flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, float]:
    """``{"a": {"b": 1.0}}`` -> ``{"a.b": 1.0}`` (numbers only)."""
    out: dict[str, float] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out |= flatten(value, f"{prefix}{key}.")
        elif isinstance(value, int | float) and not isinstance(value, bool):
            out[f"{prefix}{key}"] = float(value)
    return out


def _mean_figures(per_seed: list[dict[str, float]]) -> dict[str, Stat]:
    if not per_seed:
        return {}
    return {k: mean_std([f[k] for f in per_seed if k in f]) for k in per_seed[0]}


def finalise(report: EvaluationReport) -> EvaluationReport:
    """Recompute the per-variant summaries from the run records (also after merging files)."""
    by_variant: dict[str, list[RunRecord]] = {}
    for record in report.runs:
        by_variant.setdefault(record.variant, []).append(record)
    report.summary = {name: summarise_runs(rs) for name, rs in by_variant.items()}
    for key, column in (("noise", "sigma"), ("adaptation", "fraction")):
        tables = {
            name: _mean_rows([getattr(r, key) for r in rs if getattr(r, key)], column)
            for name, rs in by_variant.items()
            if any(getattr(r, key) for r in rs)
        }
        setattr(report, key, tables)
    return report


def checkpoint_run(path: Path, bench: Benchmark) -> Run:
    """The shipped checkpoint as the ``curve`` run of an evaluation on the same benchmark."""
    checkpoint = load_checkpoint(path)
    prov = checkpoint.meta.get("provenance", {})
    result = TrainResult(
        best_epoch=prov.get("best_epoch", 0),
        best_val_auc=checkpoint.meta.get("metrics", {}).get("val_auc", float("nan")),
        epochs_run=prov.get("epochs_run", 0),
        seconds=prov.get("training_wall_seconds", 0.0),
    )
    model = checkpoint.model
    return Run(
        "curve", prov.get("seed", 0), model, result, checkpoint.config.tau,
        predict(model, bench.test), predict(model, bench.shifted),
    )  # fmt: skip


def _write(out: Path, report: EvaluationReport) -> None:
    out.mkdir(parents=True, exist_ok=True)
    text = json.dumps(report.to_dict(), indent=2, default=float)
    (out / "evaluation.json").write_text(text + "\n")


def _mean_rows(per_seed: list[list[Row]], key: str) -> list[Row]:
    """Mean ± std over seeds of tables with one row per ``key`` value (sigma, fraction)."""
    rows = []
    for i, first in enumerate(per_seed[0]):
        rows.append(
            {
                key: first[key],
                **{m: mean_std([rows_[i][m] for rows_ in per_seed]) for m in ("acc", "auc", "mcc")},
            }
        )
    return rows


def evaluate(job: EvaluateJob) -> EvaluationReport:
    """Train every variant for every seed on one protocol; write JSON and Markdown tables.

    Noise robustness and adaptation are measured per run, right after its training, so the
    models need not be kept and ``curve report`` can average them over separately run seeds.
    """
    config = CurveConfig()
    bench = build_benchmark(job.protocol, config, job.sizes)
    results = EvaluationReport(
        protocol=job.protocol,
        benchmark=bench.describe(),
        train_config=job.train.to_dict(),
        sizes=asdict(job.sizes),
    )
    target = adaptation_target(job, config) if job.adaptation else None

    def record(run: Run, shipped: dict[str, Any] | None = None) -> None:
        """``shipped``: the checkpoint's JSON when the run is the shipped checkpoint."""
        summary = RunRecord.from_dict(run.summary())
        summary.health = (shipped or {}).get("health") or run_health(run, bench)
        summary.dota_zero_shot = dota_figure(run)
        if job.save_models and shipped is None:
            save_run_model(run, job, summary.health)
        if job.noise and run.variant in NOISE_METHODS:
            summary.noise = noise_robustness(run.model, bench.test)
        if target is not None and run.variant in ADAPTATION_METHODS:
            summary.adaptation = adaptation(
                run.model,
                *target,
                job.train,
                fine_tune_epochs=job.fine_tune_epochs,
                oracle_epochs=job.oracle_epochs,
                seed=run.seed,
                progress=lambda line: log.info(
                    "[%s seed %d adaptation] %s", run.variant, run.seed, line
                ),
            )
        results.runs.append(summary)
        _write(job.out, results)  # partial results survive an interrupted evaluation

    if job.checkpoint is not None and "curve" not in job.variants:
        record(checkpoint_run(job.checkpoint, bench), read_checkpoint_json(job.checkpoint))
    total = len(job.variants) * len(job.seeds)
    with runs_bar(total) as bar:
        for k, (variant, seed) in enumerate(itertools.product(job.variants, job.seeds), 1):
            log.info("run %d of %d: %s seed %d", k, total, variant, seed)
            with epoch_bar(f"{variant} seed {seed}", job.train.epochs) as on_epoch:
                init = job.init_path(variant, seed)
                record(
                    train_run(variant, seed, bench, job.train, config, on_epoch=on_epoch, init=init)
                )
            bar.update()
    publish(finalise(results), job.out, job.checkpoint)
    return results


def save_run_model(run: Run, job: EvaluateJob, health: dict[str, Any]) -> Path:
    """One run's weights and record, as a checkpoint ``<out>/models/<variant>-seed<N>``."""
    path = job.out / "models" / f"{run.variant}-seed{run.seed}"
    meta = {
        "provenance": {
            "protocol": job.protocol,
            "variant": run.variant,
            "seed": run.seed,
            "sizes": asdict(job.sizes),
            "train_config": job.train.to_dict(),
            "best_epoch": run.result.best_epoch,
            "epochs_run": run.result.epochs_run,
            "training_wall_seconds": round(run.result.seconds, 1),
            **({"initialised_from": str(p)} if (p := job.init_path(run.variant, run.seed)) else {}),
        },
        "health": health,
        "history": run.result.history,
        "calibration": run.calibration,
    }
    save_checkpoint(run.model, path, name=run.variant, version=LOCAL_VERSION, meta=meta)
    return path


def publish(results: EvaluationReport, out: Path, checkpoint: Path | None) -> None:
    _write(out, results)
    (out / "evaluation.md").write_text(markdown(results))
    if checkpoint is not None:
        merge_into_checkpoint(checkpoint, results)


def merge_reports(inputs: list[Path], out: Path, checkpoint: Path | None) -> EvaluationReport:
    """One report from several ``evaluation.json`` of the same protocol and benchmark."""
    parts = [EvaluationReport.from_dict(json.loads(p.read_text())) for p in inputs]
    protocols = {(p.protocol, json.dumps(p.benchmark, sort_keys=True)) for p in parts}
    if len(protocols) != 1:
        raise ValueError("reports to merge must share protocol and benchmark")
    merged = replace(
        parts[0], runs=[r for p in parts for r in p.runs], merged_from=[str(p) for p in inputs]
    )
    publish(finalise(merged), out, checkpoint)
    return merged


def adaptation_target(
    job: EvaluateJob, config: CurveConfig
) -> tuple[SequenceTensors, SequenceTensors, SequenceTensors]:
    """Train/val/test (7/1/2) of the ``real_like`` target domain of the adaptation table."""
    target = generate_sequences(
        get_preset(
            "real_like", seed=job.sizes.data_seed + 2, num_sequences=job.adaptation_sequences
        )
    )
    order = np.random.default_rng(job.sizes.data_seed).permutation(len(target)).tolist()
    a, b = round(0.7 * len(order)), round(0.8 * len(order))
    train, val, test = (
        to_tensors([target[i] for i in idx], config) for idx in (order[:a], order[a:b], order[b:])
    )
    return train, val, test


def merge_into_checkpoint(path: Path, results: EvaluationReport) -> None:
    """Write the baselines' and ablations' test/shifted means into the checkpoint's JSON.

    Entries already there for other variants are kept, so several evaluations can be merged.
    """
    summary = results.summary

    def block(name: str) -> dict[str, Any]:
        splits = {"test": summary[name].test, "shifted": summary[name].shifted}
        return {
            split: {k: v["mean"] for k, v in stats.items()}
            | {"std": {k: v["std"] for k, v in stats.items()}}
            for split, stats in splits.items()
        } | {"seeds": summary[name].seeds, "protocol": results.protocol}

    current = read_checkpoint_json(path)
    merged = {
        key: {**current.get(key, {}), **{n: block(n) for n in names if n in summary}}
        for key, names in (
            ("baselines", BASELINES),
            ("ablations", ABLATIONS),
            ("same_protocol", ("curve",)),
        )
    }
    update_checkpoint_meta(path, **merged)


def markdown(results: EvaluationReport) -> str:
    summary = results.summary
    names = [n for n in VARIANTS if n in summary] + sorted(set(summary) - set(VARIANTS))
    parts = [
        f"# Evaluation ({results.protocol} protocol)",
        "",
        "Mean ± std over seeds "
        + str(sorted({s for v in summary.values() for s in v.seeds}))
        + " (a single seed shows its value); Acc/AUC/MCC in percent. Generated by "
        "`curve evaluate`; numbers are measured, see `evaluation.json` for every run.",
        "",
        "## Main table (ID = source test, OOD = zero-shot shifted)",
        main_table(summary, [n for n in names if n not in ABLATIONS]),
        "",
        "## Ablations",
        ablation_table(summary, [n for n in ("curve", *ABLATIONS) if n in summary]),
        "",
        "## Uncertainty of correct vs wrong predictions",
        separation_table(summary, names),
        "",
        "## DoTA zero-shot (AUC of the peak collision probability, ego-involved vs other clips)",
        "| Method | AUC |",
        "|---|---|",
        *(
            f"| {n} | {cell(summary[n].dota_auc, 'auc')} |"
            for n in names
            if not math.isnan(summary[n].dota_auc["mean"])
        ),
    ]
    parts += [
        "",
        "## Budgets and training health (per seed)",
        health_table(summary, names),
    ]
    if any(summary[n].posthoc for n in names):
        parts += [
            "",
            "## Calibration (ECE: 15 equal-mass bins; Brier beside a constant at the base rate)",
            calibration_table(summary, names),
            "",
            "## What each output says about shift (AUROC, shifted vs source test windows)",
            shift_signal_table(summary, names),
        ]
    if any(summary[n].diagnostics for n in names):
        parts += [
            "",
            "## Cue counterfactuals (source test episodes; the cue's label dependence set by hand)",
            cue_table(summary, names),
            "",
            "## The shift decomposed (AUC)",
            shift_table(summary, names),
        ]
    if any(summary[n].health.get("relation_spread") for n in names):
        parts += [
            "",
            "## sigma_ij and alpha_ij on source validation vs shifted frames",
            spread_table(summary, names),
        ]
    if results.noise:
        parts += ["", "## Noise robustness (source test)", curve_rows(results.noise, "sigma")]
    if results.adaptation:
        parts += [
            "",
            "## Low-data adaptation to real_like",
            curve_rows(results.adaptation, "fraction"),
        ]
    return "\n".join(parts) + "\n"
