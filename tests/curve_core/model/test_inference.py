"""The inference path equals the eager reference: every shipped checkpoint, every config version
and variant it supports, every backend; and it falls back to eager with a reason."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
import torch

from curve_core.checkpoint import load_checkpoint
from curve_core.config import LEGACY_V1, LEGACY_V2, LEGACY_V3, CurveConfig
from curve_core.graph import edge_blocks
from curve_core.model import compiled
from curve_core.model.compiled import InferencePath, pad_nodes, pad_window
from curve_core.model.curve import CurveModel
from curve_core.model.inference import InferenceEncoder, unsupported_reason
from curve_core.model.outputs import FrameEncoding, Prediction
from tests.factories import random_frames, tiny_config

WEIGHTS = Path(__file__).resolve().parents[3] / "weights"
SHIPPED = sorted(p.stem for p in WEIGHTS.glob("*.json"))
TOLERANCE = {"rtol": 1e-5, "atol": 1e-5}  # "the same outputs as eager within 1e-5"
VARIANTS = {
    "v4": {},
    "v3": {**LEGACY_V3, "config_version": 3},
    "v2": {**LEGACY_V2, "config_version": 2},
    "v1": LEGACY_V1,
    "no_intervention": {"use_intervention": False},
    "no_uncertainty": {"use_uncertainty": False},
    "one_type": {"edge_typing": "one"},
    "argmax_types": {"edge_typing": "argmax"},
    "soft_types_t2": {"type_temperature": 2.0},
    "by_source": {"topk_group": "source"},
    "senders": {"readout": "senders"},
    "calibrated": {"calibration_scale": 1.7, "calibration_bias": -0.4},
    "no_density": {"shift_density": False},
}
FAST = ("fused", "torchscript")


def batch(sizes: list[int], n: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Random frames of ``sizes`` nodes padded to ``n`` (garbage in the padding)."""
    n = n or max(sizes)
    mask = torch.arange(n) < torch.tensor(sizes).unsqueeze(-1)  # (F, N)
    garbage = random_frames(len(sizes), n) * 3.0
    return torch.where(mask.unsqueeze(-1), random_frames(len(sizes), n), garbage), mask


