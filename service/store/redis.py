"""The Redis session store: sessions shared by every worker of every replica, on one Redis or on
a Redis Cluster.

``CURVE_SESSION_STORE`` picks the client by its scheme: ``redis://host:port/db`` (``rediss://``
for TLS) is one Redis, ``redis+cluster://host:port`` (``rediss+cluster://``) a Redis Cluster
reached through any of its nodes (redis-py's ``RedisCluster``: it finds the others, follows
``MOVED``/``ASK`` and refreshes the topology after a failover; this module does not).

Layout. A session is one hash, ``curve:<checkpoint sha256>:v<layout>.<record format>:{<key>}``
(:func:`session_key`), where ``<key>`` is ``<tenant>/<session id>``: the braces make the tenant
and session the key's hash tag, so each session lands in a slot of its own choosing and a
Cluster spreads sessions over its masters. The hash holds the latest prediction, ``created_at``,
``updated_at``, ``last`` (the last accepted ``frame_index``), ``n`` (frames appended so far)
and the window as a ring of T slots: ``r<i>``, the frame's record without its embedding
(:mod:`service.store.codec`), ``e<i>``, its embedding then its shift distance (``float32``,
little-endian), ``i<i>``, its ``frame_index``, and ``p<i>``, what it was answered. One key a
session: Redis expires or evicts a session whole. A new frame reads only the ``e`` and ``i``
fields and the latest prediction (:meth:`RedisStore.get_window`, one ``HMGET``); the graph and
session endpoints read the records (:meth:`RedisStore.get`, one ``HGETALL``).

Each tenant has an index, ``curve:<sha>:v<layout>.<format>:t:{<tenant>}`` (:func:`index_key`), a
sorted set of its sessions (the quota and ``GET /v1/sessions``), in the tenant's own slot. Every
script touches one key, passed in ``KEYS``; nothing is shared by all sessions, so nothing
serialises them on one node. The scripts are ``service/store/lua/*.lua``, called by the names
their headers declare (:mod:`service.store.scripts`).

Why the checkpoint's sha256 is in every key: the frames hold the embeddings the model computed;
a replica started on other weights sees other keys, so it never feeds a stale embedding to its
temporal module (the old sessions age out by their TTL).

What capacity, quota and eviction mean here:

- **TTL**: ``PEXPIRE`` on the session's hash, refreshed by every append; Redis removes an idle
  session itself (its ``expired_keys`` counts them; the service's eviction counter does not).
- **Capacity** is Redis's memory: run each node with ``maxmemory`` and ``maxmemory-policy
  volatile-lru`` (every session key has a TTL), and Redis evicts the least recently used sessions
  of a node when that node is full (its ``evicted_keys`` counts them). ``CURVE_MAX_SESSIONS``,
  ``CURVE_MAX_SESSION_BYTES`` and ``CURVE_SESSION_MIN_IDLE_S`` bound the in-process store only;
  on a Cluster, capacity is per master, and the masters share the sessions by hash slot. A
  session evicted (or expired) while its frame was computed is gone: the append starts it again
  with that frame alone. With ``noeviction``, a full Redis refuses the append: 503
  ``store-unavailable``.
- **Quota** (``CURVE_TENANT_MAX_SESSIONS``): the tenant's index counts its sessions, stored or
  being created. The admission script refuses a session beyond the quota atomically in the
  tenant's slot, so concurrent admissions on any replicas cannot overshoot it; at the quota, the
  entries whose session is gone (expired, evicted, or a request that died before its first
  frame was stored) are dropped and the admission tried once more. A tenant at its quota never
  pushes out another tenant's session (nothing is evicted for a quota).

Locking. The interface's :meth:`RedisStore.lock` is a per-process ``asyncio.Lock`` (with the
per-process pending limit, 429 ``session-busy``); it costs no round trip. Across processes no lock
is taken: the append script is the one atomic step that matters. It refuses a ``frame_index``
not above the stored ``last`` (409 ``frame-out-of-order``), so a frame raced to several workers is
accepted once and the others get 409, as with the in-process lock, without a lease to renew or
a fencing token to carry (the stored ``last`` is the fence). What no lock means: two different
frames of one session posted at once to two processes are both accepted when they arrive in
order (the later one's prediction then did not see the earlier one's frame); a client posts a
session's frames one after another, so this needs a misbehaving client, and changes no order.

Round trips per frame of a live session: one ``HMGET`` (the window's embeddings) and one
script (the append, pipelined with its ``WAIT`` when replicas are asked for); a new session's
first frame adds the admission; every half TTL of a session's life, one ``ZADD`` refreshes its
index entry.

Durability (``replicas``, ``CURVE_SESSION_STORE_REPLICAS``): with 0, a frame is acknowledged once
its master applied it; a failover can lose the writes its replica had not received yet
(asynchronous replication). With N >= 1, every append is followed, on the same connection, by
``WAIT N <wait_ms>``: a frame is acknowledged (200, or the 409 that names it) only once N
replicas hold it, so a promoted replica has every acknowledged frame. When fewer replicas
confirm in time (a master whose replica is down, or lagging), the answer is 503 with the
append's unknown outcome: the frame is on the master, not confirmed, and the client retries it.
A shard without a live replica therefore refuses frames until one is back: durability first.

Faults. Any Redis error (unreachable, a timeout, a refused command, ``LOADING`` while a restarted
server reads its append-only file, ``CLUSTERDOWN``, a slot whose master is failing over) is
raised as :class:`service.errors.StoreUnavailable`: 503 with ``Retry-After``, never a 500.
:meth:`ping` is false only when no node answers, so ``/health/ready`` keeps a replica in service
while one shard fails over (that shard's sessions answer 503). The socket timeout
(``socket_timeout_s``, connect and command) bounds a hung or partitioned Redis: 503 within it,
not at the request deadline. Nothing is retried after a connection error: a resent append whose
first reply was lost would answer 409 for a frame that was applied. What is resent is what did
not run: a redirection (``MOVED``, ``ASK``, ``TRYAGAIN`` while a slot migrates) and ``NOSCRIPT``
(a restarted or promoted node has an empty script cache: the script is sent whole, ``EVAL``,
which caches it). Recovery needs no restart of the service: redis-py checks each pooled
connection before it sends on it and reopens one the server closed, and the cluster client
refreshes its slot map after the error.

What a 503 says. From :meth:`get`, :meth:`reserve`, :meth:`delete`: nothing was changed. From
the append, the outcome is unknown: Redis may have run the script and died, or been cut off,
before its reply arrived, or the replicas did not confirm it; the problem's ``detail`` says so.
The client retries the same frame and gets 200 (it had not been stored) or 409
``frame-out-of-order`` whose ``last_frame_index`` is that very frame (it had: the 409 is the
acknowledgement the 503 lost, confirmed by the replicas as an append is). That an acknowledged
frame survives a restart of a Redis without replicas is its persistence: with ``appendonly yes``
and ``appendfsync always`` a write is on disk before its reply is sent
(``tests/service/store/test_redis_faults.py``); without persistence a restart loses every session (a
client's next frame then starts a new one).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable
from contextlib import AbstractAsyncContextManager
from dataclasses import replace
from typing import Any, TypeVar

import numpy as np
import redis.asyncio as aioredis
from redis.asyncio.cluster import ClusterNode, RedisCluster
from redis.asyncio.retry import Retry
from redis.backoff import NoBackoff
from redis.exceptions import AskError, MovedError, NoScriptError, RedisError, TryAgainError

from curve_core.graph import EDGE_DTYPE, NODE_DTYPE
from service.errors import FrameOutOfOrder, StoreUnavailable, TenantQuotaExceeded
from service.records import GraphFrame
from service.store.base import (
    FramePrediction,
    SessionState,
    SessionStore,
    StoreLimits,
    tenant_of,
)
from service.store.codec import FORMAT_VERSION, CodecError, frame_from_bytes, frame_to_bytes
from service.store.locks import SessionLocks
from service.store.scripts import LuaScript, load

log = logging.getLogger(__name__)
T = TypeVar("T")

CLUSTER_SCHEMES = ("redis+cluster://", "rediss+cluster://")
SCHEMES = ("redis://", "rediss://", *CLUSTER_SCHEMES)
# The hash layout (one hash a session, the window a ring of record, embedding and shift, frame
# index and answer fields); 4: the embedding field ends with the frame's shift distance.
LAYOUT_VERSION = 4
# A redirection (MOVED, ASK, TRYAGAIN) or NOSCRIPT means the script did not run and is resent;
# this many sends, then 503. A slot moves once per redirection, so two or three suffice.
_SENDS = 5
_TRYAGAIN_PAUSE_S = 0.05  # a key of a slot being migrated: the migration of that key ends soon
_EMBEDDING = np.dtype("<f4")

APPEND, ADMIT = load("append"), load("admit")

_UNAVAILABLE = "the session store is unavailable; retry later (stateless /v1/predict is served)"
# The append is the one command whose failure leaves its outcome unknown (see the docstring).
_APPEND_UNKNOWN = (
    "the session store is unavailable and the frame may or may not have been stored; retry the "
    "same frame later: a 409 whose last_frame_index is this frame_index means it was"
)


def is_cluster_url(url: str) -> bool:
    return url.startswith(CLUSTER_SCHEMES)


def key_prefix(namespace: str) -> str:
    """Every key's start: the namespace (the checkpoint's sha256), then the layout and record
    format, so a replica of another layout or format never reads these records."""
    return f"curve:{namespace}:v{LAYOUT_VERSION}.{FORMAT_VERSION}:"


def session_key(namespace: str, key: str) -> str:
    """The session's hash: ``<tenant>/<session id>`` is its hash tag (its slot)."""
    return f"{key_prefix(namespace)}{{{key}}}"


