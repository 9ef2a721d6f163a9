"""The RFC 9457 problem document every error answers with."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class FieldError(BaseModel):
    loc: list[str] = Field(description="where in the request, e.g. ['body', 'detections', '0']")
    msg: str
    type: str = Field(description="pydantic's error type, e.g. 'literal_error'")


class Problem(BaseModel):
    """``application/problem+json``; ``type`` is one ``urn:curve:problem:*`` URI per class."""

    model_config = ConfigDict(
        extra="allow",
        json_schema_extra={
            "examples": [
                {
                    "type": "urn:curve:problem:frame-out-of-order",
                    "title": "Frame out of order",
                    "status": 409,
                    "detail": "frame_index 3 is not after the session's last frame 5",
                    "instance": "/v1/sessions/car-42/frames",
                    "last_frame_index": 5,
                }
            ]
        },
    )

    type: str = Field(description="machine-readable error class")
    title: str = Field(description="fixed summary of the class")
    status: int
    detail: str = Field(description="what was wrong with this request")
    instance: str = Field(description="the request path")
    errors: list[FieldError] | None = Field(None, description="validation errors (422 only)")
