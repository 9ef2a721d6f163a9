"""``curve posthoc``: fit the post-hoc outputs of saved run models, and ship one of them.

``curve train`` and ``curve evaluate`` fit the calibration and the shift density right after
training (:func:`curve_lab.experiments.train_run`). Models saved without them (``curve evaluate
--save-models`` of an earlier version, ``parts/*/models/*``) get them here, from the same
benchmark they were trained on, so a long training run never has to be repeated:

- :func:`posthoc_models` fits each model in place (its checkpoint is rewritten) and updates its
  run record in the part's ``evaluation.json`` (test and shifted at the calibrated probability,
  ``calibration``, ``posthoc``, and the DoTA figure where the run has none);
- :func:`last_layer_model` refits a model's output layer on cue-balanced copies of its training
  split (:mod:`curve_lab.dfr`), fits its post-hoc outputs again and saves it as a part of its
  own (variant ``<variant>_dfr``), report included;
- :func:`ship` writes the service's checkpoint from such a model, with the same JSON that
  ``curve train`` writes (reference, CI check, health, DoTA and the cue diagnostics).
"""

from __future__ import annotations

import json
import logging
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from curve_core.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from curve_core.config import CONFIG_VERSION, CurveConfig
from curve_core.model.curve import CurveModel
from curve_lab.dfr import DfrConfig, refit_last_layer
from curve_lab.experiments import Benchmark, ProtocolSizes, Run, build_benchmark
from curve_lab.pipeline import (
    CHECKPOINT_VERSION,
    TrainJob,
    dota_figure,
    finalise,
    publish,
    run_health,
    shipped_meta,
)
from curve_lab.posthoc import fit_posthoc
from curve_lab.results import EvaluationReport, RunRecord
from curve_lab.train import TrainConfig, TrainResult, predict

log = logging.getLogger(__name__)
STRUCTURAL = ("format_version", "name", "version", "weights_file", "sha256", "config", "tau")


def _sizes(provenance: dict[str, Any]) -> ProtocolSizes:
    known = {f.name for f in fields(ProtocolSizes)}
    return ProtocolSizes(**{k: v for k, v in provenance["sizes"].items() if k in known})


def _train_config(provenance: dict[str, Any]) -> TrainConfig:
    known = {f.name for f in fields(TrainConfig)}
    values = {k: v for k, v in provenance.get("train_config", {}).items() if k in known}
    values["freeze"] = tuple(values.get("freeze", ()))
    return TrainConfig(**values)


class Benchmarks:
    """Each protocol's benchmark generated once, however many models share it."""

    def __init__(self) -> None:
        self._cache: dict[str, Benchmark] = {}

    def get(self, checkpoint: Checkpoint) -> Benchmark:
        prov = checkpoint.meta["provenance"]
        key = json.dumps([prov["protocol"], prov["sizes"]], sort_keys=True)
        if key not in self._cache:
            self._cache[key] = build_benchmark(prov["protocol"], checkpoint.config, _sizes(prov))
        return self._cache[key]


def _run(checkpoint: Checkpoint, bench: Benchmark, calibration: dict[str, Any]) -> Run:
    prov = checkpoint.meta["provenance"]
    result = TrainResult(
        best_epoch=int(prov.get("best_epoch", 0)),
        best_val_auc=max((r["val_auc"] for r in checkpoint.meta.get("history", [])), default=0.0),
        epochs_run=int(prov.get("epochs_run", 0)),
        seconds=float(prov.get("training_wall_seconds", 0.0)),
        history=checkpoint.meta.get("history", []),
    )
    model = checkpoint.model
    test, shifted = predict(model, bench.test), predict(model, bench.shifted)
    variant, seed = checkpoint.name, int(prov.get("seed", 0))
    return Run(variant, seed, model, result, checkpoint.config.tau, test, shifted, calibration)


def with_current_density(checkpoint: Checkpoint) -> Checkpoint:
    """The checkpoint with today's shift features (``CurveConfig.shift_features``), unfitted,
    where it was saved with a density of an older config version (version 3: on ``g_t``);
    every trained weight is kept."""
    config = checkpoint.config
    if not config.shift_density or config.config_version >= CONFIG_VERSION:
        return checkpoint
    current = replace(
        config, config_version=CONFIG_VERSION, shift_features=CurveConfig().shift_features
    )
    model = CurveModel(current).eval()
    state = checkpoint.model.state_dict()
    model.load_state_dict(
        {k: v for k, v in state.items() if not k.startswith("density.")}, strict=False
    )
    return replace(checkpoint, model=model, config=current)