def index_key(namespace: str, tenant: str) -> str:
    """The tenant's index of sessions, in the tenant's slot (``""``: keys no tenant view made)."""
    return f"{key_prefix(namespace)}t:{{{tenant}}}"


def _text(value: bytes | str) -> str:
    return value.decode() if isinstance(value, bytes) else value


# What a new frame reads besides the ring (:meth:`RedisStore.get_window`).
_WINDOW_META = ("n", "probability", "uncertainty", "uncertain", "created_at", "updated_at")


def _prediction(text: str) -> FramePrediction:
    """A ``p<i>`` field: ``frame_index,probability,uncertainty,uncertain``."""
    index, probability, uncertainty, uncertain = text.split(",")
    return FramePrediction(int(index), float(probability), float(uncertainty), uncertain == "1")


def _cached(field: bytes) -> tuple[np.ndarray, float]:
    """An ``e<i>`` field: the frame's embedding ``(D,)`` and its shift distance (the last value)."""
    if not field or len(field) % _EMBEDDING.itemsize:
        raise CodecError(f"an embedding field of {len(field)} bytes is not float32 values")
    values = np.frombuffer(field, _EMBEDDING).astype(np.float32, copy=False)
    return values[:-1], float(values[-1])


def _bare_frame(frame_index: int, cached: bytes) -> GraphFrame:
    """A window frame as a new frame needs it: its index, embedding and shift, no graph."""
    embedding, shift = _cached(cached)
    return GraphFrame(
        frame_index=frame_index,
        timestamp=None,
        width=0,
        height=0,
        nodes=np.zeros(0, NODE_DTYPE),
        edges=np.zeros(0, EDGE_DTYPE),
        embedding=embedding,
        shift=shift,
    )


