"""API keys as tenants: who a request is, decided before its body is read.

Each key in ``CURVE_API_KEYS`` is a tenant, ``name=key`` or a bare ``key`` (named ``tenant-<k>``
by its position). :class:`ApiKeyMiddleware` identifies the tenant of every request to a
protected path from ``X-API-Key: <key>`` or ``Authorization: Bearer <key>`` and answers 401 (with
``WWW-Authenticate``, RFC 6750) to a missing or unknown key before the app parses anything. The
tenant then namespaces the session store (:class:`service.store.base.TenantStore`), so no code
path reaches another tenant's sessions. Without keys, every request is the ``default`` tenant.
"""

from __future__ import annotations

import hmac
from collections.abc import Sequence
from dataclasses import dataclass

from starlette.types import ASGIApp, Receive, Scope, Send

from service.errors import UNAUTHORIZED, problem_response

DEFAULT_TENANT = "default"
PROTECTED_PREFIXES = ("/v1/", "/v2/models")


@dataclass(frozen=True)
class Tenants:
    """The configured keys and their tenant names (empty: authentication off)."""

    keys: tuple[tuple[bytes, str], ...]

    @classmethod
    def parse(cls, entries: Sequence[str]) -> Tenants:
        keys = []
        for k, entry in enumerate(entries):
            name, sep, key = entry.partition("=")
            keys.append(((key if sep else name).encode(), name if sep else f"tenant-{k}"))
        return cls(tuple(keys))

    @property
    def enabled(self) -> bool:
        return bool(self.keys)

    def identify(self, token: str | None) -> str | None:
        """The tenant of ``token``, or ``None``; compares with every key (no early exit)."""
        if not self.enabled:
            return DEFAULT_TENANT
        if not token:
            return None
        given, found = token.encode(), None
        for key, name in self.keys:
            if hmac.compare_digest(given, key) and found is None:
                found = name
        return found


def _token(scope: Scope) -> str | None:
    headers = dict(scope.get("headers") or [])
    if (key := headers.get(b"x-api-key")) is not None:
        return key.decode("latin-1").strip()
    scheme, _, credentials = headers.get(b"authorization", b"").decode("latin-1").partition(" ")
    return credentials.strip() if scheme.lower() == "bearer" else None


class ApiKeyMiddleware:
    """Set ``request.state.tenant``, or answer 401 on protected paths (pure ASGI)."""

    def __init__(self, app: ASGIApp, tenants: Tenants) -> None:
        self.app, self.tenants = app, tenants

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        token = _token(scope)
        tenant = self.tenants.identify(token)
        path = scope.get("path", "")
        if tenant is None and path.startswith(PROTECTED_PREFIXES):
            challenge = 'Bearer realm="curve"' + (', error="invalid_token"' if token else "")
            detail = (
                "the API key is not valid"
                if token
                else "send an API key as 'X-API-Key: <key>' or 'Authorization: Bearer <key>'"
            )
            response = problem_response(
                UNAUTHORIZED, detail, path, headers={"WWW-Authenticate": challenge}
            )
            await response(scope, receive, send)
            return
        scope.setdefault("state", {})["tenant"] = tenant
        await self.app(scope, receive, send)
