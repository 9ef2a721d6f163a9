"""The frame route without FastAPI's per-request dependency solving.

``POST /v1/sessions/{session_id}/frames`` is the hot route: FastAPI's ``solve_dependencies``
took about a fifth of the service's GIL time per frame (BENCHMARKS.md, "Where the time went").
:class:`FrameRoute` keeps the route as declared, so the OpenAPI document and every error stay
FastAPI's, and answers a request whose path, query and header parameters are plainly valid
itself: the same body parser, the same context and endpoint, the answer serialised once by
pydantic-core. Any other request (a session id off its pattern, an unusual ``include_graph``
or ``X-Request-Timeout`` spelling, a repeated parameter) goes to FastAPI's own handler, which
validates and answers exactly as before.
"""

from __future__ import annotations

import re
from collections.abc import Awaitable, Callable, Coroutine
from typing import Any

from fastapi import Request, Response
from fastapi.routing import APIRoute

from service.deps import SESSION_ID_PATTERN, frame_body, frame_context
from service.schemas.common import Schema

Endpoint = Callable[..., Awaitable[Schema]]
_SESSION_ID = re.compile(SESSION_ID_PATTERN)
_BOOLEANS = {"true": True, "false": False, "1": True, "0": False}
_SECONDS = re.compile(r"[0-9]{1,9}(?:\.[0-9]{1,9})?")
JSON = "application/json"


def _plain_timeout(request: Request) -> tuple[bool, float | None]:
    """``(usable, seconds)``: no ``X-Request-Timeout``, or one plain positive number."""
    values = request.headers.getlist("x-request-timeout")
    if not values:
        return True, None
    if len(values) > 1 or not _SECONDS.fullmatch(values[0]) or float(values[0]) <= 0:
        return False, None
    return True, float(values[0])


def _plain_include_graph(request: Request) -> bool | None:
    """``include_graph`` when absent (true) or spelled plainly, else ``None``."""
    values = request.query_params.getlist("include_graph")
    if not values:
        return True
    return _BOOLEANS.get(values[0]) if len(values) == 1 else None


class FrameRoute(APIRoute):
    """An ``APIRoute`` whose plainly valid requests skip the dependency solver (module doc).

    The endpoint is called as FastAPI would call it, with the parsed body, the frame context
    and ``include_graph``; its ``Schema`` answer is written with ``model_dump_json``.
    """

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        solved = super().get_route_handler()
        endpoint: Endpoint = self.endpoint

        async def handle(request: Request) -> Response:
            session_id = request.path_params.get("session_id", "")
            include_graph = _plain_include_graph(request)
            usable, timeout = _plain_timeout(request)
            if include_graph is None or not usable or not _SESSION_ID.fullmatch(session_id):
                return await solved(request)
            frame = await frame_body(request)
            context = await frame_context(request, timeout)
            answer = await endpoint(session_id, frame, context, include_graph)
            return Response(answer.model_dump_json(), media_type=JSON)

        return handle
