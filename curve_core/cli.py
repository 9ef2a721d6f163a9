"""The ``curve`` command line: the model-side subcommands.

``service.cli`` adds the web-side subcommands (``serve``, ``replay``) to the same parser, so this
package never imports the web stack. Each subcommand registers itself with :func:`add_command`.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable, Sequence

Handler = Callable[[argparse.Namespace], int]


def build_parser() -> tuple[argparse.ArgumentParser, argparse._SubParsersAction]:
    """The root parser and its subcommand registry, with the core subcommands added."""
    parser = argparse.ArgumentParser(prog="curve", description="CURVE collision-risk tools")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_train(commands)
    _add_evaluate(commands)
    _add_report(commands)
    _add_plot(commands)
    return parser, commands


def _add_sizes(sub: argparse.ArgumentParser, source: int, shifted: int) -> None:
    sub.add_argument("--source", type=int, default=source, help="source sequences/episodes")
    sub.add_argument("--shifted", type=int, default=shifted, help="shifted test sequences")
    sub.add_argument("--windows-per-episode", type=int, default=2)
    sub.add_argument("--data-seed", type=int, default=0, help="the benchmark's seed")
    sub.add_argument("--epochs", type=int, default=200)
    sub.add_argument("--patience", type=int, default=40)
    sub.add_argument("--lr", type=float, default=1e-3)
    sub.add_argument("--weight-decay", type=float, default=0.1)
    sub.add_argument("--batch-size", type=int, default=64)
    sub.add_argument("--max-minutes", type=float, default=None, help="wall-clock budget per run")
    sub.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")


def _sizes_and_train(args: argparse.Namespace) -> tuple[object, object]:
    import torch

    from curve_core.lab.experiments import ProtocolSizes
    from curve_core.lab.train import TrainConfig

    if args.threads:
        torch.set_num_threads(args.threads)
    sizes = ProtocolSizes(args.source, args.shifted, args.windows_per_episode, args.data_seed)
    train = TrainConfig(
        lr=args.lr,
        weight_decay=args.weight_decay,
        batch_size=args.batch_size,
        epochs=args.epochs,
        patience=args.patience,
        max_seconds=args.max_minutes * 60 if args.max_minutes else None,
    )
    return sizes, train


def _add_train(commands: argparse._SubParsersAction) -> None:
    sub = add_command(commands, "train", "train CURVE and write a checkpoint", _train)
    sub.add_argument("--out", default="weights/curve-v1", help="checkpoint path (no suffix)")
    sub.add_argument("--protocol", choices=("windows", "paper"), default="windows")
    sub.add_argument("--seed", type=int, default=0)
    sub.add_argument("--no-dota", action="store_true", help="skip the DoTA zero-shot figure")
    _add_sizes(sub, source=1500, shifted=600)


def _train(args: argparse.Namespace) -> int:
    from pathlib import Path

    from curve_core.lab.pipeline import TrainJob, train_shipped

    sizes, train = _sizes_and_train(args)
    job = TrainJob(Path(args.out), args.protocol, args.seed, sizes, train, not args.no_dota)
    meta = train_shipped(job)
    logging.getLogger(__name__).info("metrics: %s", meta["metrics"])
    return 0


def _add_evaluate(commands: argparse._SubParsersAction) -> None:
    from curve_core.lab.experiments import VARIANTS

    sub = add_command(commands, "evaluate", "train and evaluate every variant: the tables", _eval)
    sub.add_argument("--out", default="reports/paper", help="folder for evaluation.{json,md}")
    sub.add_argument("--protocol", choices=("windows", "paper"), default="paper")
    sub.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    sub.add_argument("--variants", nargs="*", choices=list(VARIANTS), default=list(VARIANTS))
    sub.add_argument("--no-noise", action="store_true")
    sub.add_argument("--no-adaptation", action="store_true")
    sub.add_argument("--adaptation-sequences", type=int, default=1000)
    sub.add_argument("--fine-tune-epochs", type=int, default=50, help="paper: 50")
    sub.add_argument("--oracle-epochs", type=int, default=200, help="paper: 200")
    sub.add_argument(
        "--checkpoint",
        default=None,
        help="evaluate it as the curve run (unless curve is in --variants); merge results into it",
    )
    _add_sizes(sub, source=1043, shifted=600)


def _eval(args: argparse.Namespace) -> int:
    from pathlib import Path

    from curve_core.lab.pipeline import EvaluateJob, evaluate

    sizes, train = _sizes_and_train(args)
    job = EvaluateJob(
        out=Path(args.out),
        protocol=args.protocol,
        seeds=tuple(args.seeds),
        variants=tuple(args.variants),
        sizes=sizes,
        train=train,
        noise=not args.no_noise,
        adaptation=not args.no_adaptation,
        adaptation_sequences=args.adaptation_sequences,
        fine_tune_epochs=args.fine_tune_epochs,
        oracle_epochs=args.oracle_epochs,
        checkpoint=Path(args.checkpoint) if args.checkpoint else None,
    )
    evaluate(job)
    return 0


def add_command(
    commands: argparse._SubParsersAction, name: str, help_text: str, handler: Handler
) -> argparse.ArgumentParser:
    """Register a subcommand; the caller adds its arguments to the returned parser."""
    sub = commands.add_parser(name, help=help_text, description=help_text)
    sub.set_defaults(handler=handler)
    return sub


def run(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    return int(args.handler(args) or 0)


def main(argv: Sequence[str] | None = None) -> int:
    parser, _ = build_parser()
    return run(parser, argv)


def _add_report(commands: argparse._SubParsersAction) -> None:
    sub = add_command(commands, "report", "merge evaluation.json files into one report", _report)
    sub.add_argument("inputs", nargs="+", help="evaluation.json files of one protocol")
    sub.add_argument("--out", required=True, help="folder for the merged evaluation.{json,md}")
    sub.add_argument("--checkpoint", default=None, help="merge the tables into its JSON")


def _report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from curve_core.lab.pipeline import merge_reports

    checkpoint = Path(args.checkpoint) if args.checkpoint else None
    merge_reports([Path(p) for p in args.inputs], Path(args.out), checkpoint)
    return 0


def _add_plot(commands: argparse._SubParsersAction) -> None:
    sub = add_command(commands, "plot", "PNG plots of an evaluation (needs the plot extra)", _plot)
    sub.add_argument("report", help="an evaluation.json (from evaluate or report)")
    sub.add_argument("--out", required=True, help="folder for the PNG files")
    sub.add_argument(
        "--checkpoint",
        default=None,
        help="plot its uncertainty densities on the report's benchmark (regenerated by seed)",
    )


def _plot(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from curve_core.checkpoint import load_checkpoint
    from curve_core.lab.experiments import ProtocolSizes, build_benchmark
    from curve_core.lab.plots import plot_report, prediction_uncertainties

    results = json.loads(Path(args.report).read_text())
    uncertainty, name = None, ""
    if args.checkpoint:
        checkpoint = load_checkpoint(Path(args.checkpoint))
        bench = build_benchmark(
            results["protocol"], checkpoint.config, ProtocolSizes(**results["sizes"])
        )
        uncertainty = {
            "in-distribution (source test)": prediction_uncertainties(checkpoint.model, bench.test),
            "zero-shot (shifted)": prediction_uncertainties(checkpoint.model, bench.shifted),
        }
        name = Path(args.checkpoint).name
    for path in plot_report(results, Path(args.out), uncertainty, name):
        logging.getLogger(__name__).info("wrote %s", path)
    return 0
