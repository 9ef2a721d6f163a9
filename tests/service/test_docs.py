"""``openapi.yaml`` is what the app serves; the settings table (docs/service.md) and make targets
hold.

(``docker-compose.yml`` and the image: tests/deploy/test_stack_config.py.)
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml
from fastapi.testclient import TestClient

from service import errors
from service.openapi import openapi_document, to_yaml
from service.settings import Settings
from service.settings_doc import env_name, settings_table, with_table

ROOT = Path(__file__).resolve().parents[2]


def test_openapi_yaml_equals_what_the_app_serves(client: TestClient) -> None:
    shipped = yaml.safe_load((ROOT / "openapi.yaml").read_text())
    served = client.get("/openapi.json").json()
    assert shipped == served, "openapi.yaml is stale: run `make openapi`"
    assert yaml.safe_load(to_yaml(openapi_document())) == served


def test_openapi_documents_the_contract(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    assert set(spec["paths"]) == {
        "/v1/sessions",
        "/v1/sessions/{session_id}/frames",
        "/v1/sessions/{session_id}",
        "/v1/sessions/{session_id}/graph",
        "/v1/sessions/{session_id}/predictions",
        "/v1/predict",
        "/v1/model",
        "/health/live",
        "/health/ready",
        "/metrics",
        "/v2",
        "/v2/health/live",
        "/v2/health/ready",
        "/v2/models/{model_name}",
        "/v2/models/{model_name}/versions/{model_version}",
        "/v2/models/{model_name}/ready",
        "/v2/models/{model_name}/versions/{model_version}/ready",
    }
    post = spec["paths"]["/v1/sessions/{session_id}/frames"]["post"]
    assert {"401", "409", "413", "422", "429", "503"} <= set(post["responses"])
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
    kinds = [v for v in vars(errors).values() if isinstance(v, errors.ProblemKind)]
    assert len(kinds) >= 20
    assert len({k.type for k in kinds}) == len(kinds)
    assert all(k.type.startswith("urn:curve:problem:") for k in kinds)


def test_the_settings_table_is_generated_from_the_settings_model() -> None:
    doc = (ROOT / "docs" / "service.md").read_text()
    assert with_table(doc) == doc, "the settings table of docs/service.md is stale: run `make docs`"
    for name in Settings.model_fields:
        assert f"`{env_name(name)}`" in settings_table()


def test_settings_table_follows_a_changed_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(Settings.model_fields["max_detections"], "default", 64)
    assert "| `CURVE_MAX_DETECTIONS` | `64` |" in settings_table()


@pytest.mark.parametrize(
    ("target", "runs"),
    [("serve", "curve serve"), ("openapi", "curve openapi"), ("test", "pytest")],
)
def test_make_targets_run_the_documented_commands(target: str, runs: str) -> None:
    dry = subprocess.run(
        ["make", "-n", "-W", ".venv/.dev", "-W", ".venv/.serve", target],
        cwd=ROOT, capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert runs in dry.stdout
