"""The one exception a refused request raises: :class:`ProblemError`, its problem document."""

from __future__ import annotations

from datetime import UTC, datetime
from email.utils import parsedate_to_datetime
from typing import Any

import httpx

from curve_client.results import Problem, ResponseError

PROBLEM_PREFIX = "urn:curve:problem:"


class ProblemError(Exception):
    """The server answered with an error: its RFC 9457 problem document.

    ``type``, ``title``, ``status`` and ``detail`` are the document's; ``extensions`` holds its
    other members (``last_frame_index`` of a 409, ...); ``retry_after`` is the ``Retry-After``
    header in seconds, when there was one. An error that is not a problem document (a proxy's
    502 page, say) is one too, with ``type`` ``about:blank`` as RFC 9457 has it.
    """

    def __init__(self, problem: Problem, *, retry_after: float | None = None) -> None:
        super().__init__(problem)
        self.problem, self.retry_after = problem, retry_after

    @property
    def type(self) -> str:
        return self.problem.type

    @property
    def title(self) -> str:
        return self.problem.title

    @property
    def status(self) -> int:
        return self.problem.status

    @property
    def detail(self) -> str:
        return self.problem.detail

    @property
    def kind(self) -> str:
        """The class without its URN prefix: ``session-busy``, ``frame-out-of-order``, ..."""
        return self.type.removeprefix(PROBLEM_PREFIX)

    @property
    def extensions(self) -> dict[str, Any]:
        return dict(self.problem.extra)

    def __str__(self) -> str:
        return f"{self.status} {self.kind}: {self.detail}"


def retry_after_s(response: httpx.Response) -> float | None:
    """``Retry-After`` in seconds (a number of seconds or an HTTP date); None when absent."""
    value = response.headers.get("retry-after")
    if value is None:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, (when - datetime.now(UTC)).total_seconds())


def problem_of(response: httpx.Response) -> Problem:
    """The problem document of an error response (one built from the status when it has none)."""
    try:
        return Problem.from_json(response.json())
    except (ValueError, ResponseError):  # not JSON, or not a problem document
        text = response.text.strip().replace("\n", " ")
        return Problem(
            type="about:blank",
            title=response.reason_phrase,
            status=response.status_code,
            detail=text[:200],
            instance=response.request.url.path,
        )


def problem_error(response: httpx.Response) -> ProblemError:
    return ProblemError(problem_of(response), retry_after=retry_after_s(response))
