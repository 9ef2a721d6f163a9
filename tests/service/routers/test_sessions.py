"""Sessions through the ASGI app: lifecycle, rolling window, incremental = full recompute."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from fastapi.testclient import TestClient

from curve_core.batching import pad_features
from curve_core.checkpoint import load_checkpoint
from curve_core.features import frame_features
from service.errors import StoreUnavailable
from tests.edges import frame_edges
from tests.service.helpers import WINDOW, domain_windows, frame_json, model_outputs, random_sequence

URL = "/v1/sessions/{}/frames"


def post(client: TestClient, sid: str, body: dict, **params: object) -> dict:
    response = client.post(URL.format(sid), json=body, params=params)
    assert response.status_code == 200, response.text
    return response.json()


def test_session_lifecycle(client: TestClient) -> None:
    frames = random_sequence(0, 2)
    first = post(client, "car-1", frame_json(frames[0]))
    assert first["session_id"] == "car-1"
    assert first["frame_index"] == 0
    assert first["window"] == {"capacity": WINDOW, "frames": 1, "complete": False}
    assert 0.0 <= first["collision_probability"] <= 1.0
    assert first["uncertainty"] >= 0.0
    assert first["model"] == {"name": "curve-test", "version": "0.1.0"}
    assert first["graph"]["frame_index"] == 0

    second = post(client, "car-1", frame_json(frames[1], frame_index=5))  # gaps are allowed
    info = client.get("/v1/sessions/car-1").json()
    assert info == {
        "session_id": "car-1",
        "window": {"capacity": WINDOW, "frames": 2, "complete": False},
        "last_frame_index": 5,
        "collision_probability": second["collision_probability"],
        "uncertainty": second["uncertainty"],
        "uncertain": second["uncertain"],
    }
    assert client.delete("/v1/sessions/car-1").status_code == 204
    gone = client.get("/v1/sessions/car-1")
    assert gone.status_code == 404
    assert gone.headers["content-type"] == "application/problem+json"
    assert gone.json()["type"] == "urn:curve:problem:session-not-found"
    assert client.delete("/v1/sessions/car-1").status_code == 404


def test_window_rolls_over_after_T_frames(client: TestClient) -> None:
    frames = random_sequence(1, WINDOW + 3)
    for k, frame in enumerate(frames):
        body = post(client, "roll", frame_json(frame))
        held = min(k + 1, WINDOW)
        assert body["window"] == {"capacity": WINDOW, "frames": held, "complete": held == WINDOW}
    graph = client.get("/v1/sessions/roll/graph").json()
    assert [g["frame_index"] for g in graph["frames"]] == [f.frame_index for f in frames[-WINDOW:]]
    assert graph["window"]["complete"] is True


def test_incremental_prediction_equals_full_recompute(client: TestClient, checkpoint_path) -> None:
    model = load_checkpoint(checkpoint_path).model
    frames = random_sequence(2, WINDOW + 2)
    for k, frame in enumerate(frames):
        body = post(client, "inc", frame_json(frame), include_graph="false")
        assert body["graph"] is None
        window = frames[max(0, k + 1 - WINDOW) : k + 1]
        uncertainty, probability = model_outputs(model, [window])  # model.forward on the window
        assert body["collision_probability"] == pytest.approx(float(probability[0]), abs=1e-5)
        assert body["uncertainty"] == pytest.approx(float(uncertainty[0]), abs=1e-5)


def test_graph_equals_the_models_edges(client: TestClient, checkpoint_path) -> None:
    checkpoint = load_checkpoint(checkpoint_path)
    frames = random_sequence(3, 3)
    for frame in frames:
        post(client, "g", frame_json(frame))
    graph = client.get("/v1/sessions/g/graph").json()
    anchors = checkpoint.config.anchors
    with torch.no_grad():
        x, node_mask = pad_features([frame_features(f, anchors) for f in frames])
        encoding = checkpoint.model.encode_frames(x, node_mask)
    edge_counts, degrees = [], []
    for f, (frame, served) in enumerate(zip(frames, graph["frames"], strict=True)):
        expected = [
            (e.source, e.target, e.type, e.score, e.sigma, e.weight)
            for e in frame_edges(encoding, f)
        ]
        got = [tuple(e.values()) for e in served["edges"]]
        assert [g[:3] for g in got] == [e[:3] for e in expected]
        np.testing.assert_allclose([g[3:] for g in got], [e[3:] for e in expected], atol=1e-5)
        nodes = served["nodes"]
        assert [n["id"] for n in nodes] == list(range(len(anchors) + len(frame.detections)))
        assert [n["anchor"] for n in nodes] == [True] * len(anchors) + [False] * len(
            frame.detections
        )
        ego = nodes[0]
        assert ego["name"] == anchors[0].name
        assert ego["bbox"] == pytest.approx(
            [anchors[0].box[0] * 128, anchors[0].box[1] * 72, anchors[0].box[2] * 128, 72.0]
        )
        assert [n["track_id"] for n in nodes[len(anchors) :]] == [
            d.track_id for d in frame.detections
        ]
        edge_counts.append(len(expected))
        degrees.append(2 * len(expected) / len(nodes))
    stats = graph["stats"]
    assert stats["avg_edges"] == pytest.approx(np.mean(edge_counts))
    assert stats["std_edges"] == pytest.approx(np.std(edge_counts))
    assert stats["avg_degree"] == pytest.approx(np.mean(degrees))


@pytest.mark.parametrize("length", [1, 3, WINDOW])
def test_stateless_predict_equals_the_sessions_prediction(client: TestClient, length: int) -> None:
    frames = random_sequence(4, length)
    for frame in frames:
        last = post(client, f"p{length}", frame_json(frame))
    response = client.post("/v1/predict", json={"frames": [frame_json(f) for f in frames]})
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["collision_probability"] == pytest.approx(last["collision_probability"], abs=1e-6)
    assert body["uncertainty"] == pytest.approx(last["uncertainty"], abs=1e-6)
    assert body["uncertain"] == last["uncertain"]
    assert body["window"] == {"capacity": WINDOW, "frames": length, "complete": length == WINDOW}
    session_graph = client.get(f"/v1/sessions/p{length}/graph").json()
    assert body["stats"] == pytest.approx(session_graph["stats"])
    # The same edges and types; their floats agree to rounding (stateless frames are encoded
    # padded together, a session's one by one, and sums over padded axes round differently).
    for stateless, session in zip(body["frames"], session_graph["frames"], strict=True):
        key = [(e["source"], e["target"], e["type"]) for e in stateless["edges"]]
        assert key == [(e["source"], e["target"], e["type"]) for e in session["edges"]]
        for name in ("score", "sigma", "weight"):
            got = [e[name] for e in stateless["edges"]]
            assert got == pytest.approx([e[name] for e in session["edges"]], rel=1e-5, abs=1e-6)


def test_out_of_order_frame_is_409_and_changes_nothing(client: TestClient) -> None:
    frames = random_sequence(5, 2)
    post(client, "ooo", frame_json(frames[0], frame_index=10))
    before = client.get("/v1/sessions/ooo/graph").json()
    for index in (10, 3):
        response = client.post(URL.format("ooo"), json=frame_json(frames[1], frame_index=index))
        assert response.status_code == 409
        problem = response.json()
        assert problem["type"] == "urn:curve:problem:frame-out-of-order"
        assert problem["last_frame_index"] == 10
    assert client.get("/v1/sessions/ooo/graph").json() == before


def test_uncertain_flag_follows_the_reference_threshold(client: TestClient) -> None:
    threshold = client.get("/v1/model").json()["reference"]["uncertainty_threshold"]
    flags = set()
    for window in domain_windows("source", 5, 12):
        frames = [frame_json(f) for f in window]
        body = client.post("/v1/predict", json={"frames": frames}).json()
        assert body["uncertain"] == (body["uncertainty"] > threshold)
        flags.add(body["uncertain"])
    assert flags == {True, False}  # the threshold is the reference median


def test_model_endpoint(client: TestClient, checkpoint_path) -> None:
    checkpoint = load_checkpoint(checkpoint_path)
    body = client.get("/v1/model").json()
    assert body["name"] == "curve-test"
    assert body["version"] == "0.1.0"
    assert body["sha256"] == checkpoint.sha256
    assert body["window"] == WINDOW
    assert body["config"] == checkpoint.config.to_dict() | {
        "anchors": [dict(a) for a in body["config"]["anchors"]]
    }
    assert set(body["reference"]) >= {"n", "split", "uncertainty", "uncertainty_threshold"}


def test_health(client: TestClient) -> None:
    assert client.get("/health/live").json() == {"status": "ok"}
    assert client.get("/health/ready").json() == {
        "status": "ready",
        "checks": {"model": True, "store": True},
    }


def test_the_shipped_checkpoint_is_the_default_and_serves() -> None:
    from service.main import create_app
    from service.settings import DEFAULT_CHECKPOINT, Settings

    assert DEFAULT_CHECKPOINT.with_suffix(".json").is_file(), "the shipped checkpoint is missing"
    assert DEFAULT_CHECKPOINT.name == "curve-v3"
    settings = Settings()
    assert settings.checkpoint == DEFAULT_CHECKPOINT
    with TestClient(create_app(settings)) as client:
        model = client.get("/v1/model").json()
        assert model["window"] == model["config"]["window"]
        reference = model["reference"]
        assert {"n", "split", "uncertainty", "collision_probability"} <= set(reference)
        assert len(reference["uncertainty"]["quantiles"]) == 101
        assert isinstance(reference["uncertainty_threshold"], float)
        assert len(reference["shift"]["quantiles"]) == 101
        assert set(reference["uncertain_rule"]) == {
            "error_rate",
            "shift_quantile",
            "shift_threshold",
        }
        assert client.app.state.engine.monitor.drift.signal == "shift"
        frames = [frame_json(f) for f in random_sequence(9, 2)]
        response = client.post("/v1/predict", json={"frames": frames})
        assert response.status_code == 200, response.text
        assert response.json()["shift_score"] >= 0


def test_a_first_frame_whose_write_fails_gives_its_slot_back(make_client) -> None:
    client = make_client(max_sessions=1)
    store = client.app.state.store
    put = store.put

    async def failing_put(state) -> None:
        raise StoreUnavailable("the store failed", retry_after_s=1)

    store.put = failing_put
    frame = frame_json(random_sequence(0, 1)[0])
    assert client.post("/v1/sessions/a/frames", json=frame).status_code == 503
    store.put = put
    # Had the failed session kept its admission, the one slot would still be taken (429).
    assert client.post("/v1/sessions/b/frames", json=frame).status_code == 200
    assert client.get("/v1/sessions/a").status_code == 404