def windows(model: CurveModel, lengths: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
    t = model.config.window
    mask = torch.arange(t) < torch.tensor(lengths).unsqueeze(-1)  # (B, T), left-aligned
    return torch.randn(len(lengths), t, model.embedding_dim) * mask.unsqueeze(-1), mask


def fit_density(model: CurveModel) -> CurveModel:
    if model.density is not None:
        g = torch.randn(200, model.shift_feature_dim)
        model.density.fit(g.abs(), (torch.arange(200) % 2).long())
    return model


def assert_same_encoding(got: FrameEncoding, ref: FrameEncoding, exact_pool: bool = True) -> None:
    n = ref.node_mask.shape[1]  # a compiled path may pad further: compare the real part
    torch.testing.assert_close(got.embedding, ref.embedding, **TOLERANCE)
    assert torch.equal(got.relations[:, :n, :n], ref.relations)
    assert not got.relations[:, n:].any() and not got.relations[:, :, n:].any()
    if exact_pool:
        assert torch.equal(got.pooled[:, :n], ref.pooled)
    assert torch.equal(got.pooled.sum(-1), ref.pooled.sum(-1))
    for name in ("weight", "score", "sigma"):
        torch.testing.assert_close(getattr(got, name)[:, :n, :n], getattr(ref, name), **TOLERANCE)
    assert (got.shift is None) == (ref.shift is None)
    if ref.shift is not None:
        torch.testing.assert_close(got.shift, ref.shift, **TOLERANCE)
    for a, b in zip(edge_blocks(got), edge_blocks(ref), strict=True):
        assert a[["source", "target", "type"]].tolist() == b[["source", "target", "type"]].tolist()
        for name in ("score", "sigma", "weight"):
            torch.testing.assert_close(
                torch.tensor(a[name].tolist()), torch.tensor(b[name].tolist()), **TOLERANCE
            )


def assert_same_prediction(got: Prediction, ref: Prediction) -> None:
    for name in ("probability", "uncertainty", "logits_mu", "logits_logvar"):
        torch.testing.assert_close(getattr(got, name), getattr(ref, name), **TOLERANCE)
    assert (got.shift is None) == (ref.shift is None)
    if ref.shift is not None:
        torch.testing.assert_close(got.shift, ref.shift, **TOLERANCE)


def assert_path_equals_eager(model: CurveModel, path: InferencePath) -> None:
    with torch.inference_mode():
        for sizes in ([5], [14, 6, 9, 4], [1, 2, 3]):
            x, mask = batch(sizes)
            assert_same_encoding(path.encode_frames(x, mask), model.encode_frames(x, mask))
        emb, frame_mask = windows(model, [model.config.window, 1, 3, model.config.window])
        shift = torch.rand(frame_mask.shape) * frame_mask
        got, ref = path.temporal(emb, frame_mask, shift), model.temporal(emb, frame_mask, shift)
        assert_same_prediction(got, ref)
        assert (ref.shift is not None) == model.has_shift


@pytest.mark.parametrize("backend", FAST)
@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_checkpoint_gives_eagers_outputs(name: str, backend: str) -> None:
    model = load_checkpoint(WEIGHTS / name).model
    path = InferencePath(model, backend)  # type: ignore[arg-type]
    assert path.backend == backend and path.fallback_reason is None
    assert_path_equals_eager(model, path)


def test_the_shipped_checkpoints_cover_every_config_version() -> None:
    versions = {load_checkpoint(WEIGHTS / name).config.config_version for name in SHIPPED}
    assert versions == {1, 2, 4}  # version 3 (the density on g_t): VARIANTS["v3"]


@pytest.mark.parametrize("backend", FAST)
@pytest.mark.parametrize("overrides", VARIANTS.values(), ids=VARIANTS.keys())
def test_every_variant_gives_eagers_outputs(overrides: dict, backend: str) -> None:
    torch.manual_seed(3)
    model = fit_density(CurveModel(tiny_config(**overrides)).eval())
    assert_path_equals_eager(model, InferencePath(model, backend))  # type: ignore[arg-type]


@pytest.mark.parametrize("backend", FAST)
def test_full_size_random_model_gives_eagers_outputs(backend: str) -> None:
    model = fit_density(CurveModel(CurveConfig()).eval())
    assert_path_equals_eager(model, InferencePath(model, backend))  # type: ignore[arg-type]


def test_duplicate_detections_give_eagers_edges_and_embedding() -> None:
    """Top-K between equal scores breaks ties as eager does (the same ``topk``); SAGPool may
    keep the other copy of a duplicated node (its score differs from its twin's by rounding,
    in eager too), which leaves the embedding the same; the kept-node mask is not served."""
    model = CurveModel(tiny_config()).eval()
    x = random_frames(1, 6)
    x[0, 3:] = x[0, :3]  # every node twice: equal scores between the copies
    mask = torch.ones(1, 6, dtype=torch.bool)
    with torch.inference_mode():
        for backend in FAST:
            path = InferencePath(model, backend)  # type: ignore[arg-type]
            got, ref = path.encode_frames(x, mask), model.encode_frames(x, mask)
            assert_same_encoding(got, ref, exact_pool=False)


@pytest.mark.parametrize("builder", ["dense", "rule", "rs2g"])
def test_baselines_fall_back_to_eager_with_a_logged_reason(
    builder: str, caplog: pytest.LogCaptureFixture
) -> None:
    model = CurveModel(tiny_config(graph_builder=builder)).eval()
    with caplog.at_level(logging.WARNING, logger="curve_core.model.compiled"):
        path = InferencePath(model, "torchscript")
    assert path.backend == "eager" and "graph_builder" in (path.fallback_reason or "")
    assert "graph_builder" in caplog.text
    assert_path_equals_eager(model, path)


def test_a_model_in_training_mode_has_no_inference_path() -> None:
    model = CurveModel(tiny_config()).train()
    assert "training" in (unsupported_reason(model) or "")
    with pytest.raises(ValueError, match="training"):
        InferenceEncoder(model)


def test_a_failing_compile_falls_back_one_step_with_its_reason(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    model = CurveModel(tiny_config()).eval()
    monkeypatch.setattr(compiled.shutil, "which", lambda _: None)  # no C++ compiler
    with caplog.at_level(logging.WARNING, logger="curve_core.model.compiled"):
        path = InferencePath(model, "aoti", cache_dir=tmp_path)
    assert path.backend == "torchscript"
    assert "C++ compiler" in (path.fallback_reason or "") and "C++ compiler" in caplog.text

    def broken(_: torch.nn.Module) -> torch.jit.ScriptModule:
        raise RuntimeError("cannot script")

    monkeypatch.setattr(compiled, "_script", broken)
    path = InferencePath(model, "torchscript")
    assert path.backend == "fused" and "cannot script" in (path.fallback_reason or "")
    assert_path_equals_eager(model, path)


def test_eager_backend_is_the_reference_itself() -> None:
    model = CurveModel(tiny_config()).eval()
    path = InferencePath(model, "eager")
    assert path.backend == "eager" and path.fallback_reason is None
    x, mask = batch([4, 7])
    torch.testing.assert_close(
        path.encode_frames(x, mask).embedding,
        model.encode_frames(x, mask).embedding,
        rtol=0,
        atol=0,
    )


def test_padding_nodes_and_frames_is_invisible() -> None:
    model = fit_density(CurveModel(tiny_config()).eval())
    path = InferencePath(model, "fused")
    x, mask = batch([5, 3])
    emb, frame_mask = windows(model, [2, 1])
    with torch.inference_mode():
        padded = path.encode_frames(*pad_nodes(x, mask, 16))
        assert_same_encoding(padded, model.encode_frames(x, mask))
        longer = path.temporal(*pad_window(emb[:, :2], frame_mask[:, :2], model.config.window))
        assert_same_prediction(longer, model.temporal(emb[:, :2], frame_mask[:, :2]))


@pytest.mark.slow
def test_aoti_gives_eagers_outputs_for_any_size_and_builds_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    model = fit_density(CurveModel(tiny_config()).eval())
    path = InferencePath(model, "aoti", cache_dir=tmp_path)
    if path.backend != "aoti":
        pytest.skip(f"AOTInductor unavailable here: {path.fallback_reason}")
    assert_path_equals_eager(model, path)  # 1 to 14 nodes, windows of 1 to T frames
    with torch.inference_mode():
        x, mask = batch([40, 3])
        assert_same_encoding(path.encode_frames(x, mask), model.encode_frames(x, mask))
        emb, frame_mask = windows(model, [2, 1])  # shorter than T: padded to it
        got = path.temporal(emb[:, :2], frame_mask[:, :2])
        assert_same_prediction(got, model.temporal(emb[:, :2], frame_mask[:, :2]))
    assert len(list(tmp_path.glob("*.pt2"))) == 2  # the encoder and the temporal step

    def no_compiler(*_: object, **__: object) -> str:
        raise AssertionError("compiled again")

    monkeypatch.setattr("torch._inductor.aoti_compile_and_package", no_compiler)
    again = InferencePath(model, "aoti", cache_dir=tmp_path)
    assert again.backend == "aoti"
    assert_path_equals_eager(model, again)
