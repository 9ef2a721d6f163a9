"""The Redis session store: sessions shared by every worker of every replica.

Layout (every key starts with ``curve:{<checkpoint sha256>}:v<record format>:``
(:func:`key_prefix`), one hash tag, so a Redis Cluster keeps a deployment's keys, and the scripts
that touch several of them, in one slot):

- ``f:<key>``: the session's frames, a list oldest first, one binary record a frame
  (:mod:`service.store.codec`), trimmed to T by the append script (``RPUSH``/``LTRIM``);
- ``m:<key>``: a hash of the latest prediction, ``created_at``, ``updated_at``, ``last`` (the
  last accepted ``frame_index``) and ``predictions`` (the answers for the window's frames, JSON);
- ``lru``: a sorted set of the stored sessions by ``updated_at`` (least recently posted first),
  the shared LRU that capacity eviction reads; ``res``: the admitted new sessions whose first frame
  is being computed, by admission time; ``ten``: stored plus reserved sessions by tenant (the
  quota); ``bytes`` and ``total``: each session's ``SessionState.nbytes`` and their sum (the
  byte budget).

Why the checkpoint's sha256 is in every key: the frames hold the embeddings the model computed;
a replica started on other weights sees other keys, so it never feeds a stale embedding to its
temporal module (the old sessions age out by their TTL).

Times are wall-clock seconds (``time.time``): monotonic clocks do not compare across machines.
Idle TTL is ``PEXPIRE`` on the session's two keys, refreshed by every append; the ``lru`` entry of
an expired session is removed by the next :meth:`RedisStore.sweep`, :meth:`RedisStore.get` or
admission, which returns it so the eviction is counted once (reason ``ttl``), as the in-process
store counts it.

Locking. The interface's :meth:`RedisStore.lock` is a per-process ``asyncio.Lock`` (with the
per-process pending limit, 429 ``session-busy``); it costs no round trip. Across processes no lock
is taken: the append script is the one atomic step that matters. It refuses a ``frame_index``
not above the stored ``last`` (409 ``frame-out-of-order``), so a frame raced to several workers is
accepted once and the others get 409, as with the in-process lock, without a lease to renew or
a fencing token to carry (the stored ``last`` is the fence). What no lock means: two different
frames of one session posted at once to two processes are both accepted when they arrive in
order (the later one's prediction then did not see the earlier one's frame); a client posts a
session's frames one after another, so this needs a misbehaving client, and changes no order.
A session being computed in another process is spared from capacity eviction by ``min_idle_s``
only (a local lock cannot be seen from there); if it is evicted meanwhile, the append finds it
gone and the whole window is written again (a second round trip, that rare case only); the
same holds for a session the TTL sweep removed while its frame was computing.

Round trips per frame: one script for :meth:`get` and one for :meth:`put` (the append); a new
session's first frame adds one for :meth:`reserve`. Scripts run by ``EVALSHA`` (``SCRIPT LOAD``
once per script after a Redis restart).

Faults. Any Redis error (unreachable, a timeout, a refused command, ``LOADING`` while a restarted
server reads its append-only file) is raised as :class:`service.errors.StoreUnavailable`: 503
with ``Retry-After``, never a 500; :meth:`ping` is false meanwhile, so ``/health/ready`` is 503
(liveness is untouched: a restart of the service would not help). The socket timeout
(``socket_timeout_s``, connect and command) bounds a hung or partitioned Redis: 503 within it,
not at the request deadline. Nothing is retried: a resent append whose first reply was lost
would answer 409 for a frame that was applied. Recovery needs no restart of the service:

- redis-py checks each pooled connection as it hands it out, before anything is sent on it; one
  that the stopped Redis closed is reopened there, so no command is ever resent, and the first
  request after Redis returns is served;
- a restarted Redis has an empty script cache: the first ``EVALSHA`` of each script answers
  ``NOSCRIPT`` (which means it did not run) and redis-py's ``Script`` loads it and runs it once;
  safe for the append too, because nothing ran the first time.

What a 503 says. From :meth:`get`, :meth:`reserve`, :meth:`delete`: nothing was changed. From
the append, the outcome is unknown: Redis may have run the script and died, or been cut off,
before its reply arrived; the problem's ``detail`` says so. The client retries the same frame and
gets 200 (it had not been stored) or 409 ``frame-out-of-order`` whose ``last_frame_index`` is
that very frame (it had: the 409 is the acknowledgement the 503 lost). That an acknowledged
frame survives a Redis restart is Redis's persistence: with ``appendonly yes`` and ``appendfsync
always`` a write is on disk before its reply is sent, so even a killed Redis comes back with every
acknowledged frame (``tests/service/test_redis_faults.py``); ``everysec`` can lose the last second
or two of them at a crash; without persistence a restart loses every session (a client's next
frame then starts a new one).
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from collections.abc import Awaitable, Callable
from contextlib import AbstractAsyncContextManager
from typing import Any, TypeVar

import redis.asyncio as aioredis
from redis.asyncio.retry import Retry
from redis.backoff import NoBackoff
from redis.exceptions import RedisError

from service.errors import (
    FrameOutOfOrder,
    SessionCapacityExceeded,
    StoreUnavailable,
    TenantQuotaExceeded,
)
from service.store.base import (
    EvictionHook,
    FramePrediction,
    SessionState,
    SessionStore,
    check_limits,
)
from service.store.codec import FORMAT_VERSION, CodecError, frame_from_bytes, frame_to_bytes
from service.store.locks import SessionLocks

log = logging.getLogger(__name__)
T = TypeVar("T")

# Shared by the scripts: ARGV[1] is the key prefix. ``evict`` removes one session wholly and
# returns 1 when it was still listed (so each eviction is counted by exactly one caller).
_LUA_COMMON = """
local P = ARGV[1]
local function tenant(m)
  local at = string.find(m, '/', 1, true)
  if at then return string.sub(m, 1, at - 1) end
  return nil
