"""Open Inference Protocol (KServe / Triton "v2") health and model-metadata documents."""

from __future__ import annotations

from pydantic import ConfigDict, Field

from service.schemas.common import Schema


class ServerLive(Schema):
    live: bool


class ServerReady(Schema):
    ready: bool


class ServerMetadata(Schema):
    name: str
    version: str
    extensions: list[str] = Field(description="protocol extensions this server supports")


class TensorMetadata(Schema):
    name: str
    datatype: str = Field(description="OIP datatype, e.g. FP32, INT64, BOOL")
    shape: list[int] = Field(description="-1 for a dimension of variable size")


class ModelMetadata(Schema):
    """The model as OIP clients see it: versions, platform and its tensors."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "name": "curve",
                    "versions": ["1.0.0"],
                    "platform": "pytorch",
                    "inputs": [
                        {"name": "object_features", "datatype": "FP32", "shape": [-1, -1, 15]}
                    ],
                    "outputs": [
                        {"name": "collision_probability", "datatype": "FP32", "shape": [-1]}
                    ],
                }
            ]
        }
    )

    name: str
    versions: list[str]
    platform: str
    inputs: list[TensorMetadata]
    outputs: list[TensorMetadata]


class ModelReady(Schema):
    name: str
    ready: bool