def _frame_fields(frame: GraphFrame) -> tuple[bytes, bytes]:
    """``(record without the embedding, embedding then shift)``: two ring fields of a frame."""
    bare = replace(frame, embedding=np.zeros(0, np.float32))
    cached = np.append(frame.embedding, np.float32(frame.shift)).astype(_EMBEDDING, copy=False)
    return frame_to_bytes(bare), cached.tobytes()


def _frame(record: bytes, cached: bytes) -> GraphFrame:
    embedding, shift = _cached(cached)
    return replace(frame_from_bytes(record), embedding=embedding, shift=shift)


def _client(url: str, socket_timeout_s: float) -> aioredis.Redis | RedisCluster:
    # No client-side retry after a connection error: a resent append whose first reply was lost
    # would answer 409 for a frame that was applied; a 503 lets the client retry, and its 409
    # then says so. (Redirections are followed all the same: they mean "not run here".)
    options: dict[str, Any] = dict(
        socket_timeout=socket_timeout_s,
        socket_connect_timeout=socket_timeout_s,
        retry=Retry(NoBackoff(), 0),
    )
    if is_cluster_url(url):
        # Uncovered slots (a master failing over) fail their own sessions, not the client.
        return RedisCluster.from_url(
            url.replace("+cluster", "", 1), require_full_coverage=False, **options
        )
    return aioredis.from_url(url, **options)


