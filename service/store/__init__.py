"""Session stores: the interface (:mod:`.base`), the in-process one and the Redis one."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from service.settings import Settings
from service.store.base import SessionState, SessionStore
from service.store.memory import MemoryStore


def create_store(
    settings: Settings,
    *,
    namespace: str,
    window: int,
    on_evict: Callable[[str], None] | None = None,
    clock: Callable[[], float] | None = None,
) -> SessionStore:
    """The store that ``CURVE_SESSION_STORE`` names: ``memory`` or a ``redis://`` URL.

    Args:
        settings (Settings): the store's limits and its URL.
        namespace (str): what a shared store's keys are prefixed with: the served checkpoint's
            weights sha256, so replicas of another checkpoint never read these sessions.
        window (int): T, the frames a session keeps (a shared store trims to it).
        on_evict (Callable[[str], None], optional): called with each eviction's reason.
        clock (Callable[[], float], optional): the store's clock (tests).
    """
    limits: dict[str, Any] = dict(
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
    if settings.session_store == "memory":
        return MemoryStore(**limits)
    from service.store.redis import RedisStore  # redis-py is imported only when it is used

    return RedisStore(settings.session_store, namespace=namespace, window=window, **limits)


__all__ = [
    "MemoryStore",
    "SessionState",
    "SessionStore",
    "create_store",
]
