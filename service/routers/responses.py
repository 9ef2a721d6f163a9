"""OpenAPI entries a route declares by hand: the problem documents it may answer with, and a
JSON body its dependency parses (``service.deps.frame_body``, ``window_body``)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel

from service.errors import PROBLEM_MEDIA_TYPE
from service.schemas.problem import Problem

_DESCRIPTIONS = {
    400: "Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused); "
    "or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)",
    401: "No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)",
    404: "Unknown session (or, under /v2, unknown model or version)",
    409: "frame_index not after the session's last frame",
    413: "Body larger than CURVE_MAX_BODY_BYTES",
    422: "Invalid input: unknown category, non-finite number, bad box, too many detections, "
    "bad session id",
    429: "Too many requests pending for this session; or, for a new session, the tenant "
    "already holds CURVE_TENANT_MAX_SESSIONS sessions (Retry-After)",
    503: "Overloaded, session capacity reached, session store unavailable, not ready, or "
    "shutting down (Retry-After)",
}
_RETRY_AFTER = {"Retry-After": {"description": "seconds to wait", "schema": {"type": "integer"}}}


def problems(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` for FastAPI: each status as a :class:`Problem` in problem+json."""
    return {
        status: {
            "model": Problem,
            "description": _DESCRIPTIONS[status],
            "content": {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}},
            **({"headers": _RETRY_AFTER} if status in (429, 503) else {}),
        }
        for status in statuses
    }


AUTH = (400, 401)  # 400: two credentials (RFC 6750 invalid_request)
BODY = (400, 413, 422)  # what a route that takes a JSON body may refuse it with


BODY_MODELS: dict[str, type[BaseModel]] = {}
"""The models of the bodies :func:`json_body` declared; ``service.main`` adds their schemas to
the document's components, which FastAPI fills only from body parameters."""


def json_body(model: type[BaseModel]) -> dict[str, Any]:
    """``openapi_extra["requestBody"]`` for a required JSON body of ``model``, for a route that
    parses its body in a dependency."""
    BODY_MODELS[model.__name__] = model
    ref = {"$ref": f"#/components/schemas/{model.__name__}"}
    return {"required": True, "content": {"application/json": {"schema": ref}}}
