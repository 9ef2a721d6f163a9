"""The Redis session store against a real ``redis-server`` (installed by the set-up if missing).

The server runs on loopback on a free port with no persistence, one per module, stopped by PID.
Without a ``redis-server`` that can be installed the tests fail (they never skip).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import redis

from service.errors import FrameOutOfOrder, StoreUnavailable, TenantQuotaExceeded
from service.store.base import SessionState, StoreLimits, TenantStore
from service.store.redis import RedisStore, index_key, session_key
from tests.live_server import free_port
from tests.redis_server import RedisServer
from tests.service.helpers import WINDOW, frame_json, random_sequence, record

# A real redis-server for the module.
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[3]
SHA_A, SHA_B = "a" * 64, "b" * 64


@pytest.fixture
def server(redis_server: RedisServer) -> RedisServer:
    """The module's server, running and empty."""
    if redis_server.process is None:
        redis_server.start()
    redis_server.admin().flushall()
    return redis_server


LIMITS = ("ttl_s", "max_sessions_per_tenant", "admission_s")


@asynccontextmanager
async def open_store(url: str, **overrides: Any) -> AsyncIterator[RedisStore]:
    """A store on ``url``; ``overrides`` name :class:`StoreLimits` fields or store options."""
    limits = StoreLimits(
        **{
            "ttl_s": 60.0,
            "max_sessions": 100,
            **{k: overrides.pop(k) for k in LIMITS & overrides.keys()},
        }
    )
    options: dict[str, Any] = dict(namespace=SHA_A, window=WINDOW)
    store = RedisStore(url, limits, **{**options, **overrides})
    try:
        yield store
    finally:
        await store.close()


async def post(store: Any, session_id: str, index: int, probability: float = 0.5) -> SessionState:
    """What the use case does with the store for one frame (the model's part left out)."""
    async with store.lock(session_id):
        state = await store.get_window(session_id)
        if state is None:
            await store.reserve(session_id)
            state = SessionState.new(session_id, store.now())
        state = state.with_frame(
            record(index),
            WINDOW,
            probability=probability,
            uncertainty=0.25,
            uncertain=True,
            now=store.now(),
        )
        await store.put(state)
        return state


def assert_same(a: SessionState, b: SessionState) -> None:
    assert a.session_id == b.session_id
    assert (a.collision_probability, a.uncertainty, a.uncertain) == (
        b.collision_probability, b.uncertainty, b.uncertain
    )  # fmt: skip
    assert (a.created_at, a.updated_at) == (b.created_at, b.updated_at)
    assert len(a.frames) == len(b.frames)
    for x, y in zip(a.frames, b.frames, strict=True):
        assert (x.frame_index, x.timestamp, x.width, x.height) == (
            y.frame_index, y.timestamp, y.width, y.height
        )  # fmt: skip
        for name in ("nodes", "edges", "embedding"):
            got, want = getattr(x, name), getattr(y, name)
            assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), name


# ---------------------------------------------------------------------- append, order, trim
@pytest.mark.anyio
async def test_frames_round_trip_exactly_and_are_trimmed_to_t(server: RedisServer) -> None:
    async with open_store(server.url) as store:
        for k in range(WINDOW + 3):
            written = await post(store, "s", k, probability=k / 10)
        read = await store.get("s")
        assert read is not None
        # every stored record as it was posted (the states the posts built carry only the
        # embeddings of the frames before the last: what a frame reads)
        assert_same(read, replace(written, frames=tuple(record(k) for k in range(3, 7))))
        assert [f.frame_index for f in read.frames] == [3, 4, 5, 6]
        assert [p.frame_index for p in read.predictions] == [3, 4, 5, 6]
        # The ring itself holds T frames, not a view of more: a record, an embedding, an index
        # and an answer each.
        stored = server.admin().hkeys(session_key(SHA_A, "s"))
        ring = sorted(k.decode() for k in stored if k[:1] in b"reip" and k[1:].isdigit())
        assert ring == sorted(f"{part}{i}" for part in "reip" for i in range(WINDOW))
        keys = sorted(k.decode() for k in server.admin().keys("*"))
        assert keys == sorted([session_key(SHA_A, "s"), index_key(SHA_A, "")])  # nothing shared
        documented = session_key("<checkpoint sha256>", "<tenant>/<session>")
        assert f"`{documented}`" in (ROOT / "docs" / "service.md").read_text()
        assert await store.count() == 1


