"""The Open Inference Protocol aliases answer as KServe and Triton clients expect."""

from __future__ import annotations

from fastapi.testclient import TestClient

from service.schemas.common import GraphEdge


def test_server_health_and_metadata(client: TestClient) -> None:
    assert client.get("/v2/health/live").json() == {"live": True}
    assert client.get("/v2/health/ready").json() == {"ready": True}
    meta = client.get("/v2").json()
    assert meta["name"] and meta["version"] and meta["extensions"] == []


def test_model_metadata_names_versions_platform_and_tensors(client: TestClient) -> None:
    info = client.get("/v1/model").json()
    name, version = info["name"], info["version"]
    meta = client.get(f"/v2/models/{name}").json()
    assert meta["name"] == name and meta["versions"] == [version] and meta["platform"]
    features = next(t for t in meta["inputs"] if t["name"] == "object_features")
    assert features == {"name": "object_features", "datatype": "FP32", "shape": [-1, -1, 15]}
    mask = next(t for t in meta["inputs"] if t["name"] == "frame_mask")
    assert mask["shape"] == [-1, info["window"]]
    assert {t["name"] for t in meta["outputs"]} >= {"collision_probability", "uncertainty"}
    assert client.get(f"/v2/models/{name}/versions/{version}").json() == meta
    assert client.get(f"/v2/models/{name}/ready").json() == {"name": name, "ready": True}
    assert client.get(f"/v2/models/{name}/versions/{version}/ready").json()["ready"] is True


def test_unknown_model_or_version_is_a_404_problem(client: TestClient) -> None:
    name = client.get("/v1/model").json()["name"]
    for path in ("/v2/models/other", f"/v2/models/{name}/versions/9.9.9", "/v2/models/x/ready"):
        response = client.get(path)
        assert response.status_code == 404, path
        assert response.headers["content-type"] == "application/problem+json"
        assert response.json()["type"] == "urn:curve:problem:model-not-found"


def test_model_metadata_needs_the_key_but_health_does_not(make_client) -> None:
    client = make_client(api_keys=("k1",))
    assert client.get("/v2/health/ready").status_code == 200
    assert client.get("/v2/models/curve-test").status_code == 401
    ok = client.get("/v2/models/curve-test", headers={"X-API-Key": "k1"})
    assert ok.status_code == 200


def test_operation_ids_are_tag_and_name(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    ids = [op["operationId"] for ops in spec["paths"].values() for op in ops.values()]
    assert len(ids) == len(set(ids))
    assert "sessions-post_frame" in ids and "oip-model_metadata" in ids
    for operation_id in ids:
        tag, _, name = operation_id.partition("-")
        assert tag.isalpha() and name.replace("_", "").isalpha(), operation_id


def test_model_metadata_outputs_are_what_a_frame_is_answered_with(client: TestClient) -> None:
    """Each output tensor is a field of the frame's answer; the two edge tensors together are
    the wire's edge fields, in order, with their types."""
    name = client.get("/v1/model").json()["name"]
    outputs = {t["name"]: t for t in client.get(f"/v2/models/{name}").json()["outputs"]}
    frame = {"frame_index": 0, "image": {"width": 128, "height": 72}, "detections": []}
    answer = client.post("/v1/sessions/oip/frames", json=frame).json()
    for tensor in ("collision_probability", "uncertainty", "uncertain"):
        assert outputs[tensor]["shape"] == [-1]
        assert answer[tensor] is not None
    assert ("shift_score" in outputs) == (answer["shift_score"] is not None)
    ints, floats = outputs["edges_source_target_type"], outputs["edges_score_sigma_weight"]
    assert (ints["datatype"], ints["shape"]) == ("INT64", [-1, 3])
    assert (floats["datatype"], floats["shape"]) == ("FP32", [-1, 3])
    assert list(GraphEdge.model_fields) == ["source", "target", "type", "score", "sigma", "weight"]
    assert set(outputs) == {
        "collision_probability",
        "uncertainty",
        "uncertain",
        "edges_source_target_type",
        "edges_score_sigma_weight",
    } | ({"shift_score"} if answer["shift_score"] is not None else set())