class RedisStore(SessionStore):
    """Sessions in Redis (one server or a Cluster), shared by every process that names the
    same store and checkpoint.

    Args:
        url (str): ``redis://host:port/db``, ``rediss://...``, ``redis+cluster://host:port`` or
            ``rediss+cluster://host:port`` (any node of the cluster).
        limits (StoreLimits): the TTL, the tenant quota, the per-process pending bound, the
            admission time and ``Retry-After`` (capacity is Redis's ``maxmemory``; see the
            module docstring).
        namespace (str): the checkpoint's sha256; part of every key.
        window (int): T, frames a session keeps (the ring's size).
        clock (Callable[[], float], optional): wall-clock seconds (default: ``time.time``).
        socket_timeout_s (float): connect and command timeout; past it, 503 (default: 2.0).
        replicas (int): replicas that must confirm an append before it is acknowledged
            (``WAIT``; default: 0, none).
        wait_ms (int): how long an append waits for them; fewer in time: 503 (default: 500).
    """

    def __init__(
        self,
        url: str,
        limits: StoreLimits,
        *,
        namespace: str,
        window: int,
        clock: Callable[[], float] | None = None,
        socket_timeout_s: float = 2.0,
        replicas: int = 0,
        wait_ms: int = 500,
    ) -> None:
        if window < 1:
            raise ValueError("window must be >= 1")
        if not url.startswith(SCHEMES):
            raise ValueError(f"a Redis store's URL starts with one of {', '.join(SCHEMES)}")
        if replicas < 0 or wait_ms < 1:
            raise ValueError("replicas must be >= 0 and wait_ms >= 1")
        if replicas and wait_ms / 1000 >= socket_timeout_s:
            raise ValueError("wait_ms must be shorter than the socket timeout")
        self.url, self.limits, self.window = url, limits, window
        self.namespace, self.prefix = namespace, key_prefix(namespace)
        self.replicas, self.wait_ms = replicas, wait_ms
        self.cluster = is_cluster_url(url)
        self._clock = clock or time.time
        self._locks = SessionLocks(limits.max_pending, limits.retry_after_s)
        self._redis = _client(url, socket_timeout_s)

    # ------------------------------------------------------------------ plumbing
    def now(self) -> float:
        return self._clock()

    def _unavailable(self, detail: str = _UNAVAILABLE) -> StoreUnavailable:
        return StoreUnavailable(detail, retry_after_s=self.limits.retry_after_s)

    async def _call(
        self, operation: Callable[[], Awaitable[T]], *, detail: str = _UNAVAILABLE
    ) -> T:
        try:
            return await operation()
        except (RedisError, OSError) as exc:
            log.warning("session store (Redis) failed: %s", exc)
            raise self._unavailable(detail) from None

    async def _eval(self, script: LuaScript, keys: list[str], argv: list[Any]) -> Any:
        """``EVALSHA``; ``EVAL`` (which caches it) when the node does not know the script."""
        try:
            return await self._redis.evalsha(script.sha, len(keys), *keys, *argv)
        except NoScriptError:
            return await self._redis.eval(script.source, len(keys), *keys, *argv)

    def _session(self, key: str) -> str:
        return session_key(self.namespace, key)

    def _index(self, key: str) -> str:
        return index_key(self.namespace, tenant_of(key) or "")

    def _ttl_ms(self) -> int:
        return max(1, round(self.limits.ttl_s * 1000))

    # ------------------------------------------------------------------ locks
    def lock(self, session_id: str) -> AbstractAsyncContextManager[None]:
        return self._locks.hold(session_id)

    # ------------------------------------------------------------------ sessions
    def _ring(self, n: int) -> list[int]:
        """The ring slots of the window's frames, oldest first, after ``n`` appends."""
        kept = min(n, self.window)
        return [(n - kept + k) % self.window for k in range(kept)]

    def _unreadable(self, session_id: str, exc: Exception) -> StoreUnavailable:
        log.error("session %r holds a record this store cannot read: %s", session_id, exc)
        return self._unavailable(
            "the session's stored frames cannot be read; delete the session to start it again"
        )

    async def get(self, session_id: str) -> SessionState | None:
        """The whole session: every frame's record (the graph and session endpoints)."""
        raw = await self._call(lambda: self._redis.hgetall(self._session(session_id)))
        if not raw:
            return None
        fields = {_text(k): v for k, v in raw.items()}
        try:
            ring = self._ring(int(fields["n"]))
            frames = tuple(_frame(fields[f"r{i}"], fields[f"e{i}"]) for i in ring)
            predictions = tuple(_prediction(_text(fields[f"p{i}"])) for i in ring)
            return self._state(session_id, fields, frames, predictions)
        except (CodecError, KeyError, ValueError) as exc:  # written by something else: refused
            raise self._unreadable(session_id, exc) from None

    async def get_window(self, session_id: str) -> SessionState | None:
        """What a new frame needs, one ``HMGET``: the window's embeddings and frame indices and
        the latest prediction; the frames' graphs are not read (see :class:`SessionStore`)."""
        ring_fields = [f"{part}{i}" for i in range(self.window) for part in "ei"]
        names = [*_WINDOW_META, *ring_fields]
        values = await self._call(lambda: self._redis.hmget(self._session(session_id), names))
        fields = {k: v for k, v in zip(names, values, strict=True) if v is not None}
        if not fields:
            return None
        try:
            frames = tuple(
                _bare_frame(int(fields[f"i{i}"]), fields[f"e{i}"])
                for i in self._ring(int(fields["n"]))
            )
            return self._state(session_id, fields, frames, ())
        except (CodecError, KeyError, ValueError) as exc:
            raise self._unreadable(session_id, exc) from None

    @staticmethod
    def _state(
        session_id: str,
        fields: dict[str, Any],
        frames: tuple[GraphFrame, ...],
        predictions: tuple[FramePrediction, ...],
    ) -> SessionState:
        return SessionState(
            session_id=session_id,
            frames=frames,
            collision_probability=float(fields["probability"]),
            uncertainty=float(fields["uncertainty"]),
            uncertain=_text(fields["uncertain"]) == "1",
            created_at=float(fields["created_at"]),
            updated_at=float(fields["updated_at"]),
            predictions=predictions,
        )

    async def put(self, state: SessionState) -> None:
        """Append the state's last frame (the one atomic step; see the module docstring).

        Raises:
            FrameOutOfOrder: another process stored this ``frame_index`` or a later one first.
            StoreUnavailable: Redis failed, or fewer replicas than asked for confirmed the append.
        """
        reply = await self._append(state)
        if _text(reply[0]) == "order":
            last = int(reply[1])
            raise FrameOutOfOrder(
                f"frame_index {state.last_frame_index} is not after the session's last frame "
                f"{last}",
                extensions={"last_frame_index": last},
            )
        if int(reply[1]):  # the index entry is half a TTL old, or the session was written again
            await self._reindex(state.session_id)

    async def _append(self, state: SessionState) -> Any:
        record, embedding = _frame_fields(state.frames[-1])
        keys, argv = APPEND.bind(
            {"session": self._session(state.session_id)},
            {
                "frame_index": str(state.last_frame_index),  # canonical decimal text
                "continues": int(len(state.frames) > 1),
                "capacity": self.window,
                "ttl_ms": self._ttl_ms(),
                "probability": repr(state.collision_probability),
                "uncertainty": repr(state.uncertainty),
                "uncertain": int(state.uncertain),
                "created_at": repr(state.created_at),
                "updated_at": repr(state.updated_at),
                "reindex_before": repr(state.updated_at - self.limits.ttl_s / 2),
                "record": record,
                "embedding": embedding,
            },
        )
        if not self.replicas:
            return await self._call(lambda: self._eval(APPEND, keys, argv), detail=_APPEND_UNKNOWN)
        reply, confirmed = await self._call(
            lambda: self._append_confirmed(keys, argv), detail=_APPEND_UNKNOWN
        )
        if confirmed < self.replicas:
            log.warning("an append reached %d of %d replicas", confirmed, self.replicas)
            raise self._unavailable(
                f"the frame reached {confirmed} of the {self.replicas} Redis replicas that must "
                f"hold it within {self.wait_ms} ms (CURVE_SESSION_STORE_REPLICAS); retry the "
                "same frame later: a 409 whose last_frame_index is this frame_index means it "
                "was stored"
            )
        return reply

    async def _append_confirmed(self, keys: list[str], argv: list[Any]) -> tuple[Any, int]:
        """The append and ``WAIT`` on one connection: ``(the script's reply, replicas that
        confirmed)``. WAIT counts the writes of its own connection, so both go in one pipeline
        to one node; a redirection is followed here, never by the client, which would resend
        the script alone, elsewhere."""
        node: ClusterNode | None = None
        asking, source, relearn = False, False, False
        for _ in range(_SENDS):
            if self.cluster:
                node = await self._node(keys[0], node, relearn)
            pipe = self._redis.pipeline(transaction=False)
            route: dict[str, Any] = {"target_nodes": node} if node is not None else {}
            if asking:
                pipe.execute_command("ASKING", **route)
            script = ("EVAL", APPEND.source) if source else ("EVALSHA", APPEND.sha)
            pipe.execute_command(*script, len(keys), *keys, *argv, **route)
            pipe.execute_command("WAIT", self.replicas, self.wait_ms, **route)
            if self.cluster:
                replies = await pipe.execute(raise_on_error=False, allow_redirections=False)
            else:
                replies = await pipe.execute(raise_on_error=False)
            reply, confirmed = replies[-2], replies[-1]
            asking, relearn = False, False
            if isinstance(reply, NoScriptError):
                source = True
            elif isinstance(reply, MovedError):  # the slot's owner changed: route to it
                node = self._redirected(reply)
                relearn = node is None
            elif isinstance(reply, AskError):  # this key has migrated already: ask its new node
                node = self._redirected(reply)
                asking, relearn = node is not None, node is None
            elif isinstance(reply, TryAgainError):
                node = None
                await asyncio.sleep(_TRYAGAIN_PAUSE_S)
            elif isinstance(reply, BaseException):
                raise reply
            elif isinstance(confirmed, BaseException):
                raise confirmed
            else:
                return reply, int(confirmed)
        raise RedisError(f"the append was redirected {_SENDS} times")

    async def _node(self, key: str, redirected: ClusterNode | None, relearn: bool) -> ClusterNode:
        """Where the append goes: the redirection's node, else the slot's owner in the client's
        map (``relearn``: after a redirection to a node it did not know, a read of the key,
        which follows the redirection and patches the map, comes first)."""
        assert isinstance(self._redis, RedisCluster)
        if redirected is not None:
            return redirected
        if relearn:
            await self._redis.exists(key)
        await self._redis.initialize()  # runs a topology refresh an earlier error asked for
        return self._redis.get_node_from_key(key)

    def _redirected(self, error: AskError) -> ClusterNode | None:
        """The node a redirection names (None: one the client has not seen yet)."""
        assert isinstance(self._redis, RedisCluster)
        return self._redis.get_node(host=error.host, port=error.port)

    async def delete(self, session_id: str) -> bool:
        async def forget() -> bool:
            # Two slots on a Cluster: two commands, sent together (a cluster pipeline merges the
            # replies of a multi-key command such as UNLINK, so they are not a pipeline here).
            deleted, _ = await asyncio.gather(
                self._redis.unlink(self._session(session_id)),
                self._redis.zrem(self._index(session_id), session_id),
            )
            return bool(deleted)

        return await self._call(forget)

    async def reserve(self, session_id: str) -> None:
        """Admit a new session into its tenant's index, or refuse it at the tenant's quota."""
        if await self._admit(session_id):
            return
        await self._live(self._index(session_id))  # drops the entries of sessions gone
        if not await self._admit(session_id):
            quota = self.limits.max_sessions_per_tenant
            raise TenantQuotaExceeded(
                f"this tenant already holds its {quota} sessions (CURVE_TENANT_MAX_SESSIONS); "
                "delete one or let one expire, then retry",
                retry_after_s=self.limits.retry_after_s,
            )

    async def _admit(self, session_id: str) -> bool:
        now = self.now()
        keys, argv = ADMIT.bind(
            {"index": self._index(session_id)},
            {
                "session": session_id,
                "now": repr(now),
                "stale_before": repr(now - self._stale_s()),
                "quota": self.limits.max_sessions_per_tenant or 0,
                "ttl_ms": round(self._stale_s() * 1000),
            },
        )
        reply = await self._call(lambda: self._eval(ADMIT, keys, argv))
        return _text(reply[0]) == "ok"

    def _stale_s(self) -> float:
        """Age past which an index entry's session is gone for sure: a session posted to within
        the TTL had its entry refreshed within the half TTL before that post."""
        return 1.5 * self.limits.ttl_s + self.limits.admission_s

    async def release(self, session_id: str) -> None:
        async def give_back() -> None:
            if not await self._redis.exists(self._session(session_id)):
                await self._redis.zrem(self._index(session_id), session_id)

        await self._call(give_back)

    async def _live(self, index: str) -> list[tuple[str, float | None]]:
        """``(key, updated_at)`` of the index's sessions (``None``: admitted, first frame not
        stored yet); the entries of sessions gone are dropped from the index."""
        now = self.now()

        async def read() -> list[tuple[str, float | None]]:
            entries = await self._redis.zrangebyscore(
                index, now - self._stale_s(), "+inf", withscores=True
            )
            keys = [_text(member) for member, _ in entries]
            pipe = self._redis.pipeline(transaction=False)
            for key in keys:
                pipe.hget(self._session(key), "updated_at")
            updated = await pipe.execute() if keys else []
            live: list[tuple[str, float | None]] = []
            gone: list[str] = []
            for key, (_, admitted), at in zip(keys, entries, updated, strict=True):
                if at is not None:
                    live.append((key, float(at)))
                elif now - float(admitted) <= self.limits.admission_s:
                    live.append((key, None))
                else:
                    gone.append(key)
            if gone:
                await self._redis.zrem(index, *gone)
            return live

        return await self._call(read)

    async def count(self) -> int:
        """Sessions stored, by a ``SCAN`` of every master (what ``/metrics`` reports)."""

        async def scan() -> int:
            match = f"{self.prefix}{{*"
            return sum([1 async for _ in self._redis.scan_iter(match=match, count=1000)])

        return await self._call(scan)

    async def recent(self, prefix: str, limit: int) -> list[tuple[str, float]]:
        found = [
            (key, at)
            for key, at in await self._live(self._index(prefix))
            if at is not None and key.startswith(prefix)
        ]
        return sorted(found, key=lambda item: -item[1])[:limit]

    async def tenant_count(self, tenant: str) -> int:
        return len(await self._live(index_key(self.namespace, tenant)))

    async def _reindex(self, key: str) -> None:
        """Write the session's index entry again: one posted to for longer than half the TTL
        would otherwise look gone to :meth:`_live`. A failure here fails no frame (it was
        stored): the next append past the half TTL tries again."""
        index, now = self._index(key), self.now()
        try:
            pipe = self._redis.pipeline(transaction=False)
            pipe.zadd(index, {key: now})
            pipe.pexpire(index, round(self._stale_s() * 1000))
            await pipe.execute()
        except (RedisError, OSError) as exc:
            log.warning("session store (Redis) failed to refresh an index entry: %s", exc)

    async def sweep(self) -> int:
        """Nothing to sweep: Redis expires idle sessions itself (``PEXPIRE``)."""
        return 0

    async def ping(self) -> bool:
        """Whether a node answers (on a Cluster: any node; one shard failing over answers its
        own sessions 503 while this replica keeps serving the others)."""
        if not isinstance(self._redis, RedisCluster):
            try:
                return bool(await self._redis.ping())
            except (RedisError, OSError):
                return False
        try:
            await self._redis.initialize()
            nodes = self._redis.get_nodes()
        except (RedisError, OSError):
            return False
        for node in nodes:
            try:
                if await self._redis.ping(target_nodes=node):
                    return True
            except (RedisError, OSError):
                continue
        return False

    async def close(self) -> None:
        await self._redis.aclose()
