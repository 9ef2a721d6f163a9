"""When to retry a refused request, and how long to wait first."""

from __future__ import annotations

import random
from dataclasses import dataclass


@dataclass(frozen=True)
class RetryPolicy:
    """Retries of the answers that say "later": 429 and 503 (``Retry-After``).

    The wait before retry ``n`` (1 for the first) is the server's ``Retry-After``, never less,
    plus a random share (jitter) of an exponential backoff, ``backoff_s * 2 ** (n - 1)`` capped
    at ``max_backoff_s``: clients refused together do not all come back at the same instant.
    A ``Retry-After`` longer than ``max_retry_after_s`` is not waited for: the error is raised.
    Failed connections are retried by httpx's transport (``connect_retries`` of the client).
    """

    attempts: int = 5  # tries in all, the first included; 1: never retry
    backoff_s: float = 0.1
    max_backoff_s: float = 5.0
    max_retry_after_s: float = 30.0
    statuses: frozenset[int] = frozenset({429, 503})

    def __post_init__(self) -> None:
        if self.attempts < 1 or self.backoff_s < 0 or self.max_backoff_s < 0:
            raise ValueError("attempts must be >= 1, backoff_s and max_backoff_s >= 0")

    def delay_s(self, retry: int, retry_after_s: float | None, rng: random.Random) -> float:
        """Seconds to wait before retry number ``retry`` (1-based)."""
        spread = min(self.max_backoff_s, self.backoff_s * 2 ** (retry - 1))
        return (retry_after_s or 0.0) + rng.uniform(0.0, spread)


NO_RETRIES = RetryPolicy(attempts=1)
