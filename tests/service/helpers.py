"""Test helpers of the service suite: the small config, frame makers, the reference model run,
the in-process async client, ``/metrics`` samples and a store record."""

from __future__ import annotations

import asyncio
import inspect
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from typing import Any

import httpx
import numpy as np
import torch
from fastapi import FastAPI
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from curve_core.batching import sequences_to_tensors
from curve_core.features import Anchor, Detection, Frame, FrameBoxes, frame_features
from curve_core.frame_json import frame_to_json
from curve_core.graph import EDGE_DTYPE, node_block
from curve_core.model.curve import CurveModel
from service.records import GraphFrame

WINDOW = 4
# The service suite's model size (through the one config factory, tests/factories.py).
SMALL = dict(
    window=WINDOW,
    node_latent_dim=16,
    encoder_hidden=32,
    num_relations=6,
    num_prototypes=8,
    gate_hidden=8,
    attention_dim=8,
    score_hidden=16,
    gcn_hidden=24,
    temporal_in=16,
    lstm_hidden=8,
    head_hidden=16,
)
DETECTED = ("car", "car", "car", "moto", "bicycle", "ped", "light", "sign")


def random_frame(
    rng: np.random.Generator, index: int, width: int = 128, height: int = 72, max_det: int = 6
) -> Frame:
    """A plausible detector frame: 0..max_det boxes inside the image."""
    detections = []
    for k in range(int(rng.integers(0, max_det + 1))):
        w, h = rng.uniform(2, width / 3), rng.uniform(2, height / 2)
        x, y = rng.uniform(0, width - w), rng.uniform(0, height - h)
        box = tuple(float(round(v, 1)) for v in (x, y, x + w, y + h))
        detections.append(Detection(str(rng.choice(DETECTED)), box, track_id=k))  # type: ignore[arg-type]
    return Frame(width, height, detections, frame_index=index, timestamp=index / 10)


def random_sequence(seed: int, length: int, **kwargs: Any) -> list[Frame]:
    rng = np.random.default_rng(seed)
    return [random_frame(rng, i, **kwargs) for i in range(length)]


def domain_windows(preset: str, seed: int, num_windows: int) -> list[list[Frame]]:
    """``num_windows`` windows of T frames from the generator's ``preset``."""
    from curve_lab.sim import generate_sequences, get_preset

    config = get_preset(preset, seed=seed, num_sequences=num_windows, window=WINDOW)
    return [list(seq.frames) for seq in generate_sequences(config)]


def reference_frames(num_windows: int) -> list[list[Frame]]:
    """The reference sample: ``source`` windows at seed 123."""
    return domain_windows("source", 123, num_windows)


@torch.no_grad()
def model_outputs(model: CurveModel, windows: list[list[Frame]]) -> tuple[np.ndarray, np.ndarray]:
    """Eval-mode (uncertainty, probability) of ``model.forward`` on each window."""
    feats = [[frame_features(f, model.config.anchors) for f in w] for w in windows]
    x, node_mask, frame_mask = sequences_to_tensors(feats, model.config.window)
    out, _ = model(x, node_mask, frame_mask)
    return out.prediction.uncertainty.numpy(), out.prediction.probability.numpy()


class FakeClock:
    """A monotonic clock that only moves when told to."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds


def frame_json(frame: Frame, **changes: Any) -> dict[str, Any]:
    """The API body of ``frame``, with top-level fields replaced by ``changes``."""
    return {**frame_to_json(frame), **changes}


FRAMES = [frame_json(f) for f in random_sequence(11, 8)]


def frame(index: int) -> dict[str, Any]:
    return {**FRAMES[index % len(FRAMES)], "frame_index": index}


def sample(client: TestClient | None, text: str | None, name: str, **labels: str) -> float:
    """One sample's value from ``/metrics``."""
    text = text if text is not None else client.get("/metrics").text  # type: ignore[union-attr]
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            if s.name == name and all(s.labels.get(k) == v for k, v in labels.items()):
                return s.value
    raise KeyError(name)


@asynccontextmanager
async def running(app: FastAPI) -> AsyncIterator[httpx.AsyncClient]:
    """The app with its lifespan, behind an in-process async client."""
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
            yield client


def record(index: int, dim: int = 3) -> GraphFrame:
    """A hand-made processed frame: one anchor, two detections, two edges."""
    anchors = [Anchor("ego", "ego_car", (0.42, 0.86, 0.58, 1.0))]
    detections = [Detection("car", (1.0, 2.0, 3.0, 4.0), 7), Detection("ped", (5.5, 6.0, 7.0, 9.1))]
    edges = np.array([(1, 0, 2, 0.9, 0.4, 1.0), (2, 0, 5, 1 / 3, 0.123456789, 0.7)], EDGE_DTYPE)
    return GraphFrame(
        frame_index=index,
        timestamp=index / 10,
        width=128,
        height=72,
        nodes=node_block(anchors, FrameBoxes.from_frame(Frame(128, 72, detections))),
        edges=edges,
        embedding=np.arange(dim, dtype=np.float32) / 7 + index,
        shift=0.25 + index / 8,  # exact in float32, as a store keeps it
    )


class Gate:
    """Holds the inference thread inside ``compute`` until opened; counts every job run."""

    def __init__(self, app: FastAPI) -> None:
        self.entered, self.opened, self.jobs = threading.Event(), threading.Event(), 0
        worker = app.state.engine.worker
        compute = worker.compute

        def gated(jobs: Any) -> Any:
            self.jobs += len(jobs)
            self.entered.set()
            self.opened.wait(10)
            return compute(jobs)

        worker.compute = gated


async def until(condition: Callable[[], bool | Awaitable[bool]], timeout_s: float = 5.0) -> None:
    """Wait (polling the event loop) until ``condition()`` holds (it may be a coroutine
    function); fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        held = condition()
        if inspect.isawaitable(held):
            held = await held
        if held:
            return
        assert time.monotonic() < deadline, "condition not reached"
        await asyncio.sleep(0.001)
