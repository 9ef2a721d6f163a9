"""The frame route answers plain requests without FastAPI's dependency solver, and the same
bytes' worth of JSON as the solved path; anything unusual goes through FastAPI as before."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi import routing
from fastapi.testclient import TestClient

from tests.service.helpers import frame_json, random_sequence

URL = "/v1/sessions/{}/frames"


@pytest.fixture
def solver_calls(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[str]]:
    """The paths of the requests FastAPI's dependency solver ran for."""
    calls: list[str] = []
    solve = routing.solve_dependencies

    async def counted(*args: object, **kwargs: object) -> object:
        calls.append(kwargs["request"].url.path)  # type: ignore[union-attr]
        return await solve(*args, **kwargs)

    monkeypatch.setattr(routing, "solve_dependencies", counted)
    yield calls


def test_a_plain_frame_skips_the_solver_and_answers_as_the_solved_path(
    client: TestClient, solver_calls: list[str]
) -> None:
    frames = random_sequence(3, 3)
    for k, frame in enumerate(frames):
        body = frame_json(frame, frame_index=k)
        plain = client.post(URL.format("plain"), json=body, headers={"X-Request-Timeout": "5"})
        # "True" and "2.5e0" are valid, but not plain: FastAPI validates them
        solved = client.post(
            URL.format("solved"),
            json=body,
            params={"include_graph": "True"},
            headers={"X-Request-Timeout": "2.5e0"},
        )
        assert plain.status_code == solved.status_code == 200
        assert plain.headers["content-type"] == solved.headers["content-type"]
        want = solved.json() | {"session_id": "plain"}
        assert plain.json() == want
    assert solver_calls == [URL.format("solved")] * len(frames)


@pytest.mark.parametrize(
    ("session_id", "params", "headers"),
    [
        ("bad id!", {}, {}),  # off the pattern: FastAPI's 422
        ("car", {"include_graph": "maybe"}, {}),
        ("car", {}, {"X-Request-Timeout": "0"}),
        ("car", {}, {"X-Request-Timeout": "-1"}),
    ],
)
def test_invalid_parameters_get_fastapis_answer(
    client: TestClient,
    solver_calls: list[str],
    session_id: str,
    params: dict[str, str],
    headers: dict[str, str],
) -> None:
    body = frame_json(random_sequence(4, 1)[0])
    response = client.post(URL.format(session_id), json=body, params=params, headers=headers)
    assert response.status_code == 422
    assert response.headers["content-type"] == "application/problem+json"
    assert len(solver_calls) == 1
    assert client.get("/v1/sessions/car").status_code == 404  # nothing was stored


def test_a_plain_request_with_a_bad_body_gets_the_same_problem(
    client: TestClient, solver_calls: list[str]
) -> None:
    body = frame_json(random_sequence(5, 1)[0]) | {"frame_index": -1}
    plain = client.post(URL.format("a"), json=body)
    solved = client.post(URL.format("a"), json=body, params={"include_graph": "yes"})
    assert plain.status_code == solved.status_code == 422
    assert plain.json() | {"instance": ""} == solved.json() | {"instance": ""}
    assert len(solver_calls) == 1
