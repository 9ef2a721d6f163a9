"""The session viewer (``/ui``) and the two routes it reads besides the graphs.

``GET /v1/sessions`` and ``GET /v1/sessions/{id}/predictions`` in the app (both stores), then
the page in a real headless Chromium against a live server of the shipped model: a replayed
session's drawn boxes, edges and risk points are the graph endpoint's, the slider moves the
scene, the key is the user's, the page runs under its Content-Security-Policy without an
error, and a screenshot is kept (``VIEWER_SCREENSHOT`` names where; the README's picture,
``docs/img/viewer.png``, is this test's).
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from service.store.base import SessionState, StoreLimits, TenantStore
from service.store.memory import MemoryStore
from service.store.redis import RedisStore
from tests.browser import chromium_page
from tests.live_server import live_server
from tests.redis_server import RedisServer
from tests.service.helpers import WINDOW, FakeClock, frame_json, random_sequence, record

ROOT = Path(__file__).resolve().parents[3]
SHIPPED = ROOT / "weights" / "curve-v3"
KEYS = "team=team-key-0123,other=other-key-4567"
TEAM, OTHER = {"X-API-Key": "team-key-0123"}, {"X-API-Key": "other-key-4567"}
FRAMES = [frame_json(f) for f in random_sequence(5, WINDOW + 3)]
# Where the browser test keeps its screenshot (read at import: the fixtures clear CURVE_*).
SCREENSHOT = Path(os.environ["VIEWER_SCREENSHOT"]) if "VIEWER_SCREENSHOT" in os.environ else None


def _post(client: TestClient, session: str, count: int, headers: dict[str, str]) -> None:
    for k in range(count):
        answer = client.post(f"/v1/sessions/{session}/frames", json=FRAMES[k], headers=headers)
        assert answer.status_code == 200, answer.text


def test_the_list_is_the_tenants_own_most_recent_first(
    make_client: Callable[..., TestClient], clock: FakeClock
) -> None:
    client = make_client(api_keys=KEYS.split(","))
    _post(client, "older", 1, TEAM)
    clock.advance(5.0)
    _post(client, "newer", 1, TEAM)
    _post(client, "theirs", 1, OTHER)
    listed = client.get("/v1/sessions", headers=TEAM).json()
    assert [s["session_id"] for s in listed["sessions"]] == ["newer", "older"]
    assert listed["sessions"][1]["idle_s"] == pytest.approx(5.0)
    assert listed["limit"] == 100
    assert [s["session_id"] for s in client.get("/v1/sessions?limit=1", headers=TEAM).json()[
        "sessions"
    ]] == ["newer"]  # fmt: skip
    assert client.get("/v1/sessions", headers=OTHER).json()["sessions"][0]["session_id"] == (
        "theirs"
    )
    assert client.get("/v1/sessions").status_code == 401
    assert client.get("/v1/sessions?limit=0", headers=TEAM).status_code == 422


def test_an_expired_session_is_not_listed(
    make_client: Callable[..., TestClient], clock: FakeClock
) -> None:
    client = make_client(session_ttl_s=10.0)
    _post(client, "gone", 1, {})
    clock.advance(11.0)
    assert client.get("/v1/sessions").json()["sessions"] == []


def test_predictions_are_what_each_frame_was_answered(client: TestClient) -> None:
    answers = []
    for frame in FRAMES:
        answer = client.post("/v1/sessions/s/frames?include_graph=false", json=frame)
        answers.append(answer.json())
    held = client.get("/v1/sessions/s/predictions").json()
    graph = client.get("/v1/sessions/s/graph").json()
    assert held["window"] == {"capacity": WINDOW, "frames": WINDOW, "complete": True}
    kept = answers[-WINDOW:]  # the window holds the last T frames, so do the predictions
    assert [p["frame_index"] for p in held["predictions"]] == [a["frame_index"] for a in kept]
    assert [p["frame_index"] for p in held["predictions"]] == [
        f["frame_index"] for f in graph["frames"]
    ]
    for p, a in zip(held["predictions"], kept, strict=True):
        assert (p["collision_probability"], p["uncertainty"], p["uncertain"]) == (
            a["collision_probability"], a["uncertainty"], a["uncertain"]
        )  # fmt: skip
    assert client.get("/v1/sessions/nobody/predictions").status_code == 404


def test_a_state_keeps_the_answers_of_its_windows_frames() -> None:
    store = TenantStore(MemoryStore(StoreLimits(ttl_s=60.0, max_sessions=10)), "t")
    state = SessionState.new("s", store.now())
    for k in range(WINDOW + 2):
        state = state.with_frame(
            record(k),
            WINDOW,
            probability=k / 100,
            uncertainty=0.5,
            uncertain=False,
            now=store.now(),
        )
    assert [p.frame_index for p in state.predictions] == list(range(2, WINDOW + 2))
    assert [p.frame_index for p in state.predictions] == [f.frame_index for f in state.frames]
    assert state.predictions[-1].collision_probability == (WINDOW + 1) / 100

    async def stored() -> tuple[SessionState | None, list[tuple[str, float]]]:
        await store.put(state)
        return await store.get("s"), await store.recent("", 10)

    got, listed = asyncio.run(stored())
    assert got is not None and got.predictions == state.predictions
    assert [key for key, _ in listed] == ["s"]


def test_the_redis_store_keeps_the_answers_and_lists_by_tenant(redis_server: RedisServer) -> None:
    if redis_server.process is None:
        redis_server.start()
    redis_server.admin().flushall()

    async def run() -> tuple[SessionState | None, list[str], list[str], list[str]]:
        limits = StoreLimits(ttl_s=60.0, max_sessions=10)
        base = RedisStore(redis_server.url, limits, namespace="c" * 64, window=WINDOW)
        team, other = TenantStore(base, "team"), TenantStore(base, "other")
        try:
            for store, session in ((team, "one"), (other, "theirs"), (team, "two")):
                state = SessionState.new(session, store.now())
                for k in range(WINDOW + 1):
                    state = state.with_frame(
                        record(k), WINDOW, probability=k / 10, uncertainty=0.25,
                        uncertain=k % 2 == 1, now=store.now(),
                    )  # fmt: skip
                    await store.reserve(session)
                    await store.put(state)
            got = await team.get("two")
            listed = [k for k, _ in await team.recent("", 10)]
            return (
                got,
                listed,
                [k for k, _ in await other.recent("", 10)],
                [k for k, _ in await team.recent("", 1)],
            )
        finally:
            await base.close()

    got, team_listed, other_listed, first = asyncio.run(run())
    assert got is not None
    assert [(p.frame_index, p.collision_probability, p.uncertain) for p in got.predictions] == [
        (k, k / 10, k % 2 == 1) for k in range(1, WINDOW + 1)
    ]
    assert team_listed == ["two", "one"] and other_listed == ["theirs"] and first == ["two"]


def test_the_page_is_static_public_and_under_a_strict_policy(
    make_client: Callable[..., TestClient],
) -> None:
    client = make_client(api_keys=KEYS.split(","))
    for path in ("/ui/sessions", "/ui/sessions/car-42"):
        page = client.get(path)  # no key: the page holds no data
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
        policy = page.headers["content-security-policy"]
        assert "default-src 'none'" in policy and "script-src 'self'" in policy
        assert "frame-ancestors 'none'" in policy and "unsafe" not in policy
        assert page.headers["x-content-type-options"] == "nosniff"
        assert '<script src="/ui/static/viewer.js"' in page.text and "http" not in page.text
    for name, media in (("viewer.js", "text/javascript"), ("viewer.css", "text/css")):
        asset = client.get(f"/ui/static/{name}")
        assert asset.status_code == 200 and asset.headers["content-type"].startswith(media)
        assert "http://" not in asset.text.replace("http://www.w3.org/2000/svg", "")  # no CDN
    assert client.get("/ui/static/viewer.html").status_code == 404
    assert client.get("/ui/static/..%2Fauth.py").status_code == 404
    assert client.get("/ui/sessions/bad id").status_code == 422
    assert client.get("/v1/sessions/x/graph").status_code == 401  # the data needs the key


def _replay(url: str, session: str, key: str) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "curve_core.cli", "replay", "--url", url, "--session", session,
         "--api-key", key, "--preset", "source", "--seed", "0", "--index", "3", "--keep"],
        cwd=ROOT, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr


DRAWN = """(() => {
  const scene = document.getElementById("scene");
  const lines = [...scene.querySelectorAll("line.edge")];
  return {
    frame: Number(scene.dataset.frameIndex),
    boxes: scene.querySelectorAll("rect.box").length,
    anchors: scene.querySelectorAll("rect.box.anchor").length,
    edges: lines.map((l) => [Number(l.dataset.source), Number(l.dataset.target),
                             Number(l.dataset.type), Number(l.getAttribute("stroke-width")),
                             l.getAttribute("stroke")]),
    points: [...document.querySelectorAll("#probability circle.point")]
      .map((c) => Number(c.dataset.frameIndex)),
    uncertainty: document.querySelectorAll("#uncertainty circle.point").length,
    selected: [...document.querySelectorAll("#probability circle.selected")]
      .map((c) => Number(c.dataset.frameIndex)),
    listed: [...document.querySelectorAll("#session-list a")].map((a) => a.textContent),
  };
})()"""


def _check_frame(drawn: dict[str, Any], frame: dict[str, Any]) -> None:
    assert drawn["frame"] == frame["frame_index"]
    assert drawn["boxes"] == len(frame["nodes"])
    assert drawn["anchors"] == sum(n["anchor"] for n in frame["nodes"])
    edges = frame["edges"]
    assert [e[:3] for e in drawn["edges"]] == [[e["source"], e["target"], e["type"]] for e in edges]
    # Width follows weight; one colour per relation type.
    by_weight = sorted(range(len(edges)), key=lambda k: edges[k]["weight"])
    widths = [drawn["edges"][k][3] for k in by_weight]
    assert widths == sorted(widths) and widths[-1] == 8.0
    colours = {}
    for edge, line in zip(edges, drawn["edges"], strict=True):
        assert colours.setdefault(edge["type"], line[4]) == line[4]


@pytest.mark.slow
def test_the_viewer_draws_a_replayed_session_in_chromium(tmp_path: Path) -> None:
    shot = SCREENSHOT or tmp_path / "viewer.png"
    with live_server(SHIPPED, CURVE_API_KEYS=KEYS) as url, chromium_page() as page:
        _replay(url, "replay", TEAM["X-API-Key"])
        _replay(url, "their-replay", OTHER["X-API-Key"])
        graph = httpx.get(f"{url}/v1/sessions/replay/graph", headers=TEAM).json()
        predictions = httpx.get(f"{url}/v1/sessions/replay/predictions", headers=TEAM).json()

        # Without a key the page loads and says what it needs.
        page.goto(f"{url}/ui/sessions/replay", until="document.body.dataset.state === 'error'")
        status = page.evaluate("document.getElementById('list-status').textContent")
        assert "401" in status and "Enter the API key" in status, status
        page.problems.clear()  # the console's report of that 401, the one error expected

        # The key typed into the page (the form), kept for this tab only.
        page.evaluate(
            "document.getElementById('api-key').value = 'team-key-0123';"
            "document.getElementById('key-form').requestSubmit()"
        )
        page.goto(f"{url}/ui/sessions/replay", until="document.body.dataset.state === 'ready'")
        drawn = page.evaluate(DRAWN)
        _check_frame(drawn, graph["frames"][-1])  # the latest frame first
        indices = [f["frame_index"] for f in graph["frames"]]
        assert drawn["points"] == indices == [p["frame_index"] for p in predictions["predictions"]]
        assert drawn["uncertainty"] == len(indices) and drawn["selected"] == [indices[-1]]
        assert drawn["listed"] == ["replay"]  # the other tenant's session is not there
        summary = page.evaluate("document.getElementById('summary').textContent")
        last = predictions["predictions"][-1]
        assert f"p = {last['collision_probability']:.4f}" in summary, summary
        page.screenshot(shot, width=1280, height=1300)

        # The slider over the window's frames.
        page.evaluate(
            "const s = document.getElementById('frame'); s.value = '0';"
            "s.dispatchEvent(new Event('input'))"
        )
        first = page.evaluate(DRAWN)
        _check_frame(first, graph["frames"][0])
        assert first["selected"] == [indices[0]]
        assert page.problems == [], page.problems  # no error, no CSP violation
    assert shot.stat().st_size > 10_000 and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