def posthoc_models(paths: list[Path], benchmarks: Benchmarks | None = None) -> None:
    """Fit every model's post-hoc outputs in place (a model saved before today's shift features
    gets them: :func:`with_current_density`) and update its part's report."""
    benchmarks = benchmarks or Benchmarks()
    for path in paths:
        checkpoint = with_current_density(load_checkpoint(path))
        bench = benchmarks.get(checkpoint)
        calibration = fit_posthoc(checkpoint.model, bench.train, bench.val)
        run = _run(checkpoint, bench, calibration)
        meta = {k: v for k, v in checkpoint.meta.items() if k not in STRUCTURAL}
        save_checkpoint(
            run.model, path, name=checkpoint.name, version=checkpoint.version,
            meta=meta | {"calibration": calibration},
        )  # fmt: skip
        _update_report(path.parent.parent, run)
        ece = run.summary()["posthoc"]["test"]["ece"]  # type: ignore[index]
        log.info("%s: a=%.3f b=%.3f, test ECE %.4f", path, calibration["scale"],
                 calibration["bias"], ece)  # fmt: skip


def _update_report(part: Path, run: Run) -> None:
    report_path = part / "evaluation.json"
    if not report_path.is_file():
        log.warning("%s: no evaluation.json beside the model; no report updated", part)
        return
    report = EvaluationReport.from_dict(json.loads(report_path.read_text()))
    record = next(r for r in report.runs if (r.variant, r.seed) == (run.variant, run.seed))
    summary = run.summary()
    for key in ("test", "shifted", "separation", "calibration", "posthoc"):
        setattr(record, key, summary[key])
    if record.dota_zero_shot is None:  # the clips were not found when the run was evaluated
        record.dota_zero_shot = dota_figure(run)
    publish(finalise(report), part, None)


def last_layer_model(
    path: Path,
    part: Path,
    config: DfrConfig | None = None,
    benchmarks: Benchmarks | None = None,
) -> Path:
    """The run model at ``path`` with its output layer refitted, as the part ``part``."""
    config = config or DfrConfig()
    checkpoint = load_checkpoint(path)
    bench = (benchmarks or Benchmarks()).get(checkpoint)
    fit = refit_last_layer(checkpoint.model, bench.train, config)
    calibration = fit_posthoc(checkpoint.model, bench.train, bench.val)
    run = _run(checkpoint, bench, calibration)
    run.variant = f"{checkpoint.name}_dfr"
    prov = checkpoint.meta["provenance"]
    meta = {k: v for k, v in checkpoint.meta.items() if k not in STRUCTURAL}
    meta["provenance"] = prov | {"variant": run.variant, "last_layer_from": str(path)}
    out = part / "models" / f"{run.variant}-seed{run.seed}"
    save_checkpoint(
        run.model, out, name=run.variant, version=checkpoint.version,
        meta=meta | {"calibration": calibration, "last_layer_refit": fit},
    )  # fmt: skip
    report = EvaluationReport(
        protocol=prov["protocol"],
        benchmark=bench.describe(),
        train_config=prov.get("train_config", {}),
        sizes=prov["sizes"],
    )
    record = RunRecord.from_dict(run.summary())
    record.health = run_health(run, bench)
    record.dota_zero_shot = dota_figure(run)
    report.runs.append(record)
    publish(finalise(report), part, None)
    log.info("%s: output layer refitted (%s), saved as %s", path, fit, out)
    return out.with_suffix(".json")


def ship(
    path: Path,
    out: Path,
    *,
    dota: bool = True,
    diagnostics: bool = True,
    benchmarks: Benchmarks | None = None,
) -> dict[str, Any]:
    """The shipped checkpoint ``out`` from a run model whose post-hoc outputs are fitted."""
    checkpoint = load_checkpoint(path)
    calibration = checkpoint.meta.get("calibration")
    if calibration is None or checkpoint.model.density is None:
        raise ValueError(f"{path} has no fitted post-hoc outputs: run `curve posthoc` on it")
    prov = checkpoint.meta["provenance"]
    bench = (benchmarks or Benchmarks()).get(checkpoint)
    run = _run(checkpoint, bench, calibration)
    train = replace(_train_config(prov), seed=run.seed)  # the run's seed, as fit() used it
    job = TrainJob(out, prov["protocol"], run.seed, _sizes(prov), train, dota, diagnostics)
    meta = shipped_meta(run, bench, job, run.result.seconds)
    meta["provenance"]["shipped_from"] = str(path)
    meta["provenance"]["variant"] = checkpoint.name
    save_checkpoint(run.model, out, name="curve", version=CHECKPOINT_VERSION, meta=meta)
    return meta