@pytest.mark.anyio
@pytest.mark.parametrize("index", [2, 1])
async def test_a_frame_not_after_the_last_is_refused(server: RedisServer, index: int) -> None:
    async with open_store(server.url) as store:
        for k in range(3):
            await post(store, "s", k)
        with pytest.raises(FrameOutOfOrder) as refused:
            await post(store, "s", index)
        assert refused.value.kind.status == 409
        assert refused.value.extensions["last_frame_index"] == 2
        state = await store.get("s")
        assert state is not None and state.last_frame_index == 2 and len(state.frames) == 3


@pytest.mark.anyio
@pytest.mark.parametrize("existing", [0, 3])
async def test_the_same_frame_raced_from_many_processes_is_accepted_once(
    server: RedisServer, existing: int
) -> None:
    """Eight clients (eight processes' worth: no shared local lock) post the same frame."""
    async with open_store(server.url) as first:
        for k in range(existing):
            await post(first, "s", k)
    limits = StoreLimits(ttl_s=60.0, max_sessions=9)
    stores = [RedisStore(server.url, limits, namespace=SHA_A, window=WINDOW) for _ in range(8)]
    try:
        outcomes = await asyncio.gather(
            *(post(s, "s", existing) for s in stores), return_exceptions=True
        )
    finally:
        for s in stores:
            await s.close()
    accepted = [o for o in outcomes if isinstance(o, SessionState)]
    refused = [o for o in outcomes if isinstance(o, FrameOutOfOrder)]
    assert len(accepted) == 1 and len(refused) == 7, outcomes
    async with open_store(server.url) as store:
        state = await store.get("s")
        assert state is not None and [f.frame_index for f in state.frames] == list(
            range(existing + 1)
        )
        # eight admissions of one session: one session, counted once
        assert await store.count() == 1 and await store.tenant_count("") == 1


# ---------------------------------------------------------------------- tenants, TTL, capacity
@pytest.mark.anyio
async def test_another_tenants_session_is_absent(server: RedisServer) -> None:
    async with open_store(server.url) as store:
        a, b = TenantStore(store, "a"), TenantStore(store, "b")
        await post(a, "s", 0)
        assert await b.get("s") is None
        assert not await b.delete("s")
        state = await a.get("s")
        assert state is not None and state.session_id == "s"
        await post(b, "s", 0)  # b's own "s" is a new session, not a's
        assert await store.count() == 2


@pytest.mark.anyio
async def test_a_tenant_at_its_quota_is_refused_before_any_eviction(server: RedisServer) -> None:
    async with open_store(server.url, max_sessions_per_tenant=1) as store:
        await post(TenantStore(store, "a"), "s", 0)
        with pytest.raises(TenantQuotaExceeded):
            await post(TenantStore(store, "a"), "t", 0)
        await post(TenantStore(store, "b"), "s", 0)
        assert await store.tenant_count("a") == 1 and await store.tenant_count("b") == 1


@pytest.mark.anyio
async def test_idle_sessions_expire_whole_and_leave_their_tenants_quota(
    server: RedisServer,
) -> None:
    async with open_store(
        server.url, ttl_s=0.3, max_sessions_per_tenant=1, admission_s=0.1
    ) as store:
        one = TenantStore(store, "one")
        await post(one, "s", 0)
        assert await store.tenant_count("one") == 1
        await asyncio.sleep(0.6)
        assert not server.admin().exists(session_key(SHA_A, "one/s"))  # PEXPIRE removed it all
        assert await one.get("s") is None
        assert await store.count() == 0 and await store.sweep() == 0  # Redis swept it itself
        assert await store.tenant_count("one") == 0
        await post(one, "t", 0)  # the quota's slot is free again


@pytest.mark.anyio
async def test_an_admission_given_back_or_abandoned_frees_its_quota_slot(
    server: RedisServer,
) -> None:
    async with open_store(server.url, max_sessions_per_tenant=1, admission_s=0.3) as store:
        await store.reserve("a/x")
        with pytest.raises(TenantQuotaExceeded):
            await store.reserve("a/y")
        await store.release("a/x")  # its first frame failed
        await store.reserve("a/y")
        assert await store.delete("a/y") is False  # admitted, never stored
        await store.reserve("a/z")  # a request that died before its first frame was stored
        with pytest.raises(TenantQuotaExceeded):
            await store.reserve("a/w")
        await asyncio.sleep(0.5)  # past the admission time
        await store.reserve("a/w")
        assert await store.tenant_count("a") == 1


