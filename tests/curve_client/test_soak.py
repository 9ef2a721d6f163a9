"""``make soak``'s driver: the memory arithmetic, the verdict, and a short soak of a real server."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest

from curve_client.soak import MIB, SoakConfig, failures, main, report, rss_bytes, rss_growth
from curve_client.soak import sampling_rss as sampling


def _summary(growth: float, warmup: dict[str, int], run: dict[str, int]) -> dict[str, Any]:
    return {
        "config": {"max_rss_growth": SoakConfig().max_rss_growth, "fraction": 0.5},
        "saturating_fps": 100.0,
        "rate_fps": 50.0,
        "warmup_errors": warmup,
        "load": {"errors": run},
        "rss": {"growth": growth},
    }


def test_rss_growth_compares_the_medians_of_the_first_and_last_windows() -> None:
    # 0-9 s at 100 MiB with one 500 MiB spike at the start, then 10-19 s at 104 MiB.
    samples = [(float(t), (100 if t < 10 else 104) * MIB) for t in range(20)]
    samples[1] = (1.0, 500 * MIB)
    rss = rss_growth(samples, window_s=4.0)
    assert (rss["start_mib"], rss["end_mib"], rss["max_mib"]) == (100.0, 104.0, 500.0)
    assert rss["growth"] == pytest.approx(0.04)
    assert rss["samples"] == 20


@pytest.mark.parametrize(
    ("growth", "warmup", "run", "reasons"),
    [
        (0.01, {}, {}, []),
        (0.0499, {}, {}, []),
        (0.05, {}, {}, ["RSS grew 5.0%"]),
        (0.0, {"503": 2}, {}, ["2 failed requests in the warm-up"]),
        (0.0, {}, {"ReadTimeout": 1, "500": 3}, ["4 failed requests in the run"]),
    ],
)
def test_any_error_or_five_percent_of_growth_fails_the_soak(
    growth: float, warmup: dict[str, int], run: dict[str, int], reasons: list[str]
) -> None:
    found = failures(_summary(growth, warmup, run))
    assert len(found) == len(reasons)
    assert all(f.startswith(r) for f, r in zip(found, reasons, strict=True))


def test_rss_of_this_process_is_sampled_until_the_block_ends() -> None:
    assert rss_bytes(os.getpid()) > 10 * MIB
    with sampling(os.getpid(), every_s=0.01) as samples:
        while len(samples) < 3:
            pass
    count = len(samples)
    assert count >= 3 and all(v > 0 for _, v in samples)
    assert [t for t, _ in samples] == sorted(t for t, _ in samples)
    assert len(samples) == count  # the sampler stopped with the block


@pytest.mark.slow
def test_a_short_soak_of_a_real_server_passes(checkpoint_path: Path, tmp_path: Path) -> None:
    out = tmp_path / "soak.json"
    argv = ["--seconds", "20", "--warmup", "5", "--sample", "0.5", "--sessions", "16"]
    assert main([*argv, "--checkpoint", str(checkpoint_path), "--json", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["saturating_fps"] > 0
    assert summary["rate_fps"] == pytest.approx(summary["saturating_fps"] / 2, abs=0.1)
    load = summary["load"]
    assert load["errors"] == {} and load["ok"] == load["frames"] > 0
    assert load["seconds"] >= 18  # open loop: the frames are spread over the span
    assert summary["rss"]["samples"] >= 30 and summary["rss"]["growth"] < 0.05
    assert report(summary)[-1].startswith("PASS")
