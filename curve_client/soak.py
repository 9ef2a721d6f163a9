"""``make soak``: a live server under steady open-loop load for a long while; does it hold?

    python -m curve_client.soak --seconds 600

Starts ``curve serve`` on a free loopback port (``curve_client.benchmark.server``, stopped by its
PID at the end), measures its saturating rate with a short closed-loop ``curve loadtest`` run
(unless ``--rate`` is given), warms it up, then drives it with the same open-loop load generator
at ``--fraction`` (default half) of that rate for ``--seconds``, sampling the server's resident
memory (``VmRSS`` of ``/proc/<pid>/status``) every ``--sample`` seconds.

It prints the load figures (throughput, latency percentiles from the scheduled send, errors by
status) and the RSS at the start and end of the measured span, and exits 1 when any request
failed (warm-up included) or RSS grew by ``--max-rss-growth`` (default 5 %) or more.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from curve_client.benchmark import server
from curve_client.loadtest import LoadConfig, report_lines, run

MIB = 1024 * 1024
# Frames each warm-up session posts at least: two windows of the shipped checkpoint (T = 10), so
# the measured span starts with windows that have filled (and evicted) before.
WARMUP_FRAMES = 20


@dataclass(frozen=True)
class SoakConfig:
    """What ``make soak`` runs; the flags parse into it."""

    seconds: float = 600.0  # the measured span, after warm-up
    warmup_s: float = 30.0  # same load before the measured span (or WARMUP_FRAMES per session)
    rate: float | None = None  # frames/s; None: fraction x the measured saturating rate
    fraction: float = 0.5
    sessions: int = 32  # concurrent streams (each posts its frames in order)
    detections: int = 10
    processes: int = 2  # client processes
    sample_s: float = 1.0  # RSS sampling period
    max_rss_growth: float = 0.05  # fail at or above this relative growth after warm-up
    checkpoint: str | None = None  # CURVE_CHECKPOINT of the server (None: the shipped one)


def rss_bytes(pid: int) -> int:
    """Resident set size of process ``pid`` (``VmRSS``, Linux)."""
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024  # reported in kB
    raise RuntimeError(f"/proc/{pid}/status has no VmRSS")


@contextmanager
def sampling_rss(pid: int, every_s: float) -> Iterator[list[tuple[float, int]]]:
    """Yield a list that fills with ``(monotonic seconds, RSS bytes)`` until the block exits."""
    samples: list[tuple[float, int]] = []
    stop = threading.Event()

    def sample() -> None:
        while True:
            samples.append((time.monotonic(), rss_bytes(pid)))
            if stop.wait(every_s):
                return

    thread = threading.Thread(target=sample, name="rss-sampler", daemon=True)
    thread.start()
    try:
        yield samples
    finally:
        stop.set()
        thread.join()


def rss_growth(samples: list[tuple[float, int]], window_s: float) -> dict[str, float]:
    """RSS at the start and the end of a run, each the median of the samples within
    ``window_s`` of that end (one spike does not decide), and the relative growth between."""
    first, last = samples[0][0], samples[-1][0]
    start = statistics.median(v for t, v in samples if t <= first + window_s)
    end = statistics.median(v for t, v in samples if t >= last - window_s)
    return {
        "start_mib": round(start / MIB, 1),
        "end_mib": round(end / MIB, 1),
        "max_mib": round(max(v for _, v in samples) / MIB, 1),
        "growth": round((end - start) / start, 4),
        "samples": len(samples),
    }


def saturating_rate(load: LoadConfig) -> float:
    """Closed-loop throughput (frames/s) of the server at ``load.url``: its saturating rate."""
    run(replace(load, rate=None, frames=3, prefix="soak-cold"), quiet=True)  # first requests
    summary = run(replace(load, rate=None, frames=10, prefix="soak-saturate"), quiet=True)
    return float(summary["throughput_fps"])


def open_loop(
    load: LoadConfig, rate: float, seconds: float, prefix: str, quiet: bool, min_frames: int = 1
) -> dict:
    """``seconds`` of open-loop load at ``rate`` (longer if each session is to post at least
    ``min_frames``): each session posts its share of the frames."""
    frames = max(min_frames, round(rate * seconds / load.sessions))
    return run(replace(load, rate=rate, frames=frames, prefix=prefix), quiet=quiet)


def soak(url: str, pid: int, config: SoakConfig) -> dict[str, Any]:
    """Measure (or take) the rate, warm up, run the measured span; the summary of it all."""
    load = LoadConfig(url=url, sessions=config.sessions, detections=config.detections,
                      processes=config.processes)  # fmt: skip
    saturating = None if config.rate else saturating_rate(load)
    rate = config.rate if saturating is None else round(config.fraction * saturating, 1)
    if not rate or rate <= 0:
        raise RuntimeError(f"no rate to soak at (saturating rate measured: {saturating})")
    sys.stderr.write(f"soak at {rate} frames/s: {config.warmup_s:g} s warm-up, "
                     f"{config.seconds:g} s measured\n")  # fmt: skip
    warmup = open_loop(load, rate, config.warmup_s, "soak-warmup", quiet=True,
                       min_frames=WARMUP_FRAMES)  # fmt: skip
    with sampling_rss(pid, config.sample_s) as samples:
        measured = open_loop(load, rate, config.seconds, "soak", quiet=not sys.stderr.isatty())
    window = max(2 * config.sample_s, 0.1 * config.seconds)
    return {
        "config": asdict(config),
        "saturating_fps": saturating,
        "rate_fps": rate,
        "warmup_errors": warmup["errors"],
        "load": measured,
        "rss": rss_growth(samples, window),
    }


def failures(summary: dict[str, Any]) -> list[str]:
    """Why the soak failed (empty: it passed)."""
    out = []
    for phase, errors in (
        ("warm-up", summary["warmup_errors"]),
        ("run", summary["load"]["errors"]),
    ):
        if errors:
            out.append(f"{sum(errors.values())} failed requests in the {phase}: {errors}")
    limit = summary["config"]["max_rss_growth"]
    if summary["rss"]["growth"] >= limit:
        out.append(f"RSS grew {summary['rss']['growth']:.1%} after warm-up (limit {limit:.0%})")
    return out


def report(summary: dict[str, Any]) -> list[str]:
    """The human-readable soak summary: the load's lines, the rate, the memory, the verdict."""
    sat, rss = summary["saturating_fps"], summary["rss"]
    source = f"{summary['config']['fraction']:g} x saturating {sat} frames/s" if sat else "given"
    lines = [
        *report_lines(summary["load"]),
        f"rate {summary['rate_fps']} frames/s ({source}); warm-up errors "
        f"{summary['warmup_errors'] or 'none'}",
        f"server RSS {rss['start_mib']} MiB -> {rss['end_mib']} MiB after warm-up "
        f"({rss['growth']:+.2%}, max {rss['max_mib']} MiB, {rss['samples']} samples)",
    ]
    problems = failures(summary)
    lines += [f"FAIL: {p}" for p in problems] or ["PASS: no errors, RSS growth under the limit"]
    return lines