@pytest.mark.anyio
async def test_a_session_posted_past_half_its_ttl_stays_in_its_tenants_index(
    server: RedisServer,
) -> None:
    """The index entry is written again every half TTL of posting, so a long session is never
    taken for gone (admission_s small, so only the refresh keeps it)."""
    async with open_store(server.url, ttl_s=0.4, admission_s=0.05) as store:
        one = TenantStore(store, "one")
        for k in range(8):  # 1.2 s of posting: three TTLs
            await post(one, "long", k)
            await asyncio.sleep(0.15)
        assert await store.tenant_count("one") == 1
        assert [key for key, _ in await one.recent("", 10)] == ["long"]


@pytest.mark.anyio
async def test_a_full_redis_evicts_least_recently_used_sessions_whole(
    server: RedisServer,
) -> None:
    """``maxmemory`` with ``volatile-lru``: Redis evicts sessions (one key each), never a part of
    one, the least recently used first (its LRU clock ticks once a second, hence the pause), and
    the next frame of an evicted session starts a new one."""
    admin = server.admin()
    try:
        async with open_store(server.url) as store:
            before = int(admin.info("memory")["used_memory"])
            for k in range(200):
                await post(store, f"old{k}", 0)
            each = (int(admin.info("memory")["used_memory"]) - before) / 200
            await asyncio.sleep(2.1)
            # room for about 100 more sessions: 200 new ones push about 100 out
            admin.config_set("maxmemory-policy", "volatile-lru")
            admin.config_set(
                "maxmemory", str(int(admin.info("memory")["used_memory"] + 100 * each))
            )
            for k in range(200):
                await post(store, f"new{k}", 0)
            assert int(admin.info("stats")["evicted_keys"]) > 0
            gone: dict[str, list[int]] = {}
            for group in ("old", "new"):
                states = [await store.get(f"{group}{k}") for k in range(200)]
                for state in states:  # whole, or gone: never a frame missing
                    assert state is None or [f.frame_index for f in state.frames] == [0]
                gone[group] = [k for k, state in enumerate(states) if state is None]
            assert len(gone["old"]) > 5 * len(gone["new"]), gone
            again = await post(store, f"old{gone['old'][0]}", 1)  # an evicted one starts anew
            assert [f.frame_index for f in again.frames] == [1]
    finally:
        admin.config_set("maxmemory", "0")
        admin.config_set("maxmemory-policy", "noeviction")


# ---------------------------------------------------------------------- replicas (WAIT)
@pytest.mark.anyio
async def test_a_frame_is_acknowledged_only_once_the_replicas_asked_for_hold_it(
    server: RedisServer, tmp_path: Path
) -> None:
    async with open_store(server.url, replicas=1, wait_ms=1000) as store:
        with pytest.raises(StoreUnavailable, match="reached 0 of the 1 Redis replicas"):
            await post(store, "s", 0)  # no replica: stored on the master, not acknowledged
        with pytest.raises(StoreUnavailable):  # the retry's 409 would acknowledge it: not yet
            await post(store, "s", 0)
        assert server.admin().hget(session_key(SHA_A, "s"), "last") == b"0"
        replica = RedisServer(server.binary, aof_dir=tmp_path)  # its synced copy lands there
        replica.start()
        try:
            replica.admin().replicaof("127.0.0.1", server.port)
            deadline = time.monotonic() + 20  # the full sync of a tiny data set
            while replica.admin().info("replication")["master_link_status"] != "up":
                assert time.monotonic() < deadline, "the replica never synced"
                await asyncio.sleep(0.05)
            with pytest.raises(FrameOutOfOrder) as retried:  # confirmed: the 409 acknowledges it
                await post(store, "s", 0)
            assert retried.value.extensions["last_frame_index"] == 0
            await post(store, "s", 1)
            assert replica.admin().hget(session_key(SHA_A, "s"), "last") == b"1"
        finally:
            replica.stop()


# ---------------------------------------------------------------------- checkpoint namespace
@pytest.mark.anyio
async def test_another_checkpoint_never_reads_the_cached_embeddings(server: RedisServer) -> None:
    async with (
        open_store(server.url, namespace=SHA_A) as old,
        open_store(server.url, namespace=SHA_B) as new,
    ):
        written = await post(old, "s", 5)
        assert await new.get("s") is None
        fresh = await post(new, "s", 0)  # not 409: the old model's frames are not its own
        assert fresh.frames[0].frame_index == 0
        kept = await old.get("s")
        assert kept is not None
        assert_same(kept, written)


