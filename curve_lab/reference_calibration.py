"""How the drift rule behaves on replayed traffic: false alarms in distribution, time to detect.

Traffic is what ``curve replay --preset P --seed S`` posts: the generator's sequences of ``T``
frames, one session each, posted frame by frame one session after another (the most
correlated order: interleaved sessions spread a session's frames over more windows). The
detector is :class:`curve_core.drift.DriftWindow` evaluated every ``refresh_every``
predictions, as ``service/drift.py`` does::

    python -m curve_lab.reference_calibration --checkpoint weights/curve-v1

prints, for each in-distribution seed, the first alarm (none expected) and the worst ratio of
a statistic to its limit, and for each shifted seed the predictions until the first alarm.
The rule's knobs are flags; ``docs/drift.md`` records the runs that chose the defaults, and
the uncorrected rule they replaced (``--bins 20 --frames-per-sample 1 --alpha 0.99
--min-samples 100``).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from curve_core.checkpoint import load_checkpoint
from curve_core.drift import (
    DriftPolicy,
    DriftRule,
    DriftTest,
    DriftWindow,
    MeanRule,
    MeanTest,
    MeanWindow,
    watched_signal,
)
from curve_core.model.curve import CurveModel
from curve_lab.reference import (
    REFERENCE_EPISODES,
    StreamOutputs,
    provenance_defaults,
    replay_streams,
    validation_reference,
)
from curve_lab.sim import generate_sequences, get_preset

SHIFTED_SEED_OFFSET = 1000  # shifted traffic seeds, apart from the in-distribution ones


@dataclass
class Calibration:
    """What to replay and the detector's window (defaults: ``service/settings.py``'s)."""

    seeds: int = 20  # in-distribution (source) seeds 0..seeds-1
    sessions: int = 100  # sessions per source seed (x T predictions)
    shifted_seeds: int = 5
    shifted_sessions: int = 100  # 1,000 predictions at T = 10
    window: int = 500
    min_samples: int = 200
    refresh_every: int = 25


def traffic(model: CurveModel, preset: str, seed: int, sessions: int) -> StreamOutputs:
    """What the service answers to ``sessions`` replayed sequences of ``preset``.

    Shapes: ``(sessions * T,)`` per field, in posting order.
    """
    cfg = get_preset(preset, seed=seed, num_sequences=sessions, window=model.config.window)
    return replay_streams(model, [s.frames for s in generate_sequences(cfg)])


@dataclass(frozen=True)
class Rules:
    """The service's two tests: PSI/KS of the watched signal (the shift score, else the
    uncertainty: :func:`curve_core.drift.watched_signal`) and the probability's mean (``mean``
    ``None``: the first alone)."""

    uncertainty: DriftRule
    mean: MeanRule | None = None

    @classmethod
    def split(
        cls,
        reference: dict[str, Any],
        frames_per_sample: float | None = None,
        alpha: float = DriftRule.alpha,
        mean_threshold: float | None = MeanRule.threshold,
        **rule: Any,
    ) -> Rules:
        """The service's rules (:class:`curve_core.drift.DriftPolicy`; ``mean_threshold``
        ``None``: no probability test, all of ``alpha`` to the first)."""
        policy = DriftPolicy.for_reference(
            reference,
            frames_per_sample=frames_per_sample,
            alpha=alpha,
            mean_threshold=mean_threshold,
            **rule,
        )
        return cls(policy.distribution, policy.mean)


Verdict = tuple[DriftTest, MeanTest | None]


def detected(verdict: Verdict) -> bool:
    test, mean = verdict
    return test.detected or (mean is not None and mean.detected)


def evaluations(
    outputs: StreamOutputs, reference: dict[str, Any], rules: Rules, calibration: Calibration
) -> list[tuple[int, Verdict]]:
    """Every verdict a monitor fed ``outputs`` in order gives, one per ``refresh_every``, with
    the predictions seen when it was given."""
    size = {"window": calibration.window, "min_samples": calibration.min_samples}
    signal = watched_signal(reference)
    window = DriftWindow(reference[signal], rules.uncertainty, **size)
    values = getattr(outputs, signal)
    means = (
        None
        if rules.mean is None
        else MeanWindow(reference["collision_probability"], rules.mean, **size)
    )
    tests = []
    for i, (u, p) in enumerate(zip(values, outputs.probability, strict=True), 1):
        window.append(u)
        if means is not None:
            means.append(p)
        if i % calibration.refresh_every == 0 and (test := window.test()) is not None:
            tests.append((i, (test, None if means is None else means.test())))
    return tests


def first_alarm(tests: Sequence[tuple[int, Verdict]]) -> int | None:
    """Predictions seen at the first flagged evaluation (``None``: never flagged)."""
    return next((n for n, v in tests if detected(v)), None)


def _ratio(verdict: Verdict) -> float:
    test, mean = verdict
    ratio = max(test.psi / test.psi_limit, test.ks / test.ks_limit)
    return ratio if mean is None else max(ratio, abs(mean.shift) / mean.limit)


def _run(
    outputs: StreamOutputs, reference: dict[str, Any], rules: Rules, calibration: Calibration
) -> dict[str, Any]:
    verdicts = evaluations(outputs, reference, rules, calibration)
    tests = [t for _, (t, _) in verdicts]
    shifts = [abs(m.shift) for _, (_, m) in verdicts if m is not None]
    return {
        "predictions": len(outputs),
        "first_alarm": first_alarm(verdicts),
        "worst_ratio": round(max(_ratio(v) for _, v in verdicts), 3),
        "max_psi": round(max(t.psi for t in tests), 3),
        "max_ks": round(max(t.ks for t in tests), 3),
        "max_mean_shift": round(max(shifts), 3) if shifts else None,
    }


def calibrate(
    model: CurveModel, reference: dict[str, Any], rules: Rules, calibration: Calibration
) -> dict[str, Any]:
    """In-distribution and shifted runs of :func:`evaluations` (see the module docstring)."""
    source = [
        _run(traffic(model, "source", s, calibration.sessions), reference, rules, calibration)
        for s in range(calibration.seeds)
    ]
    shifted = [
        _run(
            traffic(model, "shifted", SHIFTED_SEED_OFFSET + s, calibration.shifted_sessions),
            reference,
            rules,
            calibration,
        )
        for s in range(calibration.shifted_seeds)
    ]
    return {
        "rule": asdict(rules),
        "calibration": asdict(calibration),
        "false_alarms": sum(r["first_alarm"] is not None for r in source),
        "worst_ratio": max(r["worst_ratio"] for r in source),
        "detected_at": [r["first_alarm"] for r in shifted],
        "source": source,
        "shifted": shifted,
    }


def checkpoint_reference(path: Path, episodes: int) -> tuple[CurveModel, dict[str, Any]]:
    """The model and its replayed ``reference`` block (computed here if the checkpoint's
    ``reference`` is not a replay, as curve-v1's, from ``episodes`` validation episodes)."""
    loaded = load_checkpoint(path)
    reference = loaded.meta.get("reference") or {}
    if "replay" not in reference:
        data_seed = provenance_defaults(loaded.meta)[0]
        reference = validation_reference(loaded.model, data_seed, episodes)
    return loaded.model, reference


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m curve_lab.reference_calibration",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--checkpoint", type=Path, default=Path("weights/curve-v1"), help="stem")
    parser.add_argument("--episodes", type=int, default=REFERENCE_EPISODES, help="reference size")
    parser.add_argument("--seeds", type=int, default=Calibration.seeds, help="source seeds")
    parser.add_argument("--bins", type=int, default=DriftRule.num_bins, help="PSI bins")
    parser.add_argument(
        "--frames-per-sample",
        type=float,
        default=None,
        help="predictions per independent value (None: the reference's measured one)",
    )
    parser.add_argument(
        "--alpha", type=float, default=DriftRule.alpha, help="false-alarm level, both tests"
    )
    parser.add_argument(
        "--mean-threshold",
        type=float,
        default=MeanRule.threshold,
        help="smallest probability mean shift flagged (negative: no probability test)",
    )
    parser.add_argument("--shifted-seeds", type=int, default=5, help="shifted seeds")
    parser.add_argument(
        "--min-samples", type=int, default=Calibration.min_samples, help="predictions first"
    )
    parser.add_argument("--json", action="store_true", help="print the whole result as JSON")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    model, reference = checkpoint_reference(args.checkpoint, args.episodes)
    rules = Rules.split(
        reference,
        args.frames_per_sample,
        alpha=args.alpha,
        mean_threshold=None if args.mean_threshold < 0 else args.mean_threshold,
        num_bins=args.bins,
    )
    calibration = Calibration(
        seeds=args.seeds, min_samples=args.min_samples, shifted_seeds=args.shifted_seeds
    )
    result = calibrate(model, reference, rules, calibration)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"# rule {result['rule']}")
    for seed, r in enumerate(result["source"]):
        print(f"source  seed {seed:2d}: {r}")
    for seed, r in enumerate(result["shifted"]):
        print(f"shifted seed {SHIFTED_SEED_OFFSET + seed}: {r}")
    print(
        f"# false alarms {result['false_alarms']}/{len(result['source'])} "
        f"(worst statistic/limit {result['worst_ratio']}); shifted first flagged at "
        f"{result['detected_at']} predictions"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
