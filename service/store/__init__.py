"""Session stores: the interface (:mod:`.base`), the in-process one and the Redis one."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from curve_core.checkpoint import read_checkpoint_json
from service.settings import Settings
from service.store.base import SessionState, SessionStore
from service.store.memory import MemoryStore


def create_store(
    settings: Settings,
    *,
    on_evict: Callable[[str], None] | None = None,
    clock: Callable[[], float] | None = None,
) -> SessionStore:
    """The store that ``CURVE_SESSION_STORE`` names: ``memory`` or a ``redis://`` URL."""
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

    # Namespaced by the checkpoint's sha256 (the hash beside the weights, verified by the
    # engine's load before the store is built).
    document = read_checkpoint_json(settings.checkpoint)
    return RedisStore(
        settings.session_store,
        namespace=str(document["sha256"]).lower(),
        window=int(document["config"]["window"]),
        **limits,
    )


__all__ = [
    "MemoryStore",
    "SessionState",
    "SessionStore",
    "create_store",
]
