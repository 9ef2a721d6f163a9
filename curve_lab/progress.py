"""Progress bars for long lab work: epochs of one training run, and the runs of an evaluation.

Bars go to stderr and switch themselves off when it is not a terminal (``disable=None``), so
logs and CI output keep only the log lines :func:`curve_lab.train.fit` writes anyway.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from tqdm import tqdm

from curve_core.model.curve import CurveModel
from curve_lab.train import EpochHook, EvalOutputs


@contextmanager
def epoch_bar(label: str, epochs: int) -> Iterator[EpochHook]:
    """An ``on_epoch`` hook that advances a bar of ``epochs`` steps (early stops end it short)."""
    with tqdm(total=epochs, desc=label, unit="epoch", disable=None, leave=False) as bar:

        def on_epoch(model: CurveModel, row: dict[str, float], val: EvalOutputs) -> None:
            bar.set_postfix(loss=f"{row['total']:.3f}", val_auc=f"{row['val_auc']:.3f}")
            bar.update()

        yield on_epoch


def runs_bar(total: int) -> tqdm:
    """The outer bar of an evaluation: "run k of N" with the time left."""
    return tqdm(total=total, desc="runs", unit="run", disable=None)
