"""One frame walked through the hops ``docs/architecture.md`` lists, in the order it lists them.

The middleware order and each POST route's dependency list are read off the app; the calls of
the frame's path are recorded while one request runs. Each is held against the document, so a
hop added, removed or reordered in the code fails here until the document says so too.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.routing import iter_route_contexts
from fastapi.testclient import TestClient

from service import auth, middleware, use_cases
from service.engine import Engine
from service.inference.inputs import FrameLimits
from service.inference.monitor import PredictionMonitor
from service.inference.worker import InferenceWorker
from service.routers import sessions as sessions_router
from service.schemas.common import FrameIn
from service.store.base import SessionState, TenantStore
from tests.service.helpers import frame_json, random_sequence

DOC = Path(__file__).resolve().parents[3] / "docs" / "architecture.md"

MIDDLEWARE = ["ServiceMiddleware"]
DEPENDENCIES = {
    "/v1/sessions/{session_id}/frames": ["api_key_schemes", "frame_body", "frame_context"],
    "/v1/predict": ["api_key_schemes", "window_body", "get_engine", "get_deadline"],
}
# The calls of a frame's path after the middleware, as the document names them.
CALLS = [
    "FrameIn.to_boxes",
    "use_cases.post_frame",
    "Engine.prepare",
    "FrameLimits.prepare",
    "SessionStore.lock",
    "SessionStore.get_window",
    "SessionStore.reserve",
    "Engine.infer",
    "InferenceWorker.infer",
    "ModelRunner.compute",
    "PredictionMonitor.predicted",
    "SessionState.with_frame",
    "SessionStore.put",
    "frame_graph",
]


def hop_section() -> str:
    text = DOC.read_text()
    start = text.index("## One frame, from the POST to the returned edges")
    return text[start : text.index("\n## ", start + 1)]


def assert_named_in_order(names: list[str], text: str) -> None:
    """Each of ``names`` appears in backticks in ``text``, each after the one before it."""
    at = 0
    for name in names:
        found = text.find(f"`{name}`", at)
        assert found >= 0, f"docs/architecture.md does not name `{name}` after the hop before it"
        at = found + len(name)


def recording(calls: list[str], name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` that first appends ``name`` to ``calls`` (sync, async and context managers)."""
    if inspect.iscoroutinefunction(fn):

        @functools.wraps(fn)
        async def async_wrapper(*args: Any, **kwargs: Any) -> Any:
            calls.append(name)
            return await fn(*args, **kwargs)

        return async_wrapper

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        calls.append(name)
        return fn(*args, **kwargs)

    return wrapper


@pytest.fixture
def app(client: TestClient) -> FastAPI:
    return client.app  # type: ignore[return-value]


def test_the_middleware_is_the_documented_list_outermost_first(app: FastAPI) -> None:
    assert [m.cls.__name__ for m in app.user_middleware] == MIDDLEWARE
    assert_named_in_order(MIDDLEWARE, hop_section())


@pytest.mark.parametrize("path", sorted(DEPENDENCIES))
def test_each_post_route_has_the_documented_dependencies(app: FastAPI, path: str) -> None:
    # The routes as included (the router's own dependencies before the route's).
    (route,) = [r for r in iter_route_contexts(app.routes) if r.path == path]
    assert route.methods == {"POST"}
    assert [d.call.__name__ for d in route.dependant.dependencies] == DEPENDENCIES[path]
    assert route.body_field is None  # the body is parsed once, by the dependency
    assert_named_in_order(DEPENDENCIES[path], hop_section())


@pytest.fixture
def calls(app: FastAPI, monkeypatch: pytest.MonkeyPatch) -> Iterator[list[str]]:
    """Every hop of :data:`MIDDLEWARE` and :data:`CALLS` records its name when it runs."""
    recorded: list[str] = []
    for name in MIDDLEWARE:
        cls = getattr(middleware, name, None) or getattr(auth, name)
        monkeypatch.setattr(cls, "__call__", recording(recorded, name, cls.__call__))
    patched: list[tuple[Any, str, str]] = [
        (FrameIn, "to_boxes", "FrameIn.to_boxes"),
        (use_cases, "post_frame", "use_cases.post_frame"),
        (Engine, "prepare", "Engine.prepare"),
        (FrameLimits, "prepare", "FrameLimits.prepare"),
        (Engine, "infer", "Engine.infer"),
        (InferenceWorker, "infer", "InferenceWorker.infer"),
        (PredictionMonitor, "predicted", "PredictionMonitor.predicted"),
        (SessionState, "with_frame", "SessionState.with_frame"),
        (sessions_router, "frame_graph", "frame_graph"),
        *((TenantStore, m, f"SessionStore.{m}") for m in ("lock", "get_window", "reserve", "put")),
    ]
    for owner, attribute, name in patched:
        fn = inspect.getattr_static(owner, attribute)
        if isinstance(fn, classmethod | staticmethod):
            pytest.fail(f"{name} is not a plain function")
        monkeypatch.setattr(owner, attribute, recording(recorded, name, fn))
    # The worker holds the runner's bound method, taken when the engine was built.
    worker = app.state.engine.worker
    monkeypatch.setattr(
        worker, "compute", recording(recorded, "ModelRunner.compute", worker.compute)
    )
    yield recorded


def test_one_frame_walks_the_documented_hops_in_order(client: TestClient, calls: list[str]) -> None:
    (frame,) = random_sequence(3, 1)
    response = client.post("/v1/sessions/walk/frames", json=frame_json(frame))
    assert response.status_code == 200, response.text
    assert calls == MIDDLEWARE + CALLS
    assert_named_in_order(MIDDLEWARE + CALLS, hop_section())


def test_the_document_names_no_function_the_service_lacks() -> None:
    """Every ``Owner.attribute`` in backticks, of an owner listed here, exists."""
    owners = {
        "FrameIn": "service.schemas.common",
        "Engine": "service.engine",
        "FrameLimits": "service.inference.inputs",
        "SessionStore": "service.store.base",
        "SessionState": "service.store.base",
        "InferenceWorker": "service.inference.worker",
        "ModelRunner": "service.inference.runner",
        "PredictionMonitor": "service.inference.monitor",
        "CurveModel": "curve_core.model.curve",
        "use_cases": "service.use_cases",
    }
    for owner, attribute in re.findall(r"`(\w+)\.(\w+)`", hop_section()):
        if owner in owners:
            module = importlib.import_module(owners[owner])
            target = module if owner == "use_cases" else getattr(module, owner)
            assert hasattr(target, attribute), f"`{owner}.{attribute}` does not exist"
