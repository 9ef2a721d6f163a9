"""The model resource: what checkpoint is being served."""

from __future__ import annotations

from typing import Any

from pydantic import ConfigDict, Field

from service.schemas.common import Schema


class ModelInfo(Schema):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "name": "curve",
                    "version": "1.0.0",
                    "sha256": "3b7e1f0c9a5d4e2b8c6f1a0d9e8b7c6a5f4e3d2c1b0a9f8e7d6c5b4a3f2e1d0c",
                    "window": 10,
                    "config": {"graph_builder": "curve", "window": 10, "top_k": 3, "tau": 0.9},
                    "reference": {"n": 2086, "split": "val", "uncertainty_threshold": 0.61},
                }
            ]
        }
    )

    name: str
    version: str
    sha256: str = Field(description="sha256 of the weights file, verified at load")
    window: int = Field(description="T, frames per rolling window")
    config: dict[str, Any] = Field(description="the checkpoint's CurveConfig")
    reference: dict[str, Any] | None = Field(
        description="reference distributions for drift and the uncertainty threshold"
    )
