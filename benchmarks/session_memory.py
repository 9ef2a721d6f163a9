"""Memory of many sessions with full windows of realistic frames (prints JSON).

    python -m benchmarks.session_memory --sessions 10000

Frames are posted through the service's own path (input preparation, the model, the use case,
the in-process store), each session its own T frames with ~10 detections; the figure is the
process's resident memory after minus before, read from ``/proc/self/status``.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import gc
import json
import sys

import numpy as np


def rss_bytes() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


async def fill(sessions: int, detections: int) -> dict[str, float]:
    from curve_core.frame_json import synthetic_frame
    from service.engine import Engine
    from service.metrics import ServiceMetrics
    from service.schemas.common import FrameIn
    from service.settings import Settings
    from service.store import create_store
    from service.use_cases import post_frame

    settings = Settings(max_sessions=sessions, max_session_bytes=0, session_ttl_s=1e9)
    engine = Engine.load(settings, ServiceMetrics())
    await engine.start()
    store = create_store(settings, namespace=engine.sha256, window=engine.window)
    rng = np.random.default_rng(0)
    window = engine.window
    # A pool of distinct realistic frames; each session posts T of them through the real path.
    pool = [
        FrameIn.model_validate(synthetic_frame(rng, 0, detections)).to_boxes() for _ in range(200)
    ]
    await post_frame(store, engine, "warm", pool[0])
    await store.delete("warm")
    gc.collect()
    before = rss_bytes()
    for s in range(sessions):
        for i in range(window):
            f = pool[(s * 7 + i) % len(pool)]
            f = dataclasses.replace(f, frame_index=i, timestamp=i / 10)
            await post_frame(store, engine, f"s{s}", f)
    gc.collect()
    after = rss_bytes()
    await engine.stop()
    counted = store.nbytes  # type: ignore[attr-defined]
    return {
        "sessions": sessions,
        "frames_per_session": window,
        "detections_per_frame": detections,
        "rss_growth_mb": round((after - before) / 2**20, 1),
        "rss_per_session_kb": round((after - before) / sessions / 1024, 2),
        "counted_mb": round(counted / 2**20, 1),
        "counted_per_session_kb": round(counted / sessions / 1024, 2),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=10_000)
    parser.add_argument("--detections", type=int, default=10)
    args = parser.parse_args(argv)
    sys.stdout.write(json.dumps(asyncio.run(fill(args.sessions, args.detections))) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
