"""The behavioural suite on a checkpoint: one markdown row per test, then a summary line.

    python -m curve_lab.bench.behaviour weights/curve-v2 [--fast] [--json PATH] [--strict]

Scenes come from the suite's own scenario builder (``curve_lab/behaviour/scenes.py``), never
from the benchmark generator; the tests, their thresholds and which families count as hard are
in ``curve_lab/behaviour/suite.py``. ``--fast`` runs the subset the ship gate runs in CI (every
test, fewer scenes). The exit status is 0 whatever the results, unless ``--strict`` is given:
then it is 1 when any test fails.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from curve_core.checkpoint import load_checkpoint
from curve_lab.behaviour.scorer import ModelScorer
from curve_lab.behaviour.suite import FAST, FULL, Result, run_suite

BOUND_SIGNS = {">=": "≥", "<=": "≤"}


def table(rows: Sequence[Result]) -> list[str]:
    """Markdown lines: a header and one row per result."""
    lines = ["| test | family | metric | value | threshold | pass |", "|---|---|---|---|---|---|"]
    for r in rows:
        threshold = f"{BOUND_SIGNS[r.bound]} {r.threshold:g}"
        verdict = "pass" if r.passed else "**FAIL**"
        cells = (r.name, r.family, r.metric, f"{r.value:.3f}", threshold, verdict)
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return lines


def summary(rows: Sequence[Result], suite: str, seconds: float) -> str:
    """One line: how many rows passed, per family, and how long the suite took."""
    families = dict.fromkeys(r.family for r in rows)
    parts = []
    for family in families:
        mine = [r for r in rows if r.family == family]
        parts.append(f"{family} {sum(r.passed for r in mine)}/{len(mine)}")
    passed = sum(r.passed for r in rows)
    verdict = "all passed" if passed == len(rows) else f"{len(rows) - passed} FAILED"
    return (
        f"{passed}/{len(rows)} passed ({', '.join(parts)}): {verdict}; "
        f"{suite} suite in {seconds:.1f} s"
    )


def _json_value(value: float) -> float | None:
    """``value``, or ``None`` where JSON has no number for it (NaN)."""
    return value if math.isfinite(value) else None


def main(argv: list[str] | None = None) -> int:
    """Run the suite on a checkpoint and print it; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path, help="checkpoint stem or .json file")
    parser.add_argument("--fast", action="store_true", help="the CI subset (fewer scenes)")
    parser.add_argument("--json", type=Path, default=None, help="write the rows to this file")
    parser.add_argument("--strict", action="store_true", help="exit 1 when any test fails")
    parser.add_argument("--seed", type=int, default=0, help="the scenes' seed")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    checkpoint = load_checkpoint(args.checkpoint)
    suite = "fast" if args.fast else "full"
    start = time.perf_counter()
    rows = run_suite(
        ModelScorer(checkpoint.model),
        checkpoint.config.window,
        FAST if args.fast else FULL,
        args.seed,
    )
    seconds = time.perf_counter() - start
    print(
        f"{args.checkpoint} ({checkpoint.name} {checkpoint.version}, "
        f"sha256 {checkpoint.sha256[:12]}): {suite} suite, seed {args.seed}"
    )
    print("\n".join(table(rows)))
    print(summary(rows, suite, seconds))
    if args.json:
        document = {
            "checkpoint": str(args.checkpoint),
            "sha256": checkpoint.sha256,
            "suite": suite,
            "seed": args.seed,
            "seconds": round(seconds, 2),
            "rows": [{**r.to_dict(), "value": _json_value(r.value)} for r in rows],
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(document, indent=2, ensure_ascii=False) + "\n")
    failed = not all(r.passed for r in rows)
    return 1 if args.strict and failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
