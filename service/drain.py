"""The process's shutdown state, shared by the serve command, readiness, sessions and middleware.

On SIGTERM the serve command (:class:`service.server.DrainingServer`) calls :meth:`Drain.signal`
at once, from the signal handler: from then on readiness answers 503, a new session is refused
with 503 + ``Retry-After`` and every answer closes its connection (``Connection: close``, so
keep-alive clients reconnect, through a load balancer that routes elsewhere once it knows), while
the frames of existing sessions are still served.
When uvicorn starts its shutdown (on the event loop, within 0.1 s) it calls :meth:`Drain.begin`:
every request in flight, and any accepted later, must be answered by the drain deadline,
``CURVE_SHUTDOWN_GRACE_S`` after the signal. :class:`service.middleware.ServiceMiddleware` holds
each request's cut-off and answers 503 problem+json to one still unanswered then, before
uvicorn's own cut-off would send a text/plain 500.
"""

from __future__ import annotations

import asyncio
import logging
import time

log = logging.getLogger(__name__)


class Drain:
    """Whether the process is draining, and the deadline of the requests still in flight."""

    def __init__(self) -> None:
        self.draining = False
        self.deadline: float | None = None  # event-loop time; None until begin()
        self._signalled_at: float | None = None  # time.monotonic() of the signal
        self._cutoffs: set[asyncio.Timeout] = set()

    @property
    def in_flight(self) -> int:
        """Requests being handled whose answer has not started (what the drain waits for)."""
        return len(self._cutoffs)

    def since_signal(self) -> float:
        """Seconds since :meth:`signal` (0 before it)."""
        return 0.0 if self._signalled_at is None else time.monotonic() - self._signalled_at

    def signal(self) -> None:
        """Start draining now. Safe in a signal handler: it only sets plain attributes."""
        if not self.draining:
            self.draining, self._signalled_at = True, time.monotonic()

    def begin(self, grace_s: float) -> None:
        """Set the deadline, ``grace_s`` after the signal (after now if none came), and move
        every request's cut-off to it. Runs on the event loop."""
        self.signal()
        assert self._signalled_at is not None
        remaining = grace_s - (time.monotonic() - self._signalled_at)
        deadline = asyncio.get_running_loop().time() + max(0.0, remaining)
        if self.deadline is not None:
            deadline = min(deadline, self.deadline)
        self.deadline = deadline
        log.info(
            "draining: %d request(s) in flight, answered within %.1f s",
            self.in_flight,
            max(0.0, remaining),
        )
        for cutoff in self._cutoffs:
            cutoff.reschedule(deadline)

    def track(self, cutoff: asyncio.Timeout) -> None:
        """Hold a request's cut-off (an entered ``asyncio.timeout``) until its answer starts."""
        self._cutoffs.add(cutoff)

    def release(self, cutoff: asyncio.Timeout) -> None:
        """The request's answer started (or it ended): the drain no longer cuts it off.

        A response being written is never cut off halfway; uvicorn's own grace
        (``timeout_graceful_shutdown``, a little longer) bounds a client too slow to read it.
        """
        if cutoff in self._cutoffs:
            self._cutoffs.discard(cutoff)
            if not cutoff.expired():
                cutoff.reschedule(None)
