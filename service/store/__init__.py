"""Session stores: the interface (:mod:`.base`) and the in-process implementation."""

from __future__ import annotations

from collections.abc import Callable

from service.settings import Settings
from service.store.base import SessionState, SessionStore
from service.store.memory import MemoryStore


def create_store(
    settings: Settings,
    *,
    on_evict: Callable[[str], None] | None = None,
    clock: Callable[[], float] | None = None,
) -> SessionStore:
    """The store that ``CURVE_SESSION_STORE`` names (``memory`` for now)."""
    if settings.session_store != "memory":
        raise ValueError(
            f"CURVE_SESSION_STORE={settings.session_store!r}: only the in-process 'memory' store "
            "is implemented in this version"
        )
    return MemoryStore(
        ttl_s=settings.session_ttl_s,
        max_sessions=settings.max_sessions,
        min_idle_s=settings.session_min_idle_s,
        max_pending=settings.session_max_pending,
        max_bytes=settings.max_session_bytes or None,
        max_sessions_per_tenant=settings.tenant_max_sessions or None,
        retry_after_s=settings.retry_after_s,
        on_evict=on_evict,
        clock=clock,
    )


__all__ = [
    "MemoryStore",
    "SessionState",
    "SessionStore",
    "create_store",
]