def parse(argv: list[str] | None) -> tuple[SoakConfig, Path | None]:
    defaults = SoakConfig()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=defaults.seconds, help="measured span")
    p.add_argument("--warmup", type=float, default=defaults.warmup_s, help="warm-up seconds")
    p.add_argument("--rate", type=float, default=None, help="frames/s (default: measured)")
    p.add_argument("--fraction", type=float, default=defaults.fraction,
                   help="of the saturating rate, when --rate is not given")  # fmt: skip
    p.add_argument("--sessions", type=int, default=defaults.sessions)
    p.add_argument("--detections", type=int, default=defaults.detections)
    p.add_argument("--processes", type=int, default=defaults.processes, help="client processes")
    p.add_argument("--sample", type=float, default=defaults.sample_s, help="RSS period, s")
    p.add_argument("--max-rss-growth", type=float, default=defaults.max_rss_growth)
    p.add_argument("--checkpoint", default=None, help="CURVE_CHECKPOINT (default: shipped)")
    p.add_argument("--json", type=Path, default=None, help="also write the summary here")
    a = p.parse_args(argv)
    config = SoakConfig(a.seconds, a.warmup, a.rate, a.fraction, a.sessions, a.detections,
                        a.processes, a.sample, a.max_rss_growth, a.checkpoint)  # fmt: skip
    return config, a.json


def main(argv: list[str] | None = None) -> int:
    config, json_out = parse(argv)
    env = {"CURVE_CHECKPOINT": config.checkpoint} if config.checkpoint else {}
    with server("service", **env) as (url, pid):
        summary = soak(url, pid, config)
    sys.stdout.write("\n".join(report(summary)) + "\n")
    if json_out is not None:
        json_out.write_text(json.dumps(summary, indent=1) + "\n")
    return 1 if failures(summary) else 0


if __name__ == "__main__":
    raise SystemExit(main())
