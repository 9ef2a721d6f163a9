"""The runner serves the inference path, equal to eager; CURVE_MODEL_BACKEND picks it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from curve_core.checkpoint import load_checkpoint
from curve_core.features import FrameBoxes
from service.engine import Engine
from service.inference.inputs import FrameLimits
from service.inference.runner import Job, ModelRunner
from service.metrics import ServiceMetrics
from service.records import History
from tests.service.helpers import WINDOW, random_sequence

SHIPPED = Path(__file__).resolve().parents[3] / "weights" / "curve-v3"


def jobs(runner: ModelRunner) -> list[Job]:
    limits = FrameLimits(bbox_tolerance=0.02, anchors=runner.config.anchors)

    def features(seed: int, n: int) -> list[np.ndarray]:
        return [limits.prepare(FrameBoxes.from_frame(f)).features for f in random_sequence(seed, n)]

    rng = np.random.default_rng(0)
    history = History(
        rng.normal(size=(WINDOW - 1, runner.model.embedding_dim)).astype(np.float32),
        rng.uniform(0, 2, size=WINDOW - 1).astype(np.float32),
    )
    return [
        (features(1, 1), history),
        (features(2, 3), History.empty()),
        (features(3, 1), History.empty()),
    ]


@pytest.mark.parametrize("path", [SHIPPED, None], ids=["curve-v3", "small"])
def test_the_runner_picks_the_inference_path_and_equals_eager(
    path: Path | None, checkpoint_path: Path
) -> None:
    checkpoint = load_checkpoint(path or checkpoint_path)
    fast, eager = ModelRunner(checkpoint), ModelRunner(checkpoint, "eager")
    assert fast.path.backend == "torchscript" and eager.path.backend == "eager"
    work = jobs(fast)
    for got, want in zip(fast.compute(work), eager.compute(work), strict=True):
        assert got.probability == pytest.approx(want.probability, abs=1e-5)
        assert got.uncertainty == pytest.approx(want.uncertainty, abs=1e-5)
        if want.shift_score is not None:
            assert got.shift_score == pytest.approx(want.shift_score, rel=1e-5, abs=1e-5)
        assert got.uncertain == want.uncertain
        np.testing.assert_allclose(got.embeddings, want.embeddings, atol=1e-5)
        np.testing.assert_allclose(got.frame_shifts, want.frame_shifts, rtol=1e-5, atol=1e-5)
        for a, b in zip(got.edges, want.edges, strict=True):
            for name in ("source", "target", "type"):
                np.testing.assert_array_equal(a[name], b[name])
            for name in ("score", "sigma", "weight"):
                np.testing.assert_allclose(a[name], b[name], atol=1e-5)


def test_the_backend_setting_reaches_the_runner(make_settings) -> None:
    assert Engine.load(make_settings(), ServiceMetrics()).runner.path.backend == "torchscript"
    for backend in ("eager", "fused"):
        engine = Engine.load(make_settings(model_backend=backend), ServiceMetrics())
        assert engine.runner.path.backend == backend


@pytest.mark.slow
def test_the_aoti_runner_equals_eager(
    checkpoint_path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # its packages: built here, not in ~
    checkpoint = load_checkpoint(checkpoint_path)
    fast = ModelRunner(checkpoint, "aoti")
    if fast.path.backend != "aoti":
        pytest.skip(f"AOTInductor unavailable here: {fast.path.fallback_reason}")
    assert list((tmp_path / "curve" / "aoti").glob("*.pt2"))
    work = jobs(fast)  # windows of T, 3 and 1 frames: the short ones padded to T
    eager = ModelRunner(checkpoint, "eager").compute(work)
    for got, want in zip(fast.compute(work), eager, strict=True):
        assert got.probability == pytest.approx(want.probability, abs=1e-5)
        assert got.uncertainty == pytest.approx(want.uncertainty, abs=1e-5)
        np.testing.assert_allclose(got.embeddings, want.embeddings, atol=1e-5)
        for a, b in zip(got.edges, want.edges, strict=True):
            assert (
                a[["source", "target", "type"]].tolist() == b[["source", "target", "type"]].tolist()
            )
