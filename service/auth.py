"""API keys as tenants: who a request is, decided before its body is read.

Each key is a tenant, ``name=key`` or a bare ``key``, from ``CURVE_API_KEYS`` (comma-separated) and
``CURVE_API_KEY_FILE`` (one a line), merged; a duplicate key or name, or a key file that cannot be
read, stops start-up (:class:`KeyConfigError`, whose message names where the entry is, never the
key). The first ``=`` of an entry ends its name, so a key that holds a ``=`` (base64 padding) must
be named. A bare key's tenant is named after its digest (``sha256:`` and 16 hex digits), never
after its place in a list: replicas sharing one session store with different key lists (a key
being added or revoked on some of them) still give one key one tenant, and never give two keys
the same one. Only the keys' sha256 digests are kept, and a token is compared with every one of
them by :func:`hmac.compare_digest`: equal lengths, so the comparison takes the same time whichever
key, if any, it matches.

:meth:`AccessPolicy.admit` (run by :class:`service.middleware.ServiceMiddleware`) identifies the
tenant of every request to a protected path from ``X-API-Key: <key>`` or ``Authorization: Bearer
<key>`` and answers 401 (with ``WWW-Authenticate``, RFC 6750) to a missing or unknown key before
the app parses anything. The protected paths are
``/v1/`` and ``/v2/models`` always, the docs with ``CURVE_PROTECT_DOCS`` (default on) and
``/metrics`` with ``CURVE_PROTECT_METRICS`` (default off): see :func:`protected_prefixes`. A request
to them that carries more than one credential (two ``X-API-Key`` headers, two ``Authorization``
headers, or ``X-API-Key`` with a Bearer ``Authorization``) is 400 ``bad-request`` (RFC 6750
``invalid_request``): a proxy in front may read another one than this service would. The
tenant then namespaces the session store (:class:`service.store.base.TenantStore`), so no code
path reaches another tenant's sessions. Without keys, every request is the ``default`` tenant and
nothing is protected.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from starlette.types import ASGIApp, Scope

from service.errors import BAD_REQUEST, UNAUTHORIZED, problem_response
from service.settings import Settings

log = logging.getLogger(__name__)

DEFAULT_TENANT = "default"
PROTECTED_PREFIXES = ("/v1/", "/v2/models")  # behind the key whenever keys are set
DOCS_PREFIXES = ("/docs", "/redoc", "/openapi.json")  # /docs/oauth2-redirect included
METRICS_PREFIXES = ("/metrics",)
# A tenant name prefixes its store keys (``<tenant>/<id>``): the session-id alphabet, no ``/``.
TENANT_NAME = re.compile(r"[A-Za-z0-9._:-]{1,64}")
# A bare key's tenant: this prefix and the first hex digits of its sha256 (64 bits: two of a few
# thousand keys share them with odds below 1e-12, and start-up refuses it if they ever do).
DERIVED_PREFIX = "sha256:"
DERIVED_HEX_DIGITS = 16


class KeyConfigError(ValueError):
    """API keys start-up refuses; the message says where the entry is, never what the key is."""


def _digest(key: bytes) -> bytes:
    return hashlib.sha256(key).digest()


def derived_name(key: str) -> str:
    """The tenant of a bare key: a property of the key itself, the same on every replica."""
    return DERIVED_PREFIX + hashlib.sha256(key.encode()).hexdigest()[:DERIVED_HEX_DIGITS]


def _split(entry: str, where: str) -> tuple[str, str]:
    """``(name, key)`` of one entry: ``name=key`` (the first ``=`` separates) or a bare key."""
    name, sep, key = (part.strip() for part in entry.partition("="))
    if not sep:
        name, key = "", name
    if not key:
        raise KeyConfigError(f"{where}: the key is empty")
    if not sep:
        return derived_name(key), key
    if not TENANT_NAME.fullmatch(name):
        raise KeyConfigError(f"{where}: a tenant name is 1-64 characters of [A-Za-z0-9._:-]")
    if name.startswith(DERIVED_PREFIX):  # else a name could claim a bare key's tenant
        raise KeyConfigError(f"{where}: names starting with {DERIVED_PREFIX!r} are for bare keys")
    return name, key


def read_key_file(path: Path) -> list[tuple[str, str]]:
    """``(where, entry)`` for each key line of ``path``; blank lines and ``#`` lines skipped.

    Only whole lines are comments: a key may hold a ``#``.
    """
    try:
        text = path.read_text(encoding="utf-8-sig")  # a BOM is not part of the first key
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise KeyConfigError(f"CURVE_API_KEY_FILE {path}: cannot read it ({reason})") from None
    except UnicodeDecodeError:
        raise KeyConfigError(f"CURVE_API_KEY_FILE {path}: not UTF-8 text") from None
    entries = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if line and not line.startswith("#"):
            entries.append((f"CURVE_API_KEY_FILE {path} line {number}", line))
    if not entries:
        raise KeyConfigError(f"CURVE_API_KEY_FILE {path}: no keys in it")  # fail closed
    return entries


@dataclass(frozen=True)
class Tenants:
    """The configured keys' sha256 digests and their tenant names (empty: authentication off)."""

    keys: tuple[tuple[bytes, str], ...]

    @classmethod
    def parse(cls, entries: Sequence[str], where: Sequence[str] | None = None) -> Tenants:
        """Tenants of ``entries`` (``name=key`` or bare keys); ``where`` names each in errors.

        Raises:
            KeyConfigError: an empty key, a bad name, a key or a name given twice.
        """
        where = where if where is not None else [f"key {k + 1}" for k in range(len(entries))]
        keys: list[tuple[bytes, str]] = []
        key_at: dict[bytes, str] = {}
        name_at: dict[str, str] = {}
        for entry, here in zip(entries, where, strict=True):
            name, key = _split(entry, here)
            digest = _digest(key.encode())
            if digest in key_at:
                raise KeyConfigError(f"{here}: the same key as {key_at[digest]}")
            if name in name_at:
                raise KeyConfigError(f"{here}: the same tenant name as {name_at[name]}")
            key_at[digest], name_at[name] = here, here
            keys.append((digest, name))
        return cls(tuple(keys))

    @classmethod
    def from_settings(cls, settings: Settings) -> Tenants:
        """``CURVE_API_KEYS`` then the lines of ``CURVE_API_KEY_FILE``, as one list."""
        sourced = [(f"CURVE_API_KEYS entry {k + 1}", e) for k, e in enumerate(settings.api_keys)]
        if settings.api_key_file is not None:
            sourced += read_key_file(settings.api_key_file)
        tenants = cls.parse([e for _, e in sourced], [w for w, _ in sourced])
        if tenants.enabled:  # a bare key's name is not logged: it is a piece of its digest
            shown = [n for n in tenants.names if not n.startswith(DERIVED_PREFIX)]
            if unnamed := len(tenants.keys) - len(shown):
                shown.append(f"{unnamed} unnamed")
            log.info("API keys on: %d tenants (%s)", len(tenants.keys), ", ".join(shown))
        return tenants

    @property
    def enabled(self) -> bool:
        return bool(self.keys)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for _, name in self.keys)

    def identify(self, token: bytes | None) -> str | None:
        """The tenant of ``token``, or ``None``; compares with every key (no early exit)."""
        if not self.enabled:
            return DEFAULT_TENANT
        if not token:
            return None
        given, found = _digest(token), None
        for digest, name in self.keys:
            if hmac.compare_digest(given, digest) and found is None:
                found = name
        return found


