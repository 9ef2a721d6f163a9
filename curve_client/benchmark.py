"""``make bench``: the service against its ceiling and its naive baseline, in one run.

    python -m curve_client.benchmark --out BENCHMARKS.md

Starts each server on a free loopback port in its own process, loads it with the same
``curve loadtest`` client and payloads, and charges it the CPU its process used over the run
(``/proc``, so the client's own CPU does not count):

(a) ``echo``: the same request parsing and response shape, no model (the framework ceiling);
(b) the service with its default cross-session batching;
(c) the service without batching (``CURVE_BATCH_MAX_SIZE=1``);
(d) ``naive``: a plain FastAPI handler that recomputes the whole window, no cache;
then (b) open loop at half its saturating rate (the latency target), (e) model work per frame,
incremental vs a full-window recompute, on the served inference path and on the eager reference,
and (f) memory of 10,000 sessions with full windows. ``--baseline REF`` runs (b) once more from
a ``git worktree`` of each ``REF`` given (its code and its shipped checkpoint), in the same
run, for the before-and-after rows.

The figures replace the section between the ``bench`` markers of ``--out``; the rest of the file
(the profile notes) is kept.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from curve_client.loadtest import LoadConfig, run
from curve_client.processes import child_env, free_port, http_ok, running, serve_command
from curve_client.worktree import worktree

if TYPE_CHECKING:
    from curve_core.model.compiled import InferencePath

START, END = "<!-- bench:start -->", "<!-- bench:end -->"
ROOT = Path(__file__).resolve().parent.parent


def publish(
    text: str, results: dict[str, Any], out: Path | None, raw: Path | None, markers: tuple[str, str]
) -> None:
    """Print ``text``; write ``results`` to ``raw`` and ``text`` between ``markers`` of ``out``."""
    sys.stdout.write(text + "\n")
    if raw is not None:
        raw.write_text(json.dumps(results, indent=1) + "\n")
    if out is not None:
        current = out.read_text() if out.exists() else None
        out.write_text(replace_section(current, text, *markers))


def replace_section(current: str | None, section: str, start: str, end: str) -> str:
    """``current`` with the text from ``start`` to ``end`` replaced by ``section`` (which holds
    both markers); appended at the end when the markers are absent; everything else kept."""
    if current is None:
        return f"# Benchmarks\n\n{section}\n"
    head, found, rest = current.partition(start)
    if found and end in rest:
        return head + section + rest.partition(end)[2]
    return current.rstrip("\n") + "\n\n" + section + "\n"


SHIPPED = ROOT / "weights" / "curve-v3"


@contextmanager
def server(kind: str, root: Path = ROOT, **env: str) -> Iterator[tuple[str, int]]:
    """Start ``kind`` (``echo``, ``naive`` or ``service``) from the checkout at ``root`` (another
    commit's worktree: its code is what runs); yield its URL and PID."""
    port = free_port()
    uvicorn = [sys.executable, "-m", "uvicorn", "--host", "127.0.0.1", "--port", str(port),
               "--log-level", "warning", "--no-access-log"]  # fmt: skip
    command = {
        "echo": [*uvicorn, "benchmarks.echo_app:app"],
        "naive": [*uvicorn, "benchmarks.naive_app:app"],
        "service": serve_command(port),
    }[kind]
    url = f"http://127.0.0.1:{port}"
    with running(
        command,
        http_ok(f"{url}/health/ready"),
        what=f"{kind} server",
        timeout_s=120,
        every_s=0.2,
        grace_s=20,
        env=child_env(CURVE_LOG_LEVEL="warning", **env),
        cwd=root,
        stdout=subprocess.DEVNULL,
    ) as process:
        yield url, process.pid


def closed_loop(kind: str, load: LoadConfig, **env: str) -> dict[str, Any]:
    with server(kind, **env) as (url, pid):
        run(replace(load, url=url, frames=3, prefix="warm"), quiet=True)  # first requests warm up
        return run(replace(load, url=url), server_pids=[pid], quiet=True)


ROUNDS = 3  # closed loops of each server, interleaved, when a baseline is compared


def interleaved(load: LoadConfig, roots: dict[str, Path], rounds: int) -> dict[str, dict[str, Any]]:
    """The service of each checkout in ``roots``, all started at once, loaded in turns for
    ``rounds`` rounds; each one's run of median server CPU per frame.

    In turns, because the server CPU of one closed loop varies by about 10 % with how the
    frames happen to batch: runs far apart in time compare that noise, not the code.
    """
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in roots}
    with ExitStack() as servers:
        started = {
            name: servers.enter_context(server("service", root)) for name, root in roots.items()
        }
        for url, _ in started.values():
            run(replace(load, url=url, frames=3, prefix="warm"), quiet=True)
        for k in range(rounds):
            for name, (url, pid) in started.items():
                runs[name].append(
                    run(replace(load, url=url, prefix=f"round{k}"), server_pids=[pid], quiet=True)
                )
    return {name: _median_cpu_run(r) for name, r in runs.items()}


