"""The lab's ``curve`` subcommands: train, evaluate, report, diagnose, plot, sim and bench.

Flags that configure a dataclass take their defaults from it (``TrainConfig``,
``ProtocolSizes``, ``EvaluateJob``); nothing heavy is imported until a subcommand runs.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from curve_core.cli.command import Command, CommandError
from curve_core.cli.dataclass_flags import add_fields, from_args

if TYPE_CHECKING:
    from curve_lab.experiments import ProtocolSizes

log = logging.getLogger(__name__)

# Both `train` and `evaluate` default to the service's protocol, so that one command's runs
# compare with the other's without a flag.
DEFAULT_PROTOCOL = "windows"
# What the lab's commands import: metrics (scikit-learn) and progress bars (tqdm).
LAB = ("train",)

SIZE_FIELDS = ("source", "shifted", "windows_per_episode", "data_seed")
TRAIN_FIELDS = (
    "epochs",
    "patience",
    "lr",
    "weight_decay",
    "batch_size",
    "clutter_augment",
    "lambda_consistency",
    "relative_consistency",
    "consistency_warmup_epochs",
    "select_counterfactual",
    "clutter_max_objects",
)
JOB_FIELDS = (
    "noise",
    "adaptation",
    "adaptation_sequences",
    "fine_tune_epochs",
    "oracle_epochs",
    "save_models",
    "init_from",
)
HELPS = {
    "source": "source-domain sequences (paper protocol) or episodes (windows protocol)",
    "shifted": "zero-shot shifted test sequences (episodes)",
    "windows_per_episode": "windows sampled per source episode (windows protocol)",
    "data_seed": "the benchmark's seed, fixed across model seeds",
    "epochs": "maximum training epochs",
    "patience": "stop after this many epochs without a better validation AUC",
    "lr": "AdamW learning rate",
    "weight_decay": "AdamW (decoupled) weight decay",
    "batch_size": "sequences per optimisation step",
    "clutter_augment": "pair every batch with a copy whose lights/signs are resampled "
    "independently of the label (curve_lab/counterfactual.py)",
    "lambda_consistency": "weight of the paired logit-consistency term (with --clutter-augment)",
    "relative_consistency": "divide the consistency term by the variance of the batch's "
    "collision logits, so shrinking every logit cannot lower it",
    "consistency_warmup_epochs": "epochs over which the consistency weight ramps up from 0",
    "select_counterfactual": "choose the best epoch on validation with its lights/signs "
    "resampled independently of the label",
    "clutter_max_objects": "light/sign objects added to a counterfactual copy: 0..this many",
    "noise": "measure the App. D box-noise robustness table",
    "adaptation": "measure the low-data adaptation table (real_like)",
    "adaptation_sequences": "real_like sequences generated for adaptation",
    "fine_tune_epochs": "fine-tuning epochs per adaptation fraction (paper: 50)",
    "oracle_epochs": "epochs of the oracle trained on the full target (paper: 200)",
    "init_from": "start each run from this saved model (fine-tuning); {variant} and {seed} "
    "in the path are filled in",
    "save_models": "write each trained run's weights to OUT/models/VARIANT-seedN",
}
BENCHES = {
    "model-latency": "curve_lab.bench.model_latency",
    "generator-speed": "curve_lab.bench.generator_speed",
    "training-probe": "curve_lab.bench.training_probe",
    "readout-probe": "curve_lab.bench.readout_probe",
    "behaviour": "curve_lab.bench.behaviour",
}


def _add_training(parser: argparse.ArgumentParser) -> None:
    from curve_lab.experiments import ProtocolSizes
    from curve_lab.train import TrainConfig

    add_fields(parser.add_argument_group("data"), ProtocolSizes, SIZE_FIELDS, HELPS)
    optimisation = parser.add_argument_group("optimisation")
    add_fields(optimisation, TrainConfig, TRAIN_FIELDS, HELPS)
    optimisation.add_argument(
        "--max-minutes", type=float, default=None, help="wall-clock budget per training run"
    )
    optimisation.add_argument(
        "--threads", type=int, default=None, help="torch intra-op threads (default: torch's)"
    )


def _check_sizes(protocol: str, sizes: ProtocolSizes) -> None:
    """Refuse sizes that leave a split empty before any data is generated."""
    from curve_lab.experiments import split_indices, window_split_counts

    def split_counts(source: int) -> tuple[int, ...]:
        if protocol == "paper":
            return tuple(len(part) for part in split_indices(source, 0))
        return window_split_counts(replace(sizes, source=source))

    counts = split_counts(sizes.source)
    if min(counts) < 1:
        least = next(n for n in range(1, 1000) if min(split_counts(n)) >= 1)
        empty = [name for name, n in zip(("train", "val", "test"), counts, strict=True) if n < 1]
        raise CommandError(
            f"--source {sizes.source} leaves the {' and '.join(empty)} split empty (the "
            f"source is split 7/1/2): use --source {least} or more"
        )
    for flag_name, value in (
        ("--shifted", sizes.shifted),
        ("--windows-per-episode", sizes.windows_per_episode),
    ):
        if value < 1:
            raise CommandError(f"{flag_name} must be 1 or more, got {value}")


def _sizes_and_train(args: argparse.Namespace) -> tuple[object, object]:
    import torch

    from curve_lab.experiments import ProtocolSizes
    from curve_lab.train import TrainConfig

    sizes = from_args(ProtocolSizes, args, SIZE_FIELDS)
    _check_sizes(args.protocol, sizes)
    for flag_name in ("epochs", "batch_size"):
        if getattr(args, flag_name) < 1:
            raise CommandError(f"--{flag_name.replace('_', '-')} must be 1 or more")
    if args.threads:
        torch.set_num_threads(args.threads)
    max_seconds = args.max_minutes * 60 if args.max_minutes else None
    return sizes, from_args(TrainConfig, args, TRAIN_FIELDS, max_seconds=max_seconds)


def _add_protocol(parser: argparse.ArgumentParser, default: str) -> None:
    parser.add_argument(
        "--protocol",
        choices=("windows", "paper"),
        default=default,
        help="windows: service-like windows; paper: fixed 10-frame sequences",
    )


# ---------------------------------------------------------------------------- train
def _train_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, required=True, help="checkpoint path (no suffix)")
    _add_protocol(parser, DEFAULT_PROTOCOL)
    parser.add_argument("--seed", type=int, default=0, help="model seed")
    parser.add_argument(
        "--dota",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="measure the DoTA zero-shot figure (needs ../shared/data/dota)",
    )
    parser.add_argument(
        "--diagnostics",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="measure the cue counterfactuals and the shift decomposition (cue_effect)",
    )
    _add_training(parser)


def _train(args: argparse.Namespace) -> int:
    from curve_lab.pipeline import TrainJob, train_shipped

    sizes, train = _sizes_and_train(args)
    job = TrainJob(args.out, args.protocol, args.seed, sizes, train, args.dota, args.diagnostics)
    meta = train_shipped(job)
    log.info("metrics: %s", meta["metrics"])
    return 0


train = Command("train", "train CURVE and write a checkpoint", _train_arguments, _train, LAB)


# ---------------------------------------------------------------------------- evaluate
def _evaluate_arguments(parser: argparse.ArgumentParser) -> None:
    from curve_lab.experiments import VARIANTS
    from curve_lab.pipeline import EvaluateJob

    parser.add_argument("--out", type=Path, required=True, help="folder for evaluation.{json,md}")
    _add_protocol(parser, DEFAULT_PROTOCOL)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="model seeds")
    parser.add_argument(
        "--variants",
        nargs="*",
        choices=list(VARIANTS),
        default=list(VARIANTS),
        metavar="VARIANT",
        help=f"variants to train: {', '.join(VARIANTS)}",
    )
    parser.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="evaluate it as the curve run (unless curve is in --variants) "
        "and merge the results into its JSON",
    )
    add_fields(parser.add_argument_group("tables"), EvaluateJob, JOB_FIELDS, HELPS)
    _add_training(parser)


def _evaluate(args: argparse.Namespace) -> int:
    from curve_lab.pipeline import EvaluateJob, evaluate

    sizes, train = _sizes_and_train(args)
    job = from_args(
        EvaluateJob,
        args,
        JOB_FIELDS,
        out=args.out,
        protocol=args.protocol,
        seeds=tuple(args.seeds),
        variants=tuple(args.variants),
        sizes=sizes,
        train=train,
        checkpoint=args.checkpoint,
    )
    evaluate(job)
    return 0


evaluate = Command(
    "evaluate",
    "train and evaluate variants over seeds: the tables",
    _evaluate_arguments,
    _evaluate,
    LAB,
)


# ---------------------------------------------------------------------------- report
def _report_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "inputs", nargs="+", type=Path, help="evaluation.json files of one protocol"
    )
    parser.add_argument("--out", type=Path, required=True, help="folder for the merged report")
    parser.add_argument(
        "--checkpoint", type=Path, default=None, help="merge the tables into its JSON"
    )


def _report(args: argparse.Namespace) -> int:
    from curve_lab.pipeline import merge_reports

    merge_reports(args.inputs, args.out, args.checkpoint)
    return 0


report = Command(
    "report", "merge evaluation.json files into one report", _report_arguments, _report, LAB
)


# ---------------------------------------------------------------------------- diagnose
def _diagnose_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("report", type=Path, help="an evaluation.json (rewritten in place)")
    parser.add_argument(
        "--models",
        type=Path,
        nargs="*",
        default=[],
        help="checkpoints saved by curve evaluate (OUT/models/VARIANT-seedN.json)",
    )
    parser.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="the shipped checkpoint (the report's curve seed-0 run): measured too, and its "
        "JSON gets cue_effect, shift_decomposition and the merged tables",
    )


def _diagnose(args: argparse.Namespace) -> int:
    from curve_lab.diagnose import diagnose_report

    diagnose_report(args.report, args.models, args.checkpoint)
    return 0


diagnose = Command(
    "diagnose",
    "cue counterfactuals and the shift decomposition on saved models, into a report",
    _diagnose_arguments,
    _diagnose,
    LAB,
)


# ---------------------------------------------------------------------------- plot
def _plot_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("report", type=Path, help="an evaluation.json (from evaluate or report)")
    parser.add_argument("--out", type=Path, required=True, help="folder for the PNG files")
    parser.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="plot its uncertainty densities on the report's benchmark",
    )


def _plot(args: argparse.Namespace) -> int:
    from curve_lab.plots import plot_command

    written = plot_command(args.report, args.out, args.checkpoint)
    if not written:
        raise CommandError(
            f"nothing to plot: {args.report} has no noise or adaptation table (evaluate with "
            "--noise or --adaptation), and without --checkpoint there are no uncertainties; "
            "pass --checkpoint CHECKPOINT for uncertainty.png"
        )
    for path in written:
        log.info("wrote %s", path)
    return 0


plot = Command(
    "plot", "PNG plots of an evaluation", _plot_arguments, _plot,
    (*LAB, "plot"),
)  # fmt: skip


# ---------------------------------------------------------------------------- sim
def _sim_arguments(parser: argparse.ArgumentParser) -> None:
    from curve_lab.sim.cli import add_arguments

    add_arguments(parser)


def _sim(args: argparse.Namespace) -> int:
    from curve_lab.sim.cli import run

    return run(args)


sim = Command("sim", "generate a benchmark domain's sequences (JSON lines)", _sim_arguments, _sim)


# ---------------------------------------------------------------------------- bench
def _bench_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("benchmark", choices=sorted(BENCHES), help="which benchmark to run")
    parser.add_argument(
        "rest",
        nargs=argparse.REMAINDER,
        default=[],
        help="its own flags (curve bench NAME --help lists them)",
    )


def _bench(args: argparse.Namespace) -> int:
    import importlib
    import sys

    module = importlib.import_module(BENCHES[args.benchmark])
    # As `python -m <module> <flags>`, but named as typed: argparse takes its `usage: ...`
    # program name from argv[0] (runpy would set it to the module's file name).
    sys.argv = [f"curve bench {args.benchmark}", *args.rest]
    return int(module.main() or 0)


bench = Command(
    "bench", "benchmarks and diagnostics that print figures", _bench_arguments, _bench, LAB
)
