"""Where does the spurious cue reach the decision? Inference-only what-ifs on saved models.

For each checkpoint, the cue logit effect (mean logit on the cue-always set minus on cue-never,
same windows; ``curve_lab.diagnostics``) is measured three ways:

- ``as trained``;
- ``clutter out of readout``: light/sign nodes are left out of SAGPool's readout, the graph
  and the messages unchanged. What remains of the effect travels through edges;
- ``senders-only readout``: the readout takes only nodes that send >= 1 kept edge (the
  ``readout="senders"`` option, applied to a model not trained with it), with its AUCs.

    python -m curve_lab.bench.readout_probe weights/curve-v2 [more checkpoints]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import torch
from torch import Tensor

from curve_core.checkpoint import load_checkpoint
from curve_core.config import CurveConfig
from curve_core.features import CATEGORY_INDEX
from curve_core.model.curve import CurveModel
from curve_lab.diagnostics import DiagnosticSets, build_diagnostic_sets, diagnose
from curve_lab.experiments import ProtocolSizes

# Each protocol's sizes as `scripts/retrain-v2.sh` trains it (paper: the defaults).
PROTOCOL_SIZES = {
    "windows": ProtocolSizes(source=1500, shifted=600, windows_per_episode=4),
    "paper": ProtocolSizes(),
}
MaskRule = Callable[[Tensor, Tensor, Tensor], Tensor]  # (x, weight, node_mask) -> readout mask


def clutter_of(x: Tensor) -> Tensor:
    """Light/sign nodes ``(F, N)`` from the features' one-hot (after the 6 box dims)."""
    clutter = torch.zeros(x.shape[:-1], dtype=torch.bool)
    for name in ("light", "sign"):
        clutter |= x[..., 6 + CATEGORY_INDEX[name]] > 0.5
    return clutter


def without_clutter(x: Tensor, weight: Tensor, node_mask: Tensor) -> Tensor:
    return node_mask & ~clutter_of(x)


def senders_only(x: Tensor, weight: Tensor, node_mask: Tensor) -> Tensor:
    senders = node_mask & (weight.abs().sum(dim=(2, 3)) > 0)
    return torch.where(senders.any(dim=-1, keepdim=True), senders, node_mask)


@contextmanager
def readout_rule(model: CurveModel, rule: MaskRule) -> Iterator[None]:
    """Within the block, SAGPool chooses only among the nodes ``rule`` allows."""
    encode, mask = model._encode, model._readout_mask
    inputs: dict[str, Tensor] = {}

    def encode_keeping_input(x: Tensor, node_mask: Tensor):  # type: ignore[no-untyped-def]
        inputs["x"] = x
        return encode(x, node_mask)

    model._encode = encode_keeping_input  # type: ignore[method-assign]
    model._readout_mask = lambda weight, node_mask: rule(inputs["x"], weight, node_mask)  # type: ignore[method-assign]
    try:
        yield
    finally:
        model._encode, model._readout_mask = encode, mask  # type: ignore[method-assign]


def probe(model: CurveModel, sets: DiagnosticSets) -> list[tuple[str, dict]]:
    rows = [("as trained", diagnose(model, sets))]
    for name, rule in (
        ("clutter out of readout", without_clutter),
        ("senders-only readout", senders_only),
    ):
        with readout_rule(model, rule):
            rows.append((name, diagnose(model, sets)))
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+", help="checkpoint stems or .json files")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument(
        "--protocol",
        choices=sorted(PROTOCOL_SIZES),
        default="windows",
        help="whose test episodes the diagnostic sets are built from (the models' protocol)",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    sets = build_diagnostic_sets(args.protocol, CurveConfig(), PROTOCOL_SIZES[args.protocol])
    print("| checkpoint | readout | cue logit effect | AUC cue 0.5/0.5 | AUC shifted |")
    print("|---|---|---|---|---|")
    for path in args.checkpoints:
        model = load_checkpoint(path).model
        for name, d in probe(model, sets):
            auc_cue = d["cue"]["cue_independent"]["auc"] * 100
            auc_shift = d["shift"]["shifted"]["auc"] * 100
            effect = d["cue_logit_effect"]
            print(f"| {path} | {name} | {effect:+.3f} | {auc_cue:.2f} | {auc_shift:.2f} |")


if __name__ == "__main__":
    main()
