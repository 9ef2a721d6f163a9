"""Benchmark-generator throughput: labelled 10-frame sequences per second, on one core.

    curve bench generator-speed                  # 1043 source sequences (the default set)
    curve bench generator-speed --preset shifted --num 1000

A measurement, not a test: the requirement (>= 1000 sequences in <= 30 s on one core) is
checked by reading its output, never by a timing assertion.
"""

from __future__ import annotations

import os

# One core: keep any BLAS/OpenMP pool to a single thread (numpy's element-wise work is serial).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from curve_lab.sim import PRESETS, generate_sequences, get_preset  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--preset", choices=[*PRESETS, "all"], default="source")
    parser.add_argument("--num", type=int, default=None, help="sequences (default: the preset's)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):  # pin to one core where the OS allows it
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    names = list(PRESETS) if args.preset == "all" else [args.preset]
    for name in names:
        overrides = {"seed": args.seed}
        if args.num is not None:
            overrides["num_sequences"] = args.num
        cfg = get_preset(name, **overrides)
        start = time.perf_counter()
        seqs = generate_sequences(cfg)
        elapsed = time.perf_counter() - start
        frames = [f for s in seqs for f in s.frames]
        print(
            f"{name:10s} {len(seqs):6d} sequences x {cfg.window} frames "
            f"({cfg.image_width}x{cfg.image_height}) in {elapsed:6.2f} s: "
            f"{len(seqs) / elapsed:7.1f} sequences/s; "
            f"positive {np.mean([s.label for s in seqs]):.3f}, "
            f"{np.mean([len(f.detections) for f in frames]):.1f} detections/frame"
        )


if __name__ == "__main__":
    main()