@pytest.mark.anyio
async def test_a_record_the_store_cannot_read_is_refused_and_can_be_deleted(
    server: RedisServer,
) -> None:
    async with open_store(server.url) as store:
        await post(store, "s", 0)
        server.admin().hset(session_key(SHA_A, "s"), "r0", b"not a frame record")
        with pytest.raises(StoreUnavailable, match="cannot be read"):
            await store.get("s")
        assert await store.delete("s")
        assert (await post(store, "s", 0)).last_frame_index == 0


# ---------------------------------------------------------------------- round trips
@pytest.mark.anyio
async def test_a_frame_of_a_live_session_costs_two_round_trips(server: RedisServer) -> None:
    """Counted at the client (every command redis-py sends) and at the server (INFO)."""
    async with open_store(server.url) as store:
        await post(store, "s", 0)
        await post(store, "s", 1)  # the scripts are loaded by now
        sent: list[str] = []
        execute = store._redis.execute_command

        async def counting(*args: Any, **kwargs: Any) -> Any:
            sent.append(str(args[0]))
            return await execute(*args, **kwargs)

        store._redis.execute_command = counting  # type: ignore[method-assign]
        admin = server.admin()
        before = _calls(admin)
        frames = 10
        for k in range(2, 2 + frames):
            await post(store, "s", k)
        assert sent == ["HMGET", "EVALSHA"] * frames
        assert _calls(admin) - before == 2 * frames
        sent.clear()
        await post(store, "new", 0)  # a new session's first frame adds its admission
        assert sent == ["HMGET", "EVALSHA", "EVALSHA"]


def _calls(admin: redis.Redis) -> int:
    """The HMGET and EVALSHA commands the server executed (the append script runs no HMGET)."""
    stats = admin.info("commandstats")
    return sum(int(stats.get(f"cmdstat_{c}", {}).get("calls", 0)) for c in ("hmget", "evalsha"))


@pytest.mark.anyio
async def test_a_frame_reads_the_windows_embeddings_not_its_graphs(server: RedisServer) -> None:
    async with open_store(server.url) as store:
        for k in range(WINDOW + 2):
            await post(store, "s", k)
        full, lean = await store.get("s"), await store.get_window("s")
        assert full is not None and lean is not None
        assert [f.frame_index for f in lean.frames] == [f.frame_index for f in full.frames]
        for a, b in zip(lean.frames, full.frames, strict=True):
            assert a.embedding.tobytes() == b.embedding.tobytes() and len(a.nodes) == 0
            assert a.shift == b.shift
        assert (lean.collision_probability, lean.created_at, lean.updated_at) == (
            full.collision_probability, full.created_at, full.updated_at
        )  # fmt: skip
        for cached, stored in zip(lean.history(WINDOW), full.history(WINDOW), strict=True):
            assert cached.tobytes() == stored.tobytes()
        admin, sent_back = server.admin(), []
        for read in (store.get, store.get_window, None):
            before = int(admin.info("stats")["total_net_output_bytes"])
            if read is not None:
                await read("s")
            sent_back.append(int(admin.info("stats")["total_net_output_bytes"]) - before)
        full_b, lean_b = (b - sent_back[2] for b in sent_back[:2])  # less the INFO reply's bytes
        window_embeddings = WINDOW * (full.frames[0].embedding.nbytes + 4)  # and the shift
        assert lean_b < window_embeddings + 400 < full_b, sent_back


@pytest.mark.anyio
async def test_a_session_gone_while_its_frame_computed_starts_again_with_it(
    server: RedisServer,
) -> None:
    async with open_store(server.url, max_sessions_per_tenant=5) as store:
        one = TenantStore(store, "one")
        for k in range(3):
            await post(one, "s", k)
        state = await one.get_window("s")
        assert state is not None
        server.admin().delete(session_key(SHA_A, "one/s"))  # evicted meanwhile
        server.admin().delete(index_key(SHA_A, "one"))
        await one.put(
            state.with_frame(
                record(3), WINDOW, probability=0.5, uncertainty=0.2, uncertain=False, now=9.0
            )
        )
        again = await one.get("s")
        assert again is not None and [f.frame_index for f in again.frames] == [3]
        assert await store.tenant_count("one") == 1  # its index entry written again