def _median_cpu_run(runs: list[dict[str, Any]]) -> dict[str, Any]:
    ordered = sorted(runs, key=lambda r: r["server"].get("cpu_ms_per_frame", float("inf")))
    return ordered[len(ordered) // 2] | {"rounds": len(runs)}


def open_loop(rate: float, load: LoadConfig) -> dict[str, Any]:
    with server("service") as (url, pid):
        run(replace(load, url=url, frames=3, prefix="warm"), quiet=True)
        return run(replace(load, url=url, rate=rate), server_pids=[pid], quiet=True)


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    import statistics

    import torch

    samples = []
    with torch.inference_mode():
        for _ in range(20):
            fn()
        for _ in range(repeats):
            start = time.perf_counter()
            fn()
            samples.append(time.perf_counter() - start)
    return statistics.median(samples) * 1e3


def _window_work(path: InferencePath, feats: list[Any], repeats: int) -> dict[str, Any]:
    """One new frame then the window's temporal step, against encoding all ``feats``."""
    import torch

    from curve_core.batching import pad_features

    t = len(feats)
    history = torch.randn(1, t, path.model.embedding_dim)
    shift, mask = torch.zeros(1, t), torch.ones(1, t, dtype=torch.bool)
    new, window = pad_features(feats[-1:]), pad_features(feats)

    def incremental() -> None:
        encoding = path.encode_frames(*new)
        history[0, -1] = encoding.embedding[0]
        path.temporal(history, mask, shift if encoding.shift is not None else None)

    def full() -> None:
        encoding = path.encode_frames(*window)
        frame_shift = None if encoding.shift is None else encoding.shift[None]
        path.temporal(encoding.embedding[None], mask, frame_shift)

    inc, whole = _median_ms(incremental, repeats), _median_ms(full, repeats)
    return {"backend": path.backend, "incremental_ms": round(inc, 3),
            "full_window_ms": round(whole, 3), "ratio": round(whole / inc, 2)}  # fmt: skip


def model_work(repeats: int = 200) -> dict[str, dict[str, Any]]:
    """Median ms of one new frame (encode it, temporal over the window) vs a full recompute
    (encode the window's T frames, the same temporal step), for the shipped checkpoint on the
    path the service runs (``InferencePath``, ``CURVE_MODEL_BACKEND``'s default) and on the
    eager reference."""
    import numpy as np
    import torch

    from curve_core.checkpoint import load_checkpoint
    from curve_core.features import frame_features
    from curve_core.frame_json import frame_from_json, synthetic_frame
    from curve_core.model.compiled import InferencePath

    torch.set_num_threads(1)
    checkpoint = load_checkpoint(SHIPPED)
    model, t = checkpoint.model.eval(), checkpoint.config.window
    rng = np.random.default_rng(0)
    frames = [frame_from_json(synthetic_frame(rng, i, 10)) for i in range(t)]
    feats = [frame_features(f, checkpoint.config.anchors) for f in frames]
    return {
        "served": _window_work(InferencePath(model), feats, repeats),
        "eager": _window_work(InferencePath(model, "eager"), feats, repeats),
    }


def session_memory(sessions: int) -> dict[str, Any]:
    out = subprocess.run(
        [sys.executable, "-m", "benchmarks.session_memory", "--sessions", str(sessions)],
        cwd=ROOT, capture_output=True, text=True, check=True,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def machine() -> str:
    model = "unknown CPU"
    with open("/proc/cpuinfo") as fh:
        for line in fh:
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    return (f"{platform.machine()}, {os.cpu_count()} cores ({model}), Python "
            f"{platform.python_version()}, load average at start {load}")  # fmt: skip


def _row(name: str, s: dict[str, Any]) -> str:
    lat, cpu = s["latency_ms"], s["server"].get("cpu_ms_per_frame", float("nan"))
    errors = sum(s["errors"].values()) if s["errors"] else 0
    return (f"| {name} | {s['throughput_fps']} | {cpu} | {lat['p50']} | {lat['p99']} | "
            f"{lat['max']} | {errors} |")  # fmt: skip


def markdown(results: dict[str, Any], command: str) -> str:
    c = results["closed"]
    echo, batched, single, naive = (c[k] for k in ("echo", "batched", "unbatched", "naive"))
    cpu = {k: v["server"].get("cpu_ms_per_frame", float("nan")) for k, v in c.items()}
    load = results["load"]
    o, m, mem = results["open"], results["model"], results["memory"]
    served, eager = m["served"], m["eager"]
    baseline_rows, baseline_lines = [], []
    for base in results.get("baselines", []):
        before, short = base["batched"], base["commit"][:7]
        baseline_rows.append(_row(f"(b) at `{short}` (before): its code and checkpoint", before))
        rounds = before.get("rounds", 1)
        ratio = cpu["batched"] / before["server"].get("cpu_ms_per_frame", float("nan"))
        speed = batched["throughput_fps"] / before["throughput_fps"]
        baseline_lines.append(
            f"- service (b) vs (b) at `{short}`, the same run (the median of {rounds} turns "
            f"each): CPU per frame {ratio:.2f}x, throughput {speed:.2f}x."
        )
    lines = [
        START,
        f"Measured by `{command}` on {results['machine']}, {results['date']}.",
        "",
        f"Closed loop: {load['sessions']} sessions x {load['frames']} frames, "
        f"{load['detections']} detections each, `include_graph=false`, {load['processes']} "
        "client processes (`curve loadtest`). Server CPU is the server process's own user + "
        "system time over the run, per answered frame.",
        "",
        "| server | frames/s | server CPU ms/frame | p50 ms | p99 ms | max ms | errors |",
        "|---|---|---|---|---|---|---|",
        _row("(a) echo: same parsing and response, no model", echo),
        _row("(b) service, batching on (default)", batched),
        _row("(c) service, batching off", single),
        _row("(d) naive: plain handler, full window, no cache", naive),
        *baseline_rows,
        "",
        f"- service (b) vs echo: CPU per frame {cpu['batched'] / cpu['echo']:.2f}x the echo's "
        f"(target <= 2x), throughput {batched['throughput_fps'] / echo['throughput_fps']:.2f}x "
        "(target >= 0.85x).",
        *baseline_lines,
        f"- service (b) vs naive (d): throughput "
        f"{batched['throughput_fps'] / naive['throughput_fps']:.2f}x, "
        f"CPU per frame {cpu['batched'] / cpu['naive']:.2f}x.",
        f"- open loop at {o['config']['rate']:g} frames/s (half of (b)'s closed-loop rate): "
        f"p50 {o['latency_ms']['p50']} ms, p99 {o['latency_ms']['p99']} ms (target <= 25), "
        f"max {o['latency_ms']['max']} ms, errors {o['errors'] or 'none'}; the server's "
        f"histogram: p99 <= {o['server']['p99_ms_le']:g} ms.",
        f"- model work per frame (shipped checkpoint, 10 detections, T = 10, 1 thread), on the "
        f"served path ({served['backend']}): incremental {served['incremental_ms']} ms, "
        f"full-window recompute {served['full_window_ms']} ms, {served['ratio']}x (target >= "
        f"5x); eager: {eager['incremental_ms']} ms, {eager['full_window_ms']} ms, "
        f"{eager['ratio']}x.",
        f"- {mem['sessions']} sessions with full windows ({mem['frames_per_session']} frames of "
        f"{mem['detections_per_frame']} detections, posted through the service's path): RSS "
        f"growth {mem['rss_growth_mb']} MB ({mem['rss_per_session_kb']} KB a session; target "
        f"<= 277.8 MB, the figure before issue 21); the store's own count {mem['counted_mb']} MB.",
        "",
        "Raw figures: `--json`. The machine is shared: compare rows of one run, not runs.",
        END,
    ]
    return "\n".join(lines)


def batching_sweep(load: LoadConfig, sizes: list[int], waits: list[float]) -> str:
    """Closed-loop throughput and server CPU per frame for each batch size and wait."""
    rows = ["| batch max size | max wait ms | frames/s | server CPU ms/frame | p50 ms | p99 ms |",
            "|---|---|---|---|---|---|"]  # fmt: skip
    for size in sizes:
        for wait in waits if size > 1 else [0.0]:
            env = {"CURVE_BATCH_MAX_SIZE": str(size), "CURVE_BATCH_MAX_WAIT_MS": str(wait)}
            s = closed_loop("service", load, **env)
            lat, cpu = s["latency_ms"], s["server"]["cpu_ms_per_frame"]
            rows.append(f"| {size} | {wait:g} | {s['throughput_fps']} | {cpu} | "
                        f"{lat['p50']} | {lat['p99']} |")  # fmt: skip
            sys.stderr.write(rows[-1] + "\n")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="BENCHMARKS.md to update")
    parser.add_argument("--json", type=Path, default=None, help="also write the raw figures")
    parser.add_argument("--sessions", type=int, default=64, help="closed-loop sessions")
    parser.add_argument("--frames", type=int, default=50, help="frames per session")
    parser.add_argument("--memory-sessions", type=int, default=10_000)
    parser.add_argument("--sweep", action="store_true",
                        help="only sweep the batching settings (prints a table)")  # fmt: skip
    parser.add_argument("--baseline", nargs="*", default=[], metavar="REF",
                        help="also run (b) from a worktree of each REF, as a before")  # fmt: skip
    args = parser.parse_args(argv)
    load = LoadConfig(sessions=args.sessions, frames=args.frames, detections=10, processes=2)
    if args.sweep:
        sys.stdout.write(batching_sweep(load, [1, 4, 8, 16, 32], [0.0, 1.0, 2.0]) + "\n")
        return 0
    results: dict[str, Any] = {"machine": machine(), "date": time.strftime("%Y-%m-%d"),
                               "load": asdict(load), "closed": {}}  # fmt: skip
    runs = {
        "echo": ("echo", {}),
        "batched": ("service", {}),
        "unbatched": ("service", {"CURVE_BATCH_MAX_SIZE": "1"}),
        "naive": ("naive", {}),
    }
    if args.baseline:  # (b) is run in turns with the baselines below
        del runs["batched"]
    for name, (kind, env) in runs.items():
        sys.stderr.write(f"closed loop: {name}\n")
        results["closed"][name] = closed_loop(kind, load, **env)
    results["baselines"] = []
    if args.baseline:
        with ExitStack() as trees:
            roots = {"batched": ROOT}
            for ref in args.baseline:
                root, commit = trees.enter_context(worktree(ref))
                roots[commit] = root
            sys.stderr.write(f"closed loop, interleaved x{ROUNDS}: {', '.join(roots)}\n")
            medians = interleaved(load, roots, ROUNDS)
        results["closed"]["batched"] = medians.pop("batched")
        for commit, before in medians.items():
            results["baselines"].append({"commit": commit, "batched": before})
    rate = round(results["closed"]["batched"]["throughput_fps"] / 2, 1)
    sys.stderr.write(f"open loop at {rate} frames/s\n")
    results["open"] = open_loop(rate, replace(load, frames=args.frames * 2))
    sys.stderr.write("model work\n")
    results["model"] = model_work()
    sys.stderr.write(f"memory of {args.memory_sessions} sessions\n")
    results["memory"] = session_memory(args.memory_sessions)
    refs = " ".join(args.baseline)
    command = "make bench" + (
        f' BASELINE="{refs}"' if " " in refs else f" BASELINE={refs}" if refs else ""
    )
    publish(markdown(results, command), results, args.out, args.json, (START, END))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
