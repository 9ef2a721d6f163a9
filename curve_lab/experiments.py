"""The benchmark protocols, the variants of the paper's tables, and their training runs.

Two protocols share the generator's fixed domains (``docs/benchmark.md``):

- ``paper``: fixed 10-frame sequences, one per episode, split train/val/test = 7/1/2 (the
  paper's protocol), plus a zero-shot ``shifted`` test set;
- ``windows``: what the service sees — random offsets into longer episodes and partial windows
  of 1..T frames, labelled "contact within the window or the horizon after it"; split by
  episode so no episode feeds two splits. The shipped checkpoint is trained on this one.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from curve_core.checkpoint import load_checkpoint
from curve_core.config import CurveConfig
from curve_core.model.curve import CurveModel
from curve_lab.counterfactual import ClutterConfig, clutter_pool, resample_clutter
from curve_lab.dataset import SequenceTensors
from curve_lab.posthoc import fit_posthoc, posthoc_figures
from curve_lab.sim import LabelledSequence, generate_episodes, generate_sequences, get_preset
from curve_lab.sim import sample_windows as sim_sample_windows
from curve_lab.train import EpochHook, EvalOutputs, TrainConfig, TrainResult, fit, predict

log = logging.getLogger(__name__)

VARIANTS: dict[str, dict[str, object]] = {
    "curve": {},
    "dense_gcn": {"graph_builder": "dense"},
    "rule_based": {"graph_builder": "rule"},
    "rs2g_0.25": {"graph_builder": "rs2g", "rs2g_threshold": 0.25},
    "rs2g_0.6": {"graph_builder": "rs2g", "rs2g_threshold": 0.6},
    "no_intervention": {"use_intervention": False},
    "no_uncertainty": {"use_uncertainty": False},
    # A study variant (docs/model.md): pruned-away nodes leave the readout too.
    "curve_senders": {"readout": "senders"},
}
BASELINES = ("dense_gcn", "rule_based", "rs2g_0.25", "rs2g_0.6")
ABLATIONS = ("no_intervention", "no_uncertainty")
TAU_GRID = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0)  # 1.0: Top-K only (scores are < 1)
SPLIT = (0.7, 0.1, 0.2)


@dataclass
class ProtocolSizes:
    """How much data a protocol generates (defaults: the paper's 1043 source sequences)."""

    source: int = 1043  # source sequences (paper) or episodes (windows)
    shifted: int = 600
    windows_per_episode: int = 2
    data_seed: int = 0  # the benchmark's seed; fixed across model seeds


@dataclass
class Benchmark:
    """Train/val/test of the source domain and the zero-shot shifted test set."""

    protocol: str
    train: SequenceTensors
    val: SequenceTensors
    test: SequenceTensors
    shifted: SequenceTensors
    sizes: ProtocolSizes

    def describe(self) -> dict[str, object]:
        def part(d: SequenceTensors) -> dict[str, object]:
            return {"sequences": len(d), "positive_ratio": round(float(d.label.float().mean()), 4)}

        return {
            "protocol": self.protocol,
            "data_seed": self.sizes.data_seed,
            **{k: part(getattr(self, k)) for k in ("train", "val", "test", "shifted")},
        }


def split_indices(n: int, seed: int) -> tuple[list[int], list[int], list[int]]:
    """A seeded 7/1/2 split of ``range(n)``."""
    order = np.random.default_rng(seed).permutation(n).tolist()
    a, b = round(SPLIT[0] * n), round((SPLIT[0] + SPLIT[1]) * n)
    return order[:a], order[a:b], order[b:]


def to_tensors(seqs: Sequence[LabelledSequence], config: CurveConfig) -> SequenceTensors:
    return SequenceTensors.from_frames(
        [s.frames for s in seqs], [s.label for s in seqs], config.anchors, config.window
    )


def windows(
    preset: str, episodes: int, per_episode: int, seed: int, window: int, **overrides: object
) -> list:
    """Service-like windows (1..window frames at random offsets) of ``episodes`` new episodes.

    ``overrides`` change preset fields; observation-only ones (camera, weather, cue) leave the
    physics, the labels and the window offsets as they are.
    """
    cfg = get_preset(preset, seed=seed, window=window, **overrides)
    return sim_sample_windows(
        generate_episodes(cfg, num_episodes=episodes),
        window=window,
        horizon_steps=cfg.horizon_steps,
        rng=np.random.default_rng(seed),
        min_len=1,
        per_episode=per_episode,
    )


def window_split_counts(sizes: ProtocolSizes) -> tuple[int, int, int]:
    """Episodes of train, val and test under the windows protocol (split 7/1/2)."""
    n_tr, n_va = round(SPLIT[0] * sizes.source), round(SPLIT[1] * sizes.source)
    return n_tr, n_va, sizes.source - n_tr - n_va


def source_test(
    protocol: str, sizes: ProtocolSizes, window: int, **overrides: object
) -> list[LabelledSequence]:
    """The source test split of ``protocol``, regenerated with preset ``overrides``.

    Observation-only overrides give the same episodes, windows and labels as the benchmark's
    test split, seen through another camera, weather or cue (``curve_lab.diagnostics``).
    """
    seed = sizes.data_seed
    if protocol == "paper":
        cfg = get_preset("source", seed=seed, num_sequences=sizes.source, **overrides)
        src = generate_sequences(cfg)
        return [src[i] for i in split_indices(len(src), seed)[2]]
    if protocol == "windows":
        n_test = window_split_counts(sizes)[2]
        return windows("source", n_test, sizes.windows_per_episode, seed + 20, window, **overrides)
    raise ValueError(f"unknown protocol {protocol!r}; expected 'paper' or 'windows'")


def shifted_test(protocol: str, sizes: ProtocolSizes, window: int) -> list[LabelledSequence]:
    """The zero-shot shifted test set of ``protocol`` (as :func:`build_benchmark` draws it)."""
    if protocol == "paper":
        return generate_sequences(
            get_preset("shifted", seed=sizes.data_seed + 1, num_sequences=sizes.shifted)
        )
    return windows("shifted", sizes.shifted, 1, sizes.data_seed + 1, window)


def build_benchmark(protocol: str, config: CurveConfig, sizes: ProtocolSizes) -> Benchmark:
    """Generate the data of ``protocol`` (``"paper"`` or ``"windows"``) deterministically."""
    seed, t = sizes.data_seed, config.window
    if protocol == "paper":
        src = generate_sequences(get_preset("source", seed=seed, num_sequences=sizes.source))
        tr, va, te = split_indices(len(src), seed)
        parts = [[src[i] for i in idx] for idx in (tr, va, te)]
    elif protocol == "windows":
        # Splits are separate episode sets of one domain (seeds differ), so no episode is shared.
        parts = [
            windows("source", n, sizes.windows_per_episode, seed + 10 * k, t)
            for k, n in enumerate(window_split_counts(sizes))
        ]
    else:
        raise ValueError(f"unknown protocol {protocol!r}; expected 'paper' or 'windows'")
    shifted = shifted_test(protocol, sizes, t)
    train, val, test = (to_tensors(p, config) for p in parts)
    return Benchmark(protocol, train, val, test, to_tensors(shifted, config), sizes)


def variant_config(name: str, base: CurveConfig | None = None) -> CurveConfig:
    if name not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; expected one of {list(VARIANTS)}")
    return replace(base or CurveConfig(), **VARIANTS[name])  # type: ignore[arg-type]


def choose_tau(model: CurveModel, val: SequenceTensors, grid: Sequence[float] = TAU_GRID) -> float:
    """Pick tau on the validation split: best AUC, ties to the sparser (larger) tau.

    Only under ``tau_selection="validation"`` (curve-v1); a fixed tau is the one the scores
    were trained against (``docs/model.md``), and is returned unchanged.
    """
    c = model.config
    if c.graph_builder != "curve" or not c.use_uncertainty or c.tau_selection == "fixed":
        return c.tau
    best_tau, best_auc = model.config.tau, -math.inf
    for tau in grid:
        model.config.tau = tau
        auc = predict(model, val).metrics()["auc"]
        if round(auc, 4) >= round(best_auc, 4):
            best_tau, best_auc = tau, auc
    model.config.tau = best_tau
    return best_tau


@dataclass
class Run:
    """One trained model of a variant and seed, with its evaluations."""

    variant: str
    seed: int
    model: CurveModel
    result: TrainResult
    tau: float
    test: EvalOutputs
    shifted: EvalOutputs
    calibration: dict[str, object] | None = None  # :func:`curve_lab.posthoc.fit_posthoc`

    def summary(self) -> dict[str, object]:
        posthoc = {}
        if self.calibration is not None:
            posthoc = {
                "calibration": self.calibration,
                "posthoc": posthoc_figures(self.test, self.shifted),
            }
        return posthoc | {
            "variant": self.variant,
            "seed": self.seed,
            "tau": self.tau,
            "best_epoch": self.result.best_epoch,
            "epochs_run": self.result.epochs_run,
            "train_seconds": round(self.result.seconds, 1),
            "val_auc": self.result.best_val_auc,
            "test": self.test.metrics(),
            "shifted": self.shifted.metrics(),
            "separation": {"test": self.test.separation(), "shifted": self.shifted.separation()},
        }


def selection_split(bench: Benchmark, train_config: TrainConfig, seed: int) -> SequenceTensors:
    """The windows the best epoch is chosen on: validation, or with ``select_counterfactual``
    its counterfactual copy, whose clutter says nothing of the label (on the validation split
    as drawn, using the cue raises AUC, so choosing on it favours the epochs that use it most).
    """
    if not train_config.select_counterfactual:
        return bench.val
    generator = torch.Generator().manual_seed(seed)
    return resample_clutter(bench.val, clutter_pool(bench.train), ClutterConfig(), generator)


def load_initial_weights(model: CurveModel, path: Path) -> None:
    """Copy a saved model's weights into ``model``, all but the shift density's buffers.

    Raises:
        ValueError: the saved model's weights do not fit ``model``'s architecture.
    """
    state = {
        k: v
        for k, v in load_checkpoint(path).model.state_dict().items()
        if not k.startswith("density.")
    }
    try:
        missing, unexpected = model.load_state_dict(state, strict=False)
    except RuntimeError as exc:  # a shape mismatch
        raise ValueError(f"{path} does not fit this variant's architecture: {exc}") from exc
    stray = [k for k in [*missing, *unexpected] if not k.startswith("density.")]
    if stray:
        raise ValueError(f"{path} does not fit this variant's architecture: {stray}")


def train_run(
    variant: str,
    seed: int,
    bench: Benchmark,
    train_config: TrainConfig,
    base: CurveConfig | None = None,
    progress: Callable[[str], None] = log.info,
    on_epoch: EpochHook | None = None,
    init: Path | None = None,
) -> Run:
    """Train one variant with one seed, choose tau on validation, fit the post-hoc outputs
    (calibration on validation, shift density on train), evaluate test and shifted.

    ``on_epoch`` is handed to :func:`fit` (progress bars, diagnostics). ``init``: a saved
    model of the same architecture whose weights training starts from (fine-tuning); its
    calibration and shift density are not carried over, both are fitted again.
    """
    config = variant_config(variant, base)
    torch.manual_seed(seed)
    model = CurveModel(config)
    if init is not None:
        load_initial_weights(model, init)
        progress(f"[{variant} seed {seed}] starting from {init}")
    result = fit(
        model,
        bench.train,
        selection_split(bench, train_config, seed),
        replace(train_config, seed=seed),
        progress=lambda line: progress(f"[{variant} seed {seed}] {line}"),
        on_epoch=on_epoch,
    )
    tau = choose_tau(model, bench.val)
    calibration = fit_posthoc(model, bench.train, bench.val)
    test, shifted = predict(model, bench.test), predict(model, bench.shifted)
    return Run(variant, seed, model, result, tau, test, shifted, calibration)


def mean_std(values: Sequence[float]) -> dict[str, float]:
    arr = np.asarray([v for v in values if not math.isnan(v)], dtype=float)
    if arr.size == 0:
        return {"mean": float("nan"), "std": float("nan"), "n": 0}
    return {"mean": float(arr.mean()), "std": float(arr.std()), "n": int(arr.size)}
