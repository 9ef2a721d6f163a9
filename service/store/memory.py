"""The in-process session store: a dict in LRU order, idle TTL, capacity and per-session locks."""

from __future__ import annotations

import asyncio
import logging
import time
from collections import Counter, OrderedDict
from collections.abc import Callable
from contextlib import AbstractAsyncContextManager

from service.errors import SessionCapacityExceeded, TenantQuotaExceeded
from service.store.base import EvictionHook, SessionState, SessionStore, StoreLimits, tenant_of
from service.store.locks import SessionLocks

log = logging.getLogger(__name__)


class MemoryStore(SessionStore):
    """Sessions of one process, in least-recently-posted-first order.

    Args:
        limits (StoreLimits): TTL, capacity (``max_sessions``; a new session evicts the least
            recently used one, reason ``capacity``, idle for ``min_idle_s`` and not locked),
            the byte budget (``max_bytes``: over it, least recently used idle sessions are
            evicted), the per-session pending bound, the tenant quota (sessions, stored or
            reserved, of one tenant's keys ``<tenant>/<id>``; one beyond is refused with
            :class:`~service.errors.TenantQuotaExceeded` before any eviction) and
            ``Retry-After``.
        on_evict (Callable[[str], None], optional): called with the reason of each eviction.
        clock (Callable[[], float], optional): monotonic seconds (default: ``time.monotonic``).
    """

    def __init__(
        self,
        limits: StoreLimits,
        *,
        on_evict: EvictionHook | None = None,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.limits = limits
        self.ttl_s, self.max_sessions, self.min_idle_s = (
            limits.ttl_s, limits.max_sessions, limits.min_idle_s
        )  # fmt: skip
        self.max_pending, self.retry_after_s = limits.max_pending, limits.retry_after_s
        self.max_bytes, self.max_sessions_per_tenant = (
            limits.max_bytes, limits.max_sessions_per_tenant
        )  # fmt: skip
        self.nbytes = 0  # sum of the stored states' ``nbytes``
        self._on_evict = on_evict or (lambda reason: None)
        self._clock = clock or time.monotonic
        self._sessions: OrderedDict[str, SessionState] = OrderedDict()
        self._locks = SessionLocks(limits.max_pending, limits.retry_after_s)
        # Admitted new sessions whose first frame is still being computed: they hold a slot,
        # so concurrent new sessions cannot all pass admission and then push live ones out.
        self._reserved: set[str] = set()
        # Sessions stored or reserved, by tenant (the two sets never share a key).
        self._per_tenant: Counter[str] = Counter()

    def now(self) -> float:
        return self._clock()

    def lock(self, session_id: str) -> AbstractAsyncContextManager[None]:
        return self._locks.hold(session_id)

    def _lock_is_mine(self, session_id: str) -> bool:
        return self._locks.holder(session_id) is asyncio.current_task()

    def _locked(self, session_id: str) -> bool:
        return self._locks.in_use(session_id)

    def _expired(self, state: SessionState, now: float) -> bool:
        return now - state.updated_at > self.ttl_s

    def _count(self, key: str, delta: int) -> None:
        """Track a key entering (+1) or leaving (-1) the sessions stored or reserved."""
        tenant = tenant_of(key)
        if tenant is not None:
            self._per_tenant[tenant] += delta
            if self._per_tenant[tenant] <= 0:
                del self._per_tenant[tenant]

    async def tenant_count(self, tenant: str) -> int:
        return self._per_tenant[tenant]

    def _evict(self, session_id: str, reason: str) -> None:
        self.nbytes -= self._sessions.pop(session_id).nbytes
        self._count(session_id, -1)
        log.info("evicted session %r (%s)", session_id, reason)
        self._on_evict(reason)

    def _evictable(self, session_id: str, state: SessionState, now: float) -> bool:
        """Idle for ``min_idle_s`` and not in use: a session capacity may push out."""
        return now - state.updated_at >= self.min_idle_s and not self._locked(session_id)

    async def get(self, session_id: str) -> SessionState | None:
        state = self._sessions.get(session_id)
        # A session whose lock is held is in use (a POST is computing its next frame): alive.
        if state is not None and self._expired(state, self.now()):
            if self._locked(session_id) and not self._lock_is_mine(session_id):
                return state
            self._evict(session_id, "ttl")
            return None
        return state

    def _over_budget(self, adding: bool = False) -> bool:
        """Over capacity (or, ``adding`` a session, at it): by count or by bytes."""
        if len(self._sessions) + len(self._reserved) + adding > self.max_sessions:
            return True
        if self.max_bytes is None:
            return False
        return self.nbytes >= self.max_bytes if adding else self.nbytes > self.max_bytes

    async def put(self, state: SessionState) -> None:
        previous = self._sessions.get(state.session_id)
        if state.session_id in self._reserved:
            self._reserved.discard(state.session_id)  # the reserved slot becomes the session
        elif previous is None:
            self._count(state.session_id, +1)
        self.nbytes += state.nbytes - (previous.nbytes if previous is not None else 0)
        self._sessions[state.session_id] = state
        self._sessions.move_to_end(state.session_id)
        # A session grows past the byte budget: push out idle ones, never live or locked ones.
        now = self.now()
        while self._over_budget():
            victim = next(
                (k for k, v in self._sessions.items()
                 if k != state.session_id and self._evictable(k, v, now)),
                None,
            )  # fmt: skip
            if victim is None:
                break
            self._evict(victim, "capacity")

    async def release(self, session_id: str) -> None:
        if session_id in self._reserved:
            self._reserved.discard(session_id)
            self._count(session_id, -1)

    async def delete(self, session_id: str) -> bool:
        state = self._sessions.pop(session_id, None)
        if state is not None:
            self.nbytes -= state.nbytes
            self._count(session_id, -1)
        return state is not None

    def _admit(self, session_id: str) -> None:
        if session_id not in self._reserved:
            self._reserved.add(session_id)
            self._count(session_id, +1)

    def _check_quota(self, session_id: str) -> None:
        """Refuse a new session of a tenant at its quota (before anything is evicted)."""
        tenant, quota = tenant_of(session_id), self.max_sessions_per_tenant
        if quota is None or tenant is None or session_id in self._reserved:
            return
        if self._per_tenant[tenant] >= quota:
            raise TenantQuotaExceeded(
                f"this tenant already holds its {quota} sessions (CURVE_TENANT_MAX_SESSIONS); "
                "delete one or let one expire, then retry",
                retry_after_s=self.retry_after_s,
            )

    async def reserve(self, session_id: str) -> None:
        if session_id in self._sessions:
            return
        await self.sweep()
        # From here to the admission nothing awaits: no other request can pass the quota or
        # the capacity check in between, so concurrent new sessions cannot overshoot either.
        self._check_quota(session_id)
        if not self._over_budget(adding=True):
            self._admit(session_id)
            return
        now = self.now()
        for candidate, state in self._sessions.items():  # least recently posted first
            if now - state.updated_at < self.min_idle_s:
                break  # every later session is even more recent
            if not self._locked(candidate):
                self._evict(candidate, "capacity")
                self._admit(session_id)
                return
        raise SessionCapacityExceeded(
            f"all {self.max_sessions} sessions are active; retry later or delete a session",
            retry_after_s=self.retry_after_s,
        )

    async def count(self) -> int:
        return len(self._sessions)

    async def recent(self, prefix: str, limit: int) -> list[tuple[str, float]]:
        now, found = self.now(), []
        for key in reversed(self._sessions):  # most recently posted first
            if len(found) == limit:
                break
            state = self._sessions[key]
            if key.startswith(prefix) and not self._expired(state, now):
                found.append((key, state.updated_at))
        return found

    async def sweep(self) -> int:
        now = self.now()
        expired = []
        for session_id, state in self._sessions.items():  # least recently posted first
            if not self._expired(state, now):
                break
            if not self._locked(session_id):  # a locked one is being posted to: alive
                expired.append(session_id)
        for session_id in expired:
            self._evict(session_id, "ttl")
        return len(expired)

    async def ping(self) -> bool:
        return True
