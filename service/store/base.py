"""The session store interface and its plain-data records.

A session is a rolling window of the last T frames a client posted. Each frame keeps what the
model computed for it (its graph embedding and kept edges), so a new frame is encoded alone and
only the temporal module re-runs over the window. Frames are :class:`~service.records.GraphFrame`
records, the same the model path produced; :mod:`service.store.codec` serialises them for a
store that keeps bytes.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from contextlib import AbstractAsyncContextManager
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from service.records import GraphFrame, History

if TYPE_CHECKING:
    from service.settings import Settings


@dataclass(frozen=True)
class FramePrediction:
    """What the service answered for one frame of a session (the viewer's risk over time)."""

    frame_index: int
    collision_probability: float
    uncertainty: float
    uncertain: bool


@dataclass(frozen=True)
class SessionState:
    """A session's window (oldest frame first) and its latest prediction.

    ``updated_at`` is the store clock's time of the last posted frame: idle TTL and
    least-recently-used eviction both count from it. ``predictions`` are the answers given for
    the frames the window holds, oldest first (a state stored before they were kept has none).
    """

    session_id: str
    frames: tuple[GraphFrame, ...]
    collision_probability: float
    uncertainty: float
    uncertain: bool
    created_at: float
    updated_at: float
    predictions: tuple[FramePrediction, ...] = ()

    @property
    def nbytes(self) -> int:
        """Bytes of the session's records (what a store's byte budget counts)."""
        return sum(f.nbytes for f in self.frames)

    @property
    def last_frame_index(self) -> int:
        return self.frames[-1].frame_index

    def history(self, capacity: int) -> History:
        """What the frames a new frame's window keeps (the last ``capacity - 1``) hand it."""
        kept = self.frames[max(0, len(self.frames) - (capacity - 1)) :] if capacity > 1 else ()
        return History.of(kept)

    def with_frame(
        self,
        frame: GraphFrame,
        capacity: int,
        *,
        probability: float,
        uncertainty: float,
        uncertain: bool,
        now: float,
    ) -> SessionState:
        """A new state with ``frame`` appended and the window cut to ``capacity`` frames."""
        frames = (*self.frames, frame)[-capacity:]
        answered = FramePrediction(frame.frame_index, probability, uncertainty, uncertain)
        return replace(
            self,
            frames=frames,
            collision_probability=probability,
            uncertainty=uncertainty,
            uncertain=uncertain,
            updated_at=now,
            predictions=(*self.predictions, answered)[-capacity:],
        )

    @classmethod
    def new(cls, session_id: str, now: float) -> SessionState:
        """An empty session (never stored empty: the first frame is added before ``put``)."""
        return cls(session_id, (), 0.0, 0.0, False, created_at=now, updated_at=now)


EvictionHook = Callable[[str], None]  # called with the reason: "ttl" or "capacity"


@dataclass(frozen=True)
class StoreLimits:
    """The limits every store is built with: one value, made from the settings once
    (:meth:`from_settings`) and handed whole to the store.

    Args:
        ttl_s (float): idle time after which a session expires (reason ``ttl``).
        max_sessions (int): the in-process store's capacity (a Redis store leaves capacity to
            Redis's ``maxmemory``: ``service/store/redis.py``).
        min_idle_s (float): a session posted to more recently is never evicted for capacity
            (default: 0.0).
        max_pending (int): requests of one process that may wait for one session; beyond, 429
            (default: 8).
        max_bytes (int, optional): the in-process store's budget of its sessions'
            ``SessionState.nbytes`` (default: None, no budget).
        max_sessions_per_tenant (int, optional): sessions, stored or being created, one tenant
            may hold; beyond, 429 ``tenant-quota`` (default: None, no quota).
        retry_after_s (int): ``Retry-After`` of the 429/503 refusals (default: 1).
        admission_s (float): how long a new session's first frame may take, its request's
            deadline; a shared store's admission whose session is still absent after that
            belongs to a request that died (default: 10.0).
    """

    ttl_s: float
    max_sessions: int
    min_idle_s: float = 0.0
    max_pending: int = 8
    max_bytes: int | None = None
    max_sessions_per_tenant: int | None = None
    retry_after_s: int = 1
    admission_s: float = 10.0

    def __post_init__(self) -> None:
        if self.ttl_s <= 0 or self.max_sessions < 1 or self.max_pending < 1:
            raise ValueError("ttl_s must be > 0, max_sessions and max_pending >= 1")
        if self.max_sessions_per_tenant is not None and self.max_sessions_per_tenant < 1:
            raise ValueError("max_sessions_per_tenant must be >= 1 (None: no quota)")
        if self.admission_s <= 0:
            raise ValueError("admission_s must be > 0")

    @classmethod
    def from_settings(cls, settings: Settings) -> StoreLimits:
        """The ``CURVE_*`` settings' limits (0 in a settings' budget or quota: none)."""
        return cls(
            ttl_s=settings.session_ttl_s,
            max_sessions=settings.max_sessions,
            min_idle_s=settings.session_min_idle_s,
            max_pending=settings.session_max_pending,
            max_bytes=settings.max_session_bytes or None,
            max_sessions_per_tenant=settings.tenant_max_sessions or None,
            retry_after_s=settings.retry_after_s,
            admission_s=settings.request_timeout_s,
        )


# A store key is ``<tenant>/<session_id>`` (:class:`TenantStore`); ``/`` is in neither alphabet.
TENANT_SEPARATOR = "/"


def tenant_of(key: str) -> str | None:
    """The tenant a store key belongs to (``None``: a key no tenant view made)."""
    tenant, sep, _ = key.partition(TENANT_SEPARATOR)
    return tenant if sep else None


class SessionStore(abc.ABC):
    """Where sessions live between requests. Every method is async (a network store's are).

    Contract:
        - :meth:`lock` serialises requests to one session (held across read, inference and
          write); it raises :class:`service.errors.SessionBusy` when too many wait already.
        - :meth:`get` never returns a session idle for longer than the TTL (it is evicted,
          reason ``ttl``).
        - :meth:`reserve` admits a session that does not exist yet and holds its slot until
          :meth:`put` (or :meth:`release`); it changes nothing when the session exists. A store
          that counts its capacity itself (the in-process one) evicts the least recently used
          idle session (reason ``capacity``) or raises
          :class:`service.errors.SessionCapacityExceeded`; a session idle for less than
          ``min_idle_s``, or whose lock is held, is never evicted, and the TTL spares a locked
          session. A Redis store leaves capacity to Redis (``maxmemory``, ``volatile-lru``).
        - A store with a per-tenant quota counts a tenant's stored and reserved sessions
          (:func:`tenant_of` their keys); :meth:`reserve` raises
          :class:`service.errors.TenantQuotaExceeded` for a tenant at its quota before it
          evicts anything, so a tenant at quota never pushes out another tenant's session.
          The check and the admission are one atomic step.
        - :meth:`put` stores a state whole (a session is never half-written); a state from
          :meth:`get_window` is the stored window plus one frame, and only that frame is
          written.
    """

    @abc.abstractmethod
    def lock(self, session_id: str) -> AbstractAsyncContextManager[None]: ...

    @abc.abstractmethod
    async def get(self, session_id: str) -> SessionState | None: ...

    async def get_window(self, session_id: str) -> SessionState | None:
        """What a new frame of the session needs: the window's embeddings, its frames'
        ``frame_index`` and the latest prediction (what :meth:`SessionState.history`,
        :meth:`SessionState.with_frame` and :meth:`put` read). A store that keeps bytes may
        leave the frames' graphs out (empty ``nodes`` and ``edges``, no timestamp or image size)
        and the window's ``predictions`` too; :meth:`put` of the state it gives writes its last
        frame only. This store's own reads cost nothing, so it gives :meth:`get`'s state."""
        return await self.get(session_id)

    @abc.abstractmethod
    async def put(self, state: SessionState) -> None: ...

    @abc.abstractmethod
    async def delete(self, session_id: str) -> bool:
        """Remove a session; whether it existed."""

    @abc.abstractmethod
    async def reserve(self, session_id: str) -> None: ...

    @abc.abstractmethod
    async def release(self, session_id: str) -> None:
        """Give back a reservation whose session was never stored (its first frame failed)."""

    @abc.abstractmethod
    async def count(self) -> int: ...

    @abc.abstractmethod
    async def tenant_count(self, tenant: str) -> int:
        """Sessions ``tenant`` holds, stored or reserved (what its quota counts)."""

    @abc.abstractmethod
    async def recent(self, prefix: str, limit: int) -> list[tuple[str, float]]:
        """``(key, updated_at)`` of the live sessions whose key starts with ``prefix``, most
        recently posted first, at most ``limit`` of them."""

    @abc.abstractmethod
    async def sweep(self) -> int:
        """Evict every session idle past the TTL; how many were evicted."""

    @abc.abstractmethod
    async def ping(self) -> bool:
        """Whether the store is reachable (readiness)."""

    @abc.abstractmethod
    def now(self) -> float:
        """The store's clock (monotonic seconds; injected in tests)."""

    async def close(self) -> None:  # noqa: B027 - optional hook, nothing to release by default
        """Release connections (nothing to do for the in-process store)."""


class TenantStore(SessionStore):
    """One tenant's view of a store: its session ids live as ``<tenant>/<session_id>``.

    ``/`` is outside the session-id alphabet, so two tenants' ids can never meet; the states this
    view returns carry the client's own id. Every route reaches sessions through such a view
    (``service.deps.get_store``), so no code path can touch another tenant's session.
    """

    def __init__(self, store: SessionStore, tenant: str) -> None:
        self.store, self.tenant = store, tenant

    def _key(self, session_id: str) -> str:
        return f"{self.tenant}{TENANT_SEPARATOR}{session_id}"

    def lock(self, session_id: str) -> AbstractAsyncContextManager[None]:
        return self.store.lock(self._key(session_id))

    async def get(self, session_id: str) -> SessionState | None:
        state = await self.store.get(self._key(session_id))
        return None if state is None else replace(state, session_id=session_id)

    async def get_window(self, session_id: str) -> SessionState | None:
        state = await self.store.get_window(self._key(session_id))
        return None if state is None else replace(state, session_id=session_id)

    async def put(self, state: SessionState) -> None:
        await self.store.put(replace(state, session_id=self._key(state.session_id)))

    async def delete(self, session_id: str) -> bool:
        return await self.store.delete(self._key(session_id))

    async def reserve(self, session_id: str) -> None:
        await self.store.reserve(self._key(session_id))

    async def release(self, session_id: str) -> None:
        await self.store.release(self._key(session_id))

    async def count(self) -> int:
        return await self.store.count()  # the store's capacity is shared by its tenants

    async def tenant_count(self, tenant: str) -> int:
        return await self.store.tenant_count(tenant)

    async def recent(self, prefix: str, limit: int) -> list[tuple[str, float]]:
        """This tenant's sessions only, by their client's ids."""
        found = await self.store.recent(self._key(prefix), limit)
        start = len(self._key(""))  # ``<tenant>/``
        return [(key[start:], updated) for key, updated in found]

    async def sweep(self) -> int:
        return await self.store.sweep()

    async def ping(self) -> bool:
        return await self.store.ping()

    def now(self) -> float:
        return self.store.now()
