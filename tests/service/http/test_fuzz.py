"""Schemathesis against the committed ``openapi.yaml`` on a real server: no 5xx, and every
response (status, content type, body) is one the contract documents.

Each operation gets its schema's examples plus generated cases, valid and invalid (negative
mode), from a fixed seed, so a failure reproduces run to run (about 310 cases on the open
server, 60 on the keyed one, 15-20 s here). The coverage phase is off: it enumerates every
boundary of every field and would take minutes here.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import schemathesis
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from tests.live_server import live_server

OPENAPI = Path(__file__).resolve().parents[3] / "openapi.yaml"
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]
# A client may shorten its deadline (X-Request-Timeout, seconds > 0); one shorter than a frame's
# compute answers 503 inference-timeout by design, which is no server fault: the fuzzer's valid
# deadlines are raised to this floor, malformed values still reach the server as generated.
MIN_DEADLINE_S = 5.0
SECURED = ("/v1/", "/v2/models/")  # the paths that need X-API-Key when CURVE_API_KEYS is set


def load_schema(max_examples: int) -> schemathesis.BaseSchema:
    """``openapi.yaml`` with ``max_examples`` generated cases per operation (16 operations, 10
    with inputs to vary; the others are sent once)."""
    config = schemathesis.Config.from_dict(
        {
            "seed": 11,
            "phases": {
                "examples": {"enabled": True},
                "coverage": {"enabled": False},
                "fuzzing": {"enabled": True},
                "stateful": {"enabled": False},
            },
            "generation": {
                "mode": "all",  # positive and negative cases
                "max-examples": max_examples,
                "deterministic": True,
                "database": "none",
            },
        }
    )
    loaded = schemathesis.openapi.from_path(OPENAPI, config=config)
    loaded.hook("map_headers")(_deadline_floor)
    return loaded


def _deadline_floor(
    context: schemathesis.HookContext, headers: dict[str, Any] | None
) -> dict[str, Any] | None:
    for name, value in (headers or {}).items():
        if name.lower() == "x-request-timeout" and _short_deadline(value):
            headers[name] = str(MIN_DEADLINE_S)  # type: ignore[index]
    return headers


def _short_deadline(value: Any) -> bool:
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        return False
    return 0 < seconds < MIN_DEADLINE_S


schema = load_schema(max_examples=30)
keyed_schema = load_schema(max_examples=5)


@pytest.fixture(scope="module")
def server(checkpoint_path: Path) -> Iterator[str]:
    with live_server(checkpoint_path) as url:
        yield url


@pytest.fixture(scope="module")
def keyed_server(checkpoint_path: Path) -> Iterator[str]:
    with live_server(checkpoint_path, CURVE_API_KEYS="fuzz=fuzz-key-0123456789") as url:
        yield url


@pytest.mark.slow
@schema.parametrize()
def test_every_response_conforms_to_openapi_yaml(case: schemathesis.Case, server: str) -> None:
    case.call_and_validate(base_url=server, checks=CHECKS)


@pytest.mark.slow
@keyed_schema.parametrize()
def test_generated_keys_get_a_conforming_401(case: schemathesis.Case, keyed_server: str) -> None:
    """With keys on, the fuzzer's own (random or missing) credentials never get through: 401,
    or, when it sent both credential headers, 400 if both are credentials (two are refused)."""
    response = case.call_and_validate(base_url=keyed_server, checks=CHECKS)
    if case.path.startswith(SECURED):
        sent = {k.lower() for k in (case.headers or {})} & {"x-api-key", "authorization"}
        allowed = {400, 401} if len(sent) > 1 else {401}
        assert response.status_code in allowed, (case.method, case.path, response.status_code)
        if response.status_code == 400:
            return
        assert response.headers["www-authenticate"]
