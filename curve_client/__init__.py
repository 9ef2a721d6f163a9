"""Clients of the CURVE service: they speak HTTP to a running server and import no server code.

:class:`CurveClient` and :class:`AsyncCurveClient` are the API as Python methods with typed
results (:mod:`curve_client.results`), retries (:class:`RetryPolicy`) and one exception for a
refusal (:class:`ProblemError`); ``curve replay`` and ``curve loadtest`` are built on them.

The names are imported on first use: ``curve --help`` loads this package's command module,
and must neither pay for httpx nor fail where the ``client`` extra is not installed.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from curve_client.client import AsyncCurveClient, CurveClient
    from curve_client.errors import ProblemError
    from curve_client.results import (
        FrameResponse,
        ModelInfo,
        PredictResponse,
        ResponseError,
        SessionGraph,
        SessionInfo,
        SessionList,
        SessionPredictions,
    )
    from curve_client.retry import NO_RETRIES, RetryPolicy

_EXPORTS = {
    "AsyncCurveClient": "curve_client.client",
    "CurveClient": "curve_client.client",
    "ProblemError": "curve_client.errors",
    "FrameResponse": "curve_client.results",
    "ModelInfo": "curve_client.results",
    "PredictResponse": "curve_client.results",
    "ResponseError": "curve_client.results",
    "SessionGraph": "curve_client.results",
    "SessionInfo": "curve_client.results",
    "SessionList": "curve_client.results",
    "SessionPredictions": "curve_client.results",
    "NO_RETRIES": "curve_client.retry",
    "RetryPolicy": "curve_client.retry",
}
__all__ = [
    "NO_RETRIES",
    "AsyncCurveClient",
    "CurveClient",
    "FrameResponse",
    "ModelInfo",
    "PredictResponse",
    "ProblemError",
    "ResponseError",
    "RetryPolicy",
    "SessionGraph",
    "SessionInfo",
    "SessionList",
    "SessionPredictions",
]


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'curve_client' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
