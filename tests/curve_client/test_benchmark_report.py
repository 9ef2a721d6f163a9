"""``make bench``'s section: the rows and ratios come from the run's figures, the baseline's
row and comparison only when the run has one (no server is started here)."""

from __future__ import annotations

from typing import Any

from curve_client.benchmark import END, START, markdown


def _closed(fps: float, cpu: float) -> dict[str, Any]:
    return {
        "throughput_fps": fps,
        "server": {"cpu_ms_per_frame": cpu},
        "latency_ms": {"p50": 10.0, "p99": 20.0, "max": 30.0},
        "errors": {},
    }


def _results(**extra: Any) -> dict[str, Any]:
    work = {"incremental_ms": 0.5, "full_window_ms": 2.0, "ratio": 4.0}
    return {
        "machine": "test machine",
        "date": "2026-12-24",
        "load": {"sessions": 8, "frames": 4, "detections": 10, "processes": 2},
        "closed": {
            "echo": _closed(200.0, 1.0),
            "batched": _closed(150.0, 2.5),
            "unbatched": _closed(100.0, 4.0),
            "naive": _closed(50.0, 10.0),
        },
        "open": {
            "config": {"rate": 75.0},
            "latency_ms": {"p50": 5.0, "p99": 12.0, "max": 40.0},
            "errors": {},
            "server": {"p99_ms_le": 25.0},
        },
        "model": {"served": {"backend": "torchscript", **work}, "eager": work},
        "memory": {
            "sessions": 100,
            "frames_per_session": 10,
            "detections_per_frame": 10,
            "rss_growth_mb": 2.5,
            "rss_per_session_kb": 25.6,
            "counted_mb": 2.0,
        },
        **extra,
    }


def test_the_section_states_the_ratios_of_its_own_rows() -> None:
    text = markdown(_results(), "make bench")
    assert text.startswith(START) and text.endswith(END)
    assert "CPU per frame 2.50x the echo's (target <= 2x), throughput 0.75x" in text
    assert (
        "served path (torchscript): incremental 0.5 ms, full-window recompute 2.0 ms, 4.0x" in text
    )
    assert "(before)" not in text


def test_a_baseline_adds_its_row_and_the_same_run_comparison() -> None:
    before = {"commit": "26455a8" + "0" * 33, "batched": _closed(100.0, 5.0) | {"rounds": 3}}
    text = markdown(_results(baselines=[before]), "make bench BASELINE=26455a8")
    assert "| (b) at `26455a8` (before): its code and checkpoint | 100.0 | 5.0 |" in text
    assert "the same run (the median of 3 turns each): CPU per frame 0.50x" in text
