"""The pure parts of ``curve_client.scaling_bench``: the capacity model's arithmetic, the per-frame
Redis deltas and the BENCHMARKS.md section (no server is started here)."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import pytest

from curve_client.benchmark import replace_section
from curve_client.scaling_bench import (
    END,
    GIB,
    ROWS,
    START,
    Measured,
    Target,
    capacity,
    cluster_capacity,
    expected_round_trips,
    markdown,
    redis_per_frame,
)

# Round numbers, so every figure of the model can be checked by hand.
MEASURED = Measured(
    replica_fps=200.0,
    worker_cpu_ms=2.0,
    redis_cpu_ms=0.1,
    redis_main_thread_ms=0.07,
    round_trips=2.0,
    commands=20.0,
    net_in_bytes=2_000.0,
    net_out_bytes=20_000.0,
    aof_bytes=3_000.0,
    session_bytes=32 * 1024,
)


def test_capacity_from_measured_figures() -> None:
    c = capacity(MEASURED, Target())
    assert c["frames_s"] == 100_000
    # 2 cores x 0.7 x 1000 / 2 ms = 700 frames/s a replica: 143 replicas (142.86 rounded up).
    assert c["replica_cpu_fps"] == pytest.approx(700.0)
    assert c["replicas_cpu"] == 143
    assert c["vehicles_per_replica_cpu"] == pytest.approx(70.0)
    assert c["replicas_measured"] == 500  # 100,000 / 200
    # 10,000 x 32 KiB x 2 = 625 MiB.
    assert c["redis_memory_gib"] == pytest.approx(10_000 * 32 * 1024 * 2 / GIB)
    assert c["redis_round_trips_s"] == 200_000
    assert c["redis_commands_s"] == 2_000_000
    assert c["redis_cores"] == pytest.approx(10.0)  # 100,000 x 0.1 ms
    assert c["redis_thread"] == pytest.approx(7.0)
    assert c["redis_out_gbit_s"] == pytest.approx(16.0)  # 100,000 x 20 kB x 8 bits
    assert c["aof_mb_s"] == pytest.approx(300.0)
    assert c["single_redis_fps"] == pytest.approx(10_000.0)  # 0.7 / 0.07 ms
    assert (c["shards_cpu"], c["shards_memory"], c["shards"]) == (10, 1, 10)


@pytest.mark.parametrize(
    ("target", "shards"),
    [
        (Target(vehicles=100), (1, 1, 1)),  # 1,000 frames/s: 0.07 of a core, one instance
        (Target(vehicles=1_000, redis_instance_gib=0.01), (1, 7, 7)),  # 62.5 MiB / 10 MiB
    ],
)
def test_shards_are_the_larger_of_cpu_and_memory(
    target: Target, shards: tuple[int, int, int]
) -> None:
    c = capacity(MEASURED, target)
    assert (c["shards_cpu"], c["shards_memory"], c["shards"]) == shards


def _snapshot(cpu: float, calls: dict[str, int], **counters: int) -> dict[str, Any]:
    base = {"net_in": 0, "net_out": 0, "aof_bytes": 0, **counters}
    return {"cpu_s": cpu, "main_thread_cpu_s": cpu / 2, "calls": calls, **base}


def test_redis_per_frame_divides_the_deltas_and_drops_its_own_info_calls() -> None:
    before = _snapshot(1.0, {"evalsha": 10, "rpush": 5, "info": 3}, net_in=100)
    after = _snapshot(
        1.5, {"evalsha": 210, "rpush": 105, "zcard": 2, "info": 9}, net_in=20_100, aof_bytes=500
    )
    r = redis_per_frame(before, after, frames=100)
    assert r["cpu_ms"] == pytest.approx(5.0)  # 0.5 s over 100 frames
    assert r["main_thread_cpu_ms"] == pytest.approx(2.5)
    assert r["round_trips"] == 2.0  # EVALSHA only
    assert r["commands"] == pytest.approx(3.02)  # 200 + 100 + 2, INFO left out
    assert r["calls"] == {"evalsha": 2.0, "rpush": 1.0, "zcard": 0.02}
    assert (r["net_in_bytes"], r["net_out_bytes"], r["aof_bytes"]) == (200.0, 0.0, 5.0)


def test_expected_round_trips_of_a_closed_loop_run() -> None:
    assert expected_round_trips(20) == pytest.approx(2.1)  # get + append, reserve + delete / 20


def _results() -> dict[str, Any]:
    def row(fps: float, redis: bool) -> dict[str, Any]:
        r = {"cpu_ms": 0.1, "main_thread_cpu_ms": 0.07, "round_trips": 2.0, "commands": 20.0,
             "net_in_bytes": 2_000.0, "net_out_bytes": 20_000.0, "aof_bytes": 3_000.0,
             "calls": {"evalsha": 1.0, "hgetall": 1.0, "hset": 1.0}}  # fmt: skip
        return {
            "throughput_fps": fps,
            "errors": {},
            "latency_ms": {"p50": 10.0, "p99": 50.0},
            "server": {"cpu_ms_per_frame": 2.0},
            **({"redis": r} if redis else {}),
        }

    memory = {"sessions": 200, "stored": 200, "frames_per_session": 10, "detections_per_frame": 10,
              "statuses": {"200": 2000}, "used_memory_growth_mb": 6.25, "bytes_per_session": 32768,
              "session_key_bytes": 30_000, "record_bytes": 2_600, "embedding_bytes": 256,
              "ring_frames": 10, "index_bytes_per_session": 40}  # fmt: skip
    return {
        "machine": "x86_64, 2 cores",
        "date": "2026-12-17",
        "redis_version": "7.0.15",
        "load": {"sessions": 64, "frames": 20, "detections": 10, "processes": 2},
        "target": asdict(Target()),
        "rows": {name: row(200.0, name != "memory") for name in ROWS},
        "memory": memory,
    }


def test_markdown_holds_the_computed_model() -> None:
    text = markdown(_results(), "python -m curve_client.scaling_bench")
    assert text.startswith(START) and text.endswith(END)
    assert text.count("\n| (") == len(ROWS)  # one table row per run
    assert "**143** (286 cores)" in text  # replicas by CPU, from the figures above
    assert "**10.0 cores**" in text  # Redis CPU
    assert "**10** (CPU 10, memory 1)" in text  # shards
    assert "{<tenant>/<session>}" in text  # the per-session hash tag is stated
    assert "ring of 10 frames" in text and "32.0 KB a session" in text  # the memory run


def test_replace_section_keeps_the_rest_of_the_file() -> None:
    current = f"# Benchmarks\n\nbefore\n\n{START}\nold figures\n{END}\n\nafter\n"
    new = f"{START}\nnew figures\n{END}"
    expected = f"# Benchmarks\n\nbefore\n\n{new}\n\nafter\n"
    assert replace_section(current, new, START, END) == expected


def test_replace_section_appends_the_markers_when_absent() -> None:
    current = "# Benchmarks\n\n<!-- bench:start -->\nx\n<!-- bench:end -->\n"
    new = f"{START}\nfigures\n{END}"
    assert replace_section(current, new, START, END) == current + "\n" + new + "\n"
    assert replace_section(None, new, START, END) == f"# Benchmarks\n\n{new}\n"


def test_cluster_shards_scale_the_masters_thread_time_by_the_busiest_share() -> None:
    cluster = {"redis": {"main_thread_cpu_ms": 0.014, "replica_cpu_ms": 0.01,
                         "sessions_per_master": [90, 100, 110]}}  # fmt: skip
    c = cluster_capacity({"cluster": cluster}, Target())
    assert c["imbalance"] == pytest.approx(1.1)
    assert c["master_threads"] == pytest.approx(100_000 * 0.014e-3 * 1.1)  # 1.54 threads
    assert c["shards"] == 3  # 1.54 / 0.7 = 2.2, rounded up


def test_the_before_after_table_checks_the_targets_in_steady_state() -> None:
    results = _results()
    before = {**results["rows"]["redis"]["redis"], "round_trips": 2.1, "commands": 19.0,
              "net_out_bytes": 12_000.0, "cpu_ms": 0.23}  # fmt: skip
    results["rows"]["redis"]["redis"] |= {"round_trips": 2.1, "commands": 7.5,
                                          "net_out_bytes": 2_100.0, "cpu_ms": 0.15}  # fmt: skip
    base_memory = {"sessions": 200, "statuses": {}, "used_memory_growth_mb": 4.0,
                   "bytes_per_session": 20_000}  # fmt: skip
    results["baseline"] = {"commit": "913439f" + "0" * 33, "row": {"redis": before},
                           "memory": base_memory}  # fmt: skip
    text = markdown(results, "python -m curve_client.scaling_bench --baseline 913439f")
    assert "| Redis round trips, steady state | 2.00 | 2.00 | <= 2 | yes |" in text
    assert "| Redis commands executed | 19 | 7.5 | <= 8 | yes |" in text
    assert "| Redis CPU, ms | 0.23 | 0.15 | <= 0.05 | no |" in text
    assert "| 19.5 KB | 32.0 KB | <= 12 KB | no |" in text
    assert "fell 35%, from 0.23 to 0.15 ms" in text
