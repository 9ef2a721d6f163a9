"""Liveness and readiness."""

from __future__ import annotations

from typing import Literal

from pydantic import ConfigDict

from service.schemas.common import Schema


class Liveness(Schema):
    model_config = ConfigDict(json_schema_extra={"examples": [{"status": "ok"}]})

    status: Literal["ok"] = "ok"


class Readiness(Schema):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"status": "ready", "checks": {"model": True, "store": True}}]
        }
    )

    status: Literal["ready"] = "ready"
    checks: dict[str, bool]
