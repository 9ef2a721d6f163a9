"""``openapi.yaml`` is what the app serves; ``docker-compose.yml`` is valid and consistent."""

from __future__ import annotations

from pathlib import Path

import yaml
from fastapi.testclient import TestClient

from service.errors import KINDS
from service.openapi import openapi_document, to_yaml
from service.settings import Settings

ROOT = Path(__file__).resolve().parents[2]


def test_openapi_yaml_equals_what_the_app_serves(client: TestClient) -> None:
    shipped = yaml.safe_load((ROOT / "openapi.yaml").read_text())
    served = client.get("/openapi.json").json()
    assert shipped == served, "openapi.yaml is stale: run `make openapi`"
    assert yaml.safe_load(to_yaml(openapi_document())) == served


def test_openapi_documents_the_contract(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    assert set(spec["paths"]) == {
        "/v1/sessions/{session_id}/frames",
        "/v1/sessions/{session_id}",
        "/v1/sessions/{session_id}/graph",
        "/v1/predict",
        "/v1/model",
        "/health/live",
        "/health/ready",
        "/metrics",
    }
    post = spec["paths"]["/v1/sessions/{session_id}/frames"]["post"]
    assert {"401", "403", "409", "413", "422", "429", "503"} <= set(post["responses"])
    assert set(post["responses"]["422"]["content"]) == {"application/problem+json"}
    schemas = spec["components"]["schemas"]
    for name in ("FrameIn", "FrameResponse", "SessionGraph", "PredictRequest", "Problem"):
        assert schemas[name].get("examples"), name
    frame_response = set(schemas["FrameResponse"]["properties"])
    assert {
        "session_id",
        "frame_index",
        "window",
        "collision_probability",
        "uncertainty",
        "uncertain",
        "graph",
        "model",
    } <= frame_response


def test_problem_types_are_distinct() -> None:
    assert len({k.type for k in KINDS}) == len(KINDS)
    assert all(k.type.startswith("urn:curve:problem:") for k in KINDS)


def test_docker_compose_is_valid_and_uses_known_settings() -> None:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    service = compose["services"]["curve"]
    known = {f"CURVE_{name.upper()}" for name in Settings.model_fields}
    env = service["environment"]
    assert set(env) <= known, set(env) - known
    Settings(**{k.removeprefix("CURVE_").lower(): v for k, v in env.items()})  # values parse
    assert "curve serve" in " ".join(service["command"])
    assert any("8000" in str(p) for p in service["ports"])
    assert "/health/ready" in " ".join(service["healthcheck"]["test"])


def test_makefile_has_serve_and_openapi_targets() -> None:
    makefile = (ROOT / "Makefile").read_text()
    assert "\nserve: $(STAMP)\n\t$(BIN)/curve serve\n" in makefile
    assert "\nopenapi: $(STAMP)\n" in makefile