def protected_prefixes(settings: Settings) -> tuple[str, ...]:
    """The path prefixes that need a key (when keys are set).

    Docs are protected by default: with keys on, the service answers no one without a key but
    the probes, and the contract is ``openapi.yaml`` for whoever needs it without one (a browser
    cannot send the key to Swagger UI, hence the switch). ``/metrics`` is open by default: the
    scraper runs beside the service, holds no tenant's key, and the page has aggregate counts
    only, no session data; Prometheus can send a key (``authorization: credentials``) when it
    is turned on.
    """
    return (
        *PROTECTED_PREFIXES,
        *(DOCS_PREFIXES if settings.protect_docs else ()),
        *(METRICS_PREFIXES if settings.protect_metrics else ()),
    )


@dataclass(frozen=True)
class AccessPolicy:
    """Who may call what: the tenants' keys and the path prefixes that need one."""

    tenants: Tenants
    protected: tuple[str, ...] = PROTECTED_PREFIXES

    @classmethod
    def from_settings(cls, settings: Settings) -> AccessPolicy:
        """Read at app build time, so a bad key configuration stops start-up."""
        return cls(Tenants.from_settings(settings), protected_prefixes(settings))

    def needs_key(self, path: str) -> bool:
        return path.startswith(self.protected)

    def admit(self, scope: Scope) -> ASGIApp | None:
        """Set the request's tenant (``scope["state"]["tenant"]``), or return the answer that
        refuses it on a protected path: 401 without a valid key, 400 for two credentials."""
        path = scope.get("path", "")
        try:
            token = _token(scope)
        except AmbiguousCredentials as exc:
            if self.tenants.enabled and self.needs_key(path):
                return _ambiguous(path, str(exc))
            token = None  # no key is needed here: the credentials are not read at all
        tenant = self.tenants.identify(token)
        if tenant is None and self.needs_key(path):
            return _unauthorized(path, bool(token))
        scope.setdefault("state", {})["tenant"] = tenant
        return None


class AmbiguousCredentials(ValueError):
    """A request carries more than one credential: which one counts depends on who reads it."""


def _token(scope: Scope) -> bytes | None:
    """The key a request sent, as sent (bytes: a non-ASCII key compares as its UTF-8).

    Raises:
        AmbiguousCredentials: two ``X-API-Key``, two ``Authorization``, or ``X-API-Key`` with
            a Bearer ``Authorization`` (another scheme, for a proxy, is not a credential here).
    """
    keys = [v for n, v in scope.get("headers") or [] if n == b"x-api-key"]
    authorizations = [v for n, v in scope.get("headers") or [] if n == b"authorization"]
    if len(keys) > 1 or len(authorizations) > 1:
        raise AmbiguousCredentials("more than one X-API-Key or Authorization header")
    scheme, _, credentials = (authorizations[0] if authorizations else b"").partition(b" ")
    bearer = credentials.strip() if scheme.lower() == b"bearer" else None
    if keys and bearer is not None:
        raise AmbiguousCredentials("both X-API-Key and Authorization: Bearer")
    return keys[0].strip() if keys else bearer


def _unauthorized(path: str, sent: bool) -> ASGIApp:
    challenge = 'Bearer realm="curve"' + (', error="invalid_token"' if sent else "")
    detail = (
        "the API key is not valid"
        if sent
        else "send an API key as 'X-API-Key: <key>' or 'Authorization: Bearer <key>'"
    )
    return problem_response(UNAUTHORIZED, detail, path, headers={"WWW-Authenticate": challenge})


def _ambiguous(path: str, reason: str) -> ASGIApp:
    challenge = 'Bearer realm="curve", error="invalid_request"'
    detail = f"send one API key, in one header ({reason} given)"
    return problem_response(BAD_REQUEST, detail, path, headers={"WWW-Authenticate": challenge})