end
local function tenant_add(m, delta)
  local t = tenant(m)
  if t then
    if redis.call('HINCRBY', P .. 'ten', t, delta) <= 0 then redis.call('HDEL', P .. 'ten', t) end
  end
end
local function evict(m)
  redis.call('DEL', P .. 'f:' .. m, P .. 'm:' .. m)
  local listed = redis.call('ZREM', P .. 'lru', m)
  local b = tonumber(redis.call('HGET', P .. 'bytes', m) or '0')
  redis.call('HDEL', P .. 'bytes', m)
  if b ~= 0 then redis.call('DECRBY', P .. 'total', b) end
  if listed == 1 then tenant_add(m, -1) end
  return listed
end
local function sweep(now, ttl)
  local n = 0
  for _, m in ipairs(redis.call('ZRANGEBYSCORE', P .. 'lru', '-inf', '(' .. (now - ttl))) do
    n = n + evict(m)
  end
  -- a reservation older than the TTL belongs to a request that died with its process
  for _, m in ipairs(redis.call('ZRANGEBYSCORE', P .. 'res', '-inf', '(' .. (now - ttl))) do
    if redis.call('ZREM', P .. 'res', m) == 1 then tenant_add(m, -1) end
  end
  return n
end
local function over(adding, max_sessions, max_bytes)
  local n = redis.call('ZCARD', P .. 'lru') + redis.call('ZCARD', P .. 'res') + adding
  if n > max_sessions then return true end
  if max_bytes <= 0 then return false end
  local total = tonumber(redis.call('GET', P .. 'total') or '0')
  if adding == 1 then return total >= max_bytes end
  return total > max_bytes
end
local function victim(now, min_idle, except)
  local c = redis.call('ZRANGEBYSCORE', P .. 'lru', '-inf', now - min_idle, 'LIMIT', 0, 2)
  for _, m in ipairs(c) do if m ~= except then return m end end
  return nil
end
"""

# ARGV: prefix, key, now, ttl, spare (1: the caller's process holds another request's lock).
# -> {0} absent, {1} absent and evicted for TTL, {2, meta..., frames...} found.
_GET = (
    _LUA_COMMON
    + """
