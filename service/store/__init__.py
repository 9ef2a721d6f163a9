"""Session stores: the interface (:mod:`.base`), the in-process one and the Redis one."""

from __future__ import annotations

from collections.abc import Callable

from service.settings import Settings
from service.store.base import SessionState, SessionStore, StoreLimits
from service.store.memory import MemoryStore


def create_store(
    settings: Settings,
    *,
    namespace: str,
    window: int,
    on_evict: Callable[[str], None] | None = None,
    clock: Callable[[], float] | None = None,
) -> SessionStore:
    """The store that ``CURVE_SESSION_STORE`` names: ``memory``, a ``redis://`` URL (one Redis)
    or a ``redis+cluster://`` URL (a Redis Cluster).

    Args:
        settings (Settings): the store's limits, its URL and its replication ask.
        namespace (str): what a shared store's keys are prefixed with: the served checkpoint's
            weights sha256, so replicas of another checkpoint never read these sessions.
        window (int): T, the frames a session keeps (a shared store trims to it).
        on_evict (Callable[[str], None], optional): called with each eviction's reason (the
            in-process store's; Redis expires and evicts sessions itself).
        clock (Callable[[], float], optional): the store's clock (tests).
    """
    limits = StoreLimits.from_settings(settings)
    if settings.session_store == "memory":
        return MemoryStore(limits, on_evict=on_evict, clock=clock)
    from service.store.redis import RedisStore  # redis-py is imported only when it is used

    return RedisStore(
        settings.session_store,
        limits,
        namespace=namespace,
        window=window,
        clock=clock,
        replicas=settings.session_store_replicas,
        wait_ms=settings.session_store_wait_ms,
    )


__all__ = [
    "MemoryStore",
    "SessionState",
    "SessionStore",
    "StoreLimits",
    "create_store",
]
