"""Per-session locks of one process, with a bound on the requests waiting for each session."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass, field

from service.errors import SessionBusy


@dataclass
class _Entry:
    lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    users: int = 0  # the holder plus the waiters
    holder: asyncio.Task[object] | None = None


class SessionLocks:
    """One ``asyncio.Lock`` per session id, created on first use and dropped with its last user.

    More than ``max_pending`` requests already holding or waiting for a session: the next gets
    :class:`~service.errors.SessionBusy` (429) rather than queueing without bound.
    """

    def __init__(self, max_pending: int, retry_after_s: int) -> None:
        self.max_pending, self.retry_after_s = max_pending, retry_after_s
        self._entries: dict[str, _Entry] = {}

    @asynccontextmanager
    async def hold(self, session_id: str) -> AsyncIterator[None]:
        entry = self._entries.setdefault(session_id, _Entry())
        if entry.users > self.max_pending:
            raise SessionBusy(
                f"session {session_id!r} already has {entry.users} requests in flight",
                retry_after_s=self.retry_after_s,
            )
        entry.users += 1
        try:
            async with entry.lock:
                entry.holder = asyncio.current_task()
                try:
                    yield
                finally:
                    entry.holder = None
        finally:
            entry.users -= 1
            if entry.users == 0:
                del self._entries[session_id]

    def __len__(self) -> int:
        """Sessions with a lock entry (held or waited for)."""
        return len(self._entries)

    def holder(self, session_id: str) -> asyncio.Task[object] | None:
        """The task holding ``session_id``'s lock, if any."""
        entry = self._entries.get(session_id)
        return entry.holder if entry is not None else None

    def users(self, session_id: str) -> int:
        """Requests holding or waiting for ``session_id``'s lock."""
        entry = self._entries.get(session_id)
        return entry.users if entry is not None else 0

    def in_use(self, session_id: str) -> bool:
        """Whether a request holds or waits for ``session_id``."""
        return self.users(session_id) > 0