local m, now, ttl = ARGV[2], tonumber(ARGV[3]), tonumber(ARGV[4])
local meta = redis.call('HGETALL', P .. 'm:' .. m)
if #meta == 0 then
  if redis.call('ZSCORE', P .. 'lru', m) then return {evict(m)} end  -- expired by PEXPIRE
  return {0}
end
local updated = tonumber(redis.call('HGET', P .. 'm:' .. m, 'updated_at'))
if now - updated > ttl and ARGV[5] == '0' then return {evict(m)} end
local out = {2, #meta}
for _, v in ipairs(meta) do out[#out + 1] = v end
for _, v in ipairs(redis.call('LRANGE', P .. 'f:' .. m, 0, -1)) do out[#out + 1] = v end
return out
"""
)

# ARGV: prefix, key, now, ttl_ms, T, frame_index, window_frames, nbytes, max_sessions,
#       max_bytes, min_idle, probability, uncertainty, uncertain, created_at, updated_at,
#       predictions (JSON: the window's answers), frames... (the new frame only, or the whole
#       window when the session vanished).
# -> {'ok', capacity_evictions} | {'order', last} | {'missing'}.
#
# frame_index stays the decimal text Python sent, stored as it is in ``last``: a Lua number is a
# double, exact only up to 2^53, and indices go up to 2^63 - 1. Canonical digits (no sign, no
# leading zero) order by their length, then by two parts of at most 10 digits, each exact.
_APPEND = (
    _LUA_COMMON
    + """
local function after(a, b)
  if #a ~= #b then return #a > #b end
  local cut = #a - 9
  if cut <= 0 then return tonumber(a) > tonumber(b) end
  local high_a, high_b = tonumber(string.sub(a, 1, cut)), tonumber(string.sub(b, 1, cut))
  if high_a ~= high_b then return high_a > high_b end
  return tonumber(string.sub(a, cut + 1)) > tonumber(string.sub(b, cut + 1))
end
local m, now, ttl_ms, T = ARGV[2], tonumber(ARGV[3]), tonumber(ARGV[4]), tonumber(ARGV[5])
local index, window, nbytes = ARGV[6], tonumber(ARGV[7]), tonumber(ARGV[8])
local max_sessions, max_bytes, min_idle = tonumber(ARGV[9]), tonumber(ARGV[10]), tonumber(ARGV[11])
local fk, mk = P .. 'f:' .. m, P .. 'm:' .. m
local sent = #ARGV - 17
local last = redis.call('HGET', mk, 'last')
if last and not after(index, last) then
  if redis.call('ZREM', P .. 'res', m) == 1 then tenant_add(m, -1) end
  return {'order', last}
end
if not last then
  if window > sent then return {'missing'} end
  redis.call('DEL', fk)
  if redis.call('ZREM', P .. 'res', m) == 0 and not redis.call('ZSCORE', P .. 'lru', m) then
    tenant_add(m, 1)
  end
end
for k = 18, #ARGV do redis.call('RPUSH', fk, ARGV[k]) end
redis.call('LTRIM', fk, -T, -1)
redis.call('HSET', mk, 'probability', ARGV[12], 'uncertainty', ARGV[13], 'uncertain', ARGV[14],
  'created_at', ARGV[15], 'updated_at', ARGV[16], 'last', index, 'predictions', ARGV[17])
redis.call('PEXPIRE', fk, ttl_ms)
redis.call('PEXPIRE', mk, ttl_ms)
redis.call('ZADD', P .. 'lru', ARGV[16], m)
local before = tonumber(redis.call('HGET', P .. 'bytes', m) or '0')
redis.call('HSET', P .. 'bytes', m, nbytes)
redis.call('INCRBY', P .. 'total', nbytes - before)
local evicted = 0
while over(0, max_sessions, max_bytes) do
  local v = victim(now, min_idle, m)
  if not v then break end
  evicted = evicted + evict(v)
end
return {'ok', evicted}
"""
)

# ARGV: prefix, key, now, ttl, max_sessions, max_bytes, min_idle, quota (0: none).
# -> {'ok', ttl_evictions, capacity_evictions} | {'quota', ttl} | {'capacity', ttl}.
_RESERVE = (
    _LUA_COMMON
    + """
local m, now, ttl = ARGV[2], tonumber(ARGV[3]), tonumber(ARGV[4])
local max_sessions, max_bytes, min_idle = tonumber(ARGV[5]), tonumber(ARGV[6]), tonumber(ARGV[7])
local quota = tonumber(ARGV[8])
if redis.call('EXISTS', P .. 'm:' .. m) == 1 then return {'ok', 0, 0} end
local expired = sweep(now, ttl)
if redis.call('ZSCORE', P .. 'res', m) then return {'ok', expired, 0} end
local t = tenant(m)
if quota > 0 and t and tonumber(redis.call('HGET', P .. 'ten', t) or '0') >= quota then
  return {'quota', expired}
end
local evicted = 0
if over(1, max_sessions, max_bytes) then
  local v = victim(now, min_idle, m)
  if not v then return {'capacity', expired} end
  evicted = evict(v)
end
redis.call('ZADD', P .. 'res', now, m)
tenant_add(m, 1)
return {'ok', expired, evicted}
"""
)

_RELEASE = (
    _LUA_COMMON
    + """
if redis.call('ZREM', P .. 'res', ARGV[2]) == 1 then tenant_add(ARGV[2], -1) end
return 0
"""
)

_DELETE = (
    _LUA_COMMON
    + """
local existed = redis.call('EXISTS', P .. 'm:' .. ARGV[2])
evict(ARGV[2])
return existed
"""
)

_SWEEP = _LUA_COMMON + "return sweep(tonumber(ARGV[2]), tonumber(ARGV[3]))\n"


_UNAVAILABLE = "the session store is unavailable; retry later (stateless /v1/predict is served)"
# The append is the one command whose failure leaves its outcome unknown (see the docstring).
_APPEND_UNKNOWN = (
    "the session store is unavailable and the frame may or may not have been stored; retry the "
    "same frame later: a 409 whose last_frame_index is this frame_index means it was"
)


def key_prefix(namespace: str) -> str:
    """Every key's start: the namespace (the checkpoint's sha256) as the one hash tag, then the
    record format, so a replica of another format never reads these records."""
    return f"curve:{{{namespace}}}:v{FORMAT_VERSION}:"


def _text(value: bytes | str) -> str:
    return value.decode() if isinstance(value, bytes) else value


def _predictions_text(predictions: tuple[FramePrediction, ...]) -> str:
    """The window's answers as compact JSON rows ``[frame_index, p, u, uncertain]``."""
    rows = [[p.frame_index, p.collision_probability, p.uncertainty, int(p.uncertain)]
            for p in predictions]  # fmt: skip
    return json.dumps(rows, separators=(",", ":"))


def _predictions(text: str) -> tuple[FramePrediction, ...]:
    return tuple(
        FramePrediction(int(k), float(p), float(u), bool(c)) for k, p, u, c in json.loads(text)
    )


class RedisStore(SessionStore):
    """Sessions in Redis, shared by every process that names the same server and checkpoint.

    Args:
        url (str): ``redis://host:port/db`` (``rediss://`` for TLS).
        namespace (str): the checkpoint's sha256; part of every key (see the module docstring).
        window (int): T, frames a session keeps (the list is trimmed to it).
        ttl_s (float): idle time after which a session expires (reason ``ttl``).
        max_sessions (int): capacity shared by every process; a new session evicts the least
            recently posted one idle for ``min_idle_s`` (reason ``capacity``) or gets 503.
        min_idle_s (float): a session posted to more recently is never evicted for capacity.
        max_pending (int): requests of this process that may wait for one session (429 beyond).
        max_bytes (int, optional): budget of all sessions' ``SessionState.nbytes``.
        max_sessions_per_tenant (int, optional): the tenant quota (429 ``tenant-quota``).
        retry_after_s (int): ``Retry-After`` of the 429/503 refusals.
        on_evict (Callable[[str], None], optional): called with the reason of each eviction.
        clock (Callable[[], float], optional): wall-clock seconds (default: ``time.time``).
        socket_timeout_s (float): connect and command timeout; past it, 503 (default: 2.0).
    """

    def __init__(
        self,
        url: str,
        *,
        namespace: str,
        window: int,
        ttl_s: float,
        max_sessions: int,
        min_idle_s: float = 0.0,
        max_pending: int = 8,
        max_bytes: int | None = None,
        max_sessions_per_tenant: int | None = None,
        retry_after_s: int = 1,
        on_evict: EvictionHook | None = None,
        clock: Callable[[], float] | None = None,
        socket_timeout_s: float = 2.0,
    ) -> None:
        check_limits(ttl_s, max_sessions, max_pending, max_sessions_per_tenant)
        if window < 1:
            raise ValueError("window must be >= 1")
        self.url, self.window, self.ttl_s = url, window, ttl_s
        self.max_sessions, self.min_idle_s, self.max_pending = max_sessions, min_idle_s, max_pending
        self.max_bytes, self.quota = max_bytes or 0, max_sessions_per_tenant or 0
        self.retry_after_s = retry_after_s
        self.prefix = key_prefix(namespace)
        self._on_evict = on_evict or (lambda reason: None)
        self._clock = clock or time.time
        self._locks = SessionLocks(max_pending, retry_after_s)
        # No client-side retry: a resent append whose first reply was lost would answer 409 for
        # a frame that was applied; a 503 lets the client retry, and its 409 then says so.
        self._redis = aioredis.from_url(
            url,
            socket_timeout=socket_timeout_s,
            socket_connect_timeout=socket_timeout_s,
            retry=Retry(NoBackoff(), 0),
        )
        self._scripts = {
            name: self._redis.register_script(source)
            for name, source in (
                ("get", _GET),
                ("append", _APPEND),
                ("reserve", _RESERVE),
                ("release", _RELEASE),
                ("delete", _DELETE),
                ("sweep", _SWEEP),
            )
        }

    # ------------------------------------------------------------------ plumbing
    def now(self) -> float:
        return self._clock()

    async def _call(
        self, operation: Callable[[], Awaitable[T]], *, detail: str = _UNAVAILABLE
    ) -> T:
        try:
            return await operation()
        except (RedisError, OSError) as exc:
            log.warning("session store (Redis) failed: %s", exc)
            raise StoreUnavailable(detail, retry_after_s=self.retry_after_s) from None

    async def _run(self, name: str, *args: Any, detail: str = _UNAVAILABLE) -> Any:
        script = self._scripts[name]
        return await self._call(lambda: script(keys=[], args=[self.prefix, *args]), detail=detail)

    def _evicted(self, reason: str, n: int) -> None:
        for _ in range(int(n)):
            log.info("evicted a session (%s)", reason)
            self._on_evict(reason)

    # ------------------------------------------------------------------ locks
    def lock(self, session_id: str) -> AbstractAsyncContextManager[None]:
        return self._locks.hold(session_id)

    # ------------------------------------------------------------------ sessions
    async def get(self, session_id: str) -> SessionState | None:
        # A session another request of this process holds is in use (its frame is computing).
        spare = self._locks.holder(session_id) not in (None, asyncio.current_task())
        reply = await self._run("get", session_id, self.now(), self.ttl_s, int(spare))
        if int(reply[0]) != 2:
            self._evicted("ttl", int(reply[0]))
            return None
        n_meta = int(reply[1])
        flat = [_text(v) for v in reply[2 : 2 + n_meta]]
        meta = dict(zip(flat[::2], flat[1::2], strict=True))
        try:
            frames = tuple(frame_from_bytes(raw) for raw in reply[2 + n_meta :])
        except CodecError as exc:  # written by something else: refused, never a 500
            log.error("session %r holds a record this store cannot read: %s", session_id, exc)
            raise StoreUnavailable(
                "the session's stored frames cannot be read; delete the session to start it again",
                retry_after_s=self.retry_after_s,
            ) from None
        return SessionState(
            session_id=session_id,
            frames=frames,
            collision_probability=float(meta["probability"]),
            uncertainty=float(meta["uncertainty"]),
            uncertain=meta["uncertain"] == "1",
            created_at=float(meta["created_at"]),
            updated_at=float(meta["updated_at"]),
            predictions=_predictions(meta.get("predictions", "[]")),
        )

    async def put(self, state: SessionState) -> None:
        """Append the state's last frame (the one atomic step; see the module docstring).

        Raises:
            FrameOutOfOrder: another process stored this ``frame_index`` or a later one first.
        """
        reply = await self._append(state, state.frames[-1:])
        if _text(reply[0]) == "missing":  # evicted while its frame was computed: write it whole
            reply = await self._append(state, state.frames)
        if _text(reply[0]) == "order":
            last = int(reply[1])
            raise FrameOutOfOrder(
                f"frame_index {state.last_frame_index} is not after the session's last frame "
                f"{last}",
                extensions={"last_frame_index": last},
            )
        self._evicted("capacity", int(reply[1]))

    async def _append(self, state: SessionState, frames: tuple[Any, ...]) -> Any:
        return await self._run(
            "append",
            state.session_id,
            self.now(),
            max(1, round(self.ttl_s * 1000)),
            self.window,
            str(state.last_frame_index),  # canonical decimal text (see _APPEND)
            len(state.frames),
            state.nbytes,
            self.max_sessions,
            self.max_bytes,
            self.min_idle_s,
            repr(state.collision_probability),
            repr(state.uncertainty),
            int(state.uncertain),
            repr(state.created_at),
            repr(state.updated_at),
            _predictions_text(state.predictions),
            *(frame_to_bytes(f) for f in frames),
            detail=_APPEND_UNKNOWN,
        )

    async def delete(self, session_id: str) -> bool:
        return bool(await self._run("delete", session_id))

    async def reserve(self, session_id: str) -> None:
        reply = await self._run(
            "reserve",
            session_id,
            self.now(),
            self.ttl_s,
            self.max_sessions,
            self.max_bytes,
            self.min_idle_s,
            self.quota,
        )
        outcome = _text(reply[0])
        self._evicted("ttl", int(reply[1]))
        if outcome == "quota":
            raise TenantQuotaExceeded(
                f"this tenant already holds its {self.quota} sessions (CURVE_TENANT_MAX_SESSIONS); "
                "delete one or let one expire, then retry",
                retry_after_s=self.retry_after_s,
            )
        if outcome == "capacity":
            raise SessionCapacityExceeded(
                f"all {self.max_sessions} sessions are active; retry later or delete a session",
                retry_after_s=self.retry_after_s,
            )
        self._evicted("capacity", int(reply[2]))

    async def release(self, session_id: str) -> None:
        await self._run("release", session_id)

    async def count(self) -> int:
        return int(await self._call(lambda: self._redis.zcard(self.prefix + "lru")))

    async def recent(self, prefix: str, limit: int) -> list[tuple[str, float]]:
        # ZSCAN filters in Redis (the key alphabets hold no glob character); sorted here.
        oldest = self.now() - self.ttl_s

        async def scan() -> list[tuple[str, float]]:
            lru, match = self.prefix + "lru", prefix + "*"
            return [
                (_text(m), float(score))
                async for m, score in self._redis.zscan_iter(lru, match=match, count=1000)
                if float(score) >= oldest
            ]

        found = await self._call(scan)
        return sorted(found, key=lambda item: -item[1])[:limit]

    async def tenant_count(self, tenant: str) -> int:
        value = await self._call(lambda: self._redis.hget(self.prefix + "ten", tenant))
        return int(value or 0)

    async def sweep(self) -> int:
        evicted = int(await self._run("sweep", self.now(), self.ttl_s))
        self._evicted("ttl", evicted)
        return evicted

    async def ping(self) -> bool:
        try:
            return bool(await self._redis.ping())
        except (RedisError, OSError):
            return False

    async def close(self) -> None:
        await self._redis.aclose()
