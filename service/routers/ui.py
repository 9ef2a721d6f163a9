"""The session viewer: a static page, its script and its style sheet, under ``/ui``.

The page holds no data and needs no key: its script reads every session through ``/v1`` with
the API key the user typed into the page (kept in the tab's ``sessionStorage``), so the viewer is
behind exactly the key rules of the API (SECURITY.md, "The session viewer"). The files are the
package's own (``service/ui/``), listed here by name: nothing else under ``/ui`` is served. A strict
Content-Security-Policy lets the page run its own script and reach this origin only.
"""

from __future__ import annotations

from importlib.resources import files

from fastapi import APIRouter, HTTPException
from fastapi.responses import Response

from service.deps import SessionId

router = APIRouter(prefix="/ui", tags=["ui"], include_in_schema=False)

UI_FILES = files("service") / "ui"
ASSETS = {"viewer.js": "text/javascript", "viewer.css": "text/css", "viewer.svg": "image/svg+xml"}
# No inline script or style, no other origin, no framing, no forms posted anywhere.
CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; "
    "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-cache",
}


def _file(name: str, media_type: str) -> Response:
    body = (UI_FILES / name).read_bytes()
    return Response(body, media_type=media_type, headers=HEADERS)


def _page() -> Response:
    return _file("viewer.html", "text/html; charset=utf-8")


@router.get("/sessions")
async def sessions_page() -> Response:
    """The viewer with the tenant's sessions listed and none open."""
    return _page()


@router.get("/sessions/{session_id}")
async def session_page(session_id: SessionId) -> Response:
    """The viewer on one session (the script reads the id from the address)."""
    return _page()


@router.get("/static/{name}")
async def asset(name: str) -> Response:
    if name not in ASSETS:
        raise HTTPException(404, f"no viewer file {name!r}")
    return _file(name, ASSETS[name])