# ---------------------------------------------------------------------- faults
@pytest.mark.anyio
async def test_an_unreachable_redis_is_store_unavailable(server: RedisServer) -> None:
    async with open_store(f"redis://127.0.0.1:{free_port()}/0", socket_timeout_s=0.5) as store:
        assert await store.ping() is False
        for call in (
            lambda: store.get("s"),
            lambda: store.reserve("s"),
            lambda: store.delete("s"),
            lambda: store.release("s"),
            lambda: store.count(),
            lambda: store.tenant_count("t"),
            lambda: store.recent("t/", 10),
        ):
            with pytest.raises(StoreUnavailable) as refused:
                await call()
            assert refused.value.kind.status == 503
            assert refused.value.headers["Retry-After"] == "1"


FRAMES = [frame_json(f) for f in random_sequence(11, 6)]


def frame(index: int) -> dict[str, Any]:
    return {**FRAMES[index % len(FRAMES)], "frame_index": index}


def test_two_apps_share_sessions_and_a_redis_outage_is_503_then_recovers(
    server: RedisServer, make_client: Callable[..., Any]
) -> None:
    one, two = make_client(session_store=server.url), make_client(session_store=server.url)
    assert one.post("/v1/sessions/s/frames", json=frame(0)).status_code == 200
    assert two.post("/v1/sessions/s/frames", json=frame(1)).status_code == 200  # "another replica"
    replay = one.post("/v1/sessions/s/frames", json=frame(1))
    assert replay.status_code == 409 and replay.json()["last_frame_index"] == 1
    assert one.get("/v1/sessions/s").json()["window"]["frames"] == 2
    assert one.get("/health/ready").status_code == 200

    server.stop()
    down = one.post("/v1/sessions/s/frames", json=frame(2))
    assert down.status_code == 503, down.text
    assert down.headers["Retry-After"] == "1"
    assert down.json()["type"] == "urn:curve:problem:store-unavailable"
    assert one.get("/v1/sessions/s").status_code == 503
    assert one.get("/health/ready").status_code == 503
    assert one.post("/v1/predict", json={"frames": [frame(0), frame(1)]}).status_code == 200

    server.start()  # no persistence: it comes back empty, and the same clients recover
    assert one.get("/health/ready").status_code == 200
    assert one.post("/v1/sessions/s/frames", json=frame(0)).status_code == 200
    assert two.post("/v1/sessions/s/frames", json=frame(1)).status_code == 200


# ---------------------------------------------------------------------- exact frame indices
BIG = (2**53, 2**53 + 1, 10**17, 10**17 + 1, 2**62, 2**62 + 1, 2**63 - 2, 2**63 - 1)


def big_index_answers(client: Any) -> list[tuple[int, int | None]]:
    """Status and ``last_frame_index`` of each frame of a session walking up to 2^63 - 1, each
    index once accepted and once replayed (then one past the schema's bound)."""
    answers = []
    for index in BIG:
        for _ in range(2):
            r = client.post("/v1/sessions/big/frames", json=frame(index))
            answers.append((r.status_code, r.json().get("last_frame_index")))
    r = client.post("/v1/sessions/big/frames", json=frame(2**63))
    answers.append((r.status_code, None))
    answers.append((200, client.get("/v1/sessions/big").json()["last_frame_index"]))
    return answers


def test_frame_indices_up_to_2_63_compare_exactly_on_both_stores(
    server: RedisServer, make_client: Callable[..., Any]
) -> None:
    expected = [a for index in BIG for a in ((200, None), (409, index))]
    expected += [(422, None), (200, 2**63 - 1)]
    memory = big_index_answers(make_client())
    shared = big_index_answers(make_client(session_store=server.url))
    assert memory == expected
    assert shared == expected
    (stored,) = server.admin().keys("*{default/big}")
    assert server.admin().hget(stored, "last") == str(2**63 - 1).encode()  # digits, no exponent


@pytest.mark.anyio
@pytest.mark.parametrize("last", [2**53 + 1, 10**17 + 1, 2**63 - 1])
async def test_the_append_refuses_a_big_index_one_below_the_stored_one(
    server: RedisServer, last: int
) -> None:
    """Another process stored ``last``; this one's ``last - 1`` (one the double rounds to the
    same value) must be refused by the script itself, with the exact last index."""
    async with open_store(server.url) as other, open_store(server.url) as this:
        await post(other, "s", last)
        stale = SessionState.new("s", this.now()).with_frame(
            record(last - 1), WINDOW, probability=0.5, uncertainty=0.2, uncertain=False, now=1.0
        )
        with pytest.raises(FrameOutOfOrder) as refused:
            await this.put(stale)
        assert refused.value.extensions["last_frame_index"] == last
        state = await this.get("s")
        assert state is not None and [f.frame_index for f in state.frames] == [last]
