"""The in-process store, and the records it keeps round-tripping exactly."""

from __future__ import annotations

import asyncio
import re
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pydantic
import pytest

from service.errors import SessionBusy, SessionCapacityExceeded
from service.settings import Settings
from service.store.base import SessionState, StoreLimits
from service.store.codec import CodecError, frame_from_bytes, frame_to_bytes
from service.store.memory import MemoryStore
from service.store.scripts import LuaScript, load
from tests.service.helpers import FakeClock, record


def state(session_id: str, frames: int, now: float = 0.0, capacity: int = 4) -> SessionState:
    s = SessionState.new(session_id, now)
    for k in range(frames):
        s = s.with_frame(
            record(k), capacity, probability=0.5, uncertainty=0.3, uncertain=False, now=now
        )
    return s


def test_records_survive_the_byte_codec_exactly() -> None:
    frames = [*state("a", 3).frames, replace(record(7), timestamp=None)]
    for original in frames:
        raw = frame_to_bytes(original)
        restored = frame_from_bytes(raw)
        for name in ("nodes", "edges", "embedding"):
            got, want = getattr(restored, name), getattr(original, name)
            assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), name
        assert (restored.frame_index, restored.timestamp, restored.width, restored.height) == (
            original.frame_index, original.timestamp, original.width, original.height
        )  # fmt: skip
        assert restored.nbytes == original.nbytes
        for broken in (raw[:-1], raw + b"x", bytes([9]) + raw[1:], b""):
            with pytest.raises(CodecError):
                frame_from_bytes(broken)


def test_records_are_read_only() -> None:
    frame = record(0)
    for block in (frame.nodes, frame.edges, frame.embedding):
        with pytest.raises(ValueError, match="read-only"):
            block[0] = block[1]


def test_the_window_keeps_the_last_T_frames_and_their_history() -> None:
    s = state("a", 6, capacity=4)
    assert [f.frame_index for f in s.frames] == [2, 3, 4, 5]
    history = s.history(4)  # what the next frame's window keeps: the last 3
    np.testing.assert_array_equal(history.embeddings[:, 0], [3, 4, 5])
    np.testing.assert_array_equal(history.shifts, [f.shift for f in s.frames[1:]])
    assert state("b", 1).history(4).embeddings.shape == (1, 3)
    assert state("c", 2).history(1).embeddings.shape[0] == 0
    with pytest.raises(ValueError):
        s.frames[0].embedding[0] = 1.0  # cached embeddings are read-only


@pytest.mark.anyio
async def test_ttl_lru_and_capacity() -> None:
    clock, evicted = FakeClock(), []
    store = MemoryStore(
        StoreLimits(ttl_s=10, max_sessions=2, min_idle_s=3), on_evict=evicted.append, clock=clock
    )
    await store.put(state("a", 1, clock()))
    clock.advance(2)
    await store.put(state("b", 1, clock()))
    clock.advance(2)
    await store.reserve("a")  # exists: nothing to do
    await store.reserve("c")  # evicts a, the least recently posted, idle 4 s
    assert evicted == ["capacity"]
    assert await store.get("a") is None
    await store.put(state("c", 1, clock()))
    with pytest.raises(SessionCapacityExceeded):
        await store.reserve("d")  # b was posted 2 s ago, c just now: both live
    clock.advance(11)
    assert await store.sweep() == 2
    assert evicted == ["capacity", "ttl", "ttl"]
    assert await store.count() == 0
    assert await store.ping()


@pytest.mark.anyio
async def test_reserve_skips_locked_sessions() -> None:
    clock = FakeClock()
    store = MemoryStore(StoreLimits(ttl_s=100, max_sessions=1), clock=clock)
    await store.put(state("a", 1, clock()))
    clock.advance(5)
    async with store.lock("a"):
        with pytest.raises(SessionCapacityExceeded):
            await store.reserve("b")
    await store.reserve("b")
    assert await store.get("a") is None


@pytest.mark.anyio
async def test_lock_serialises_and_bounds_waiters() -> None:
    store = MemoryStore(StoreLimits(ttl_s=100, max_sessions=10, max_pending=1))
    order: list[str] = []

    async def hold(name: str, release: asyncio.Event) -> None:
        async with store.lock("s"):
            order.append(f"{name}+")
            await release.wait()
            order.append(f"{name}-")

    first, second = asyncio.Event(), asyncio.Event()
    t1 = asyncio.create_task(hold("1", first))
    await asyncio.sleep(0)
    t2 = asyncio.create_task(hold("2", second))
    await asyncio.sleep(0)
    with pytest.raises(SessionBusy):
        async with store.lock("s"):
            pass
    async with store.lock("other"):  # other sessions are independent
        pass
    first.set()
    second.set()
    await asyncio.gather(t1, t2)
    assert order == ["1+", "1-", "2+", "2-"]
    assert len(store._locks) == 0  # no entry left behind


@pytest.mark.anyio
async def test_byte_budget_evicts_the_least_recently_used_and_tracks_bytes() -> None:
    clock, evicted = FakeClock(), []
    per_session = state("x", 3).nbytes
    limits = StoreLimits(ttl_s=100, max_sessions=100, min_idle_s=3, max_bytes=2 * per_session)
    store = MemoryStore(limits, on_evict=evicted.append, clock=clock)
    await store.put(state("a", 3, clock()))
    clock.advance(2)
    await store.put(state("b", 3, clock()))
    assert store.nbytes == 2 * per_session and evicted == []
    clock.advance(2)
    await store.reserve("c")  # the budget is full: a, idle longest, goes
    assert evicted == ["capacity"] and await store.get("a") is None
    await store.put(state("c", 3, clock()))
    assert store.nbytes == 2 * per_session
    with pytest.raises(SessionCapacityExceeded):
        await store.reserve("d")  # b (idle 2 s) and c (0 s) are both live
    assert await store.delete("c") and store.nbytes == per_session


@pytest.mark.anyio
async def test_tenant_views_of_one_store_never_meet() -> None:
    from service.store.base import TenantStore

    clock = FakeClock()
    store = MemoryStore(StoreLimits(ttl_s=100, max_sessions=10), clock=clock)
    one, two = TenantStore(store, "one"), TenantStore(store, "two")
    await one.put(state("car", 2, clock()))
    assert await two.get("car") is None and not await two.delete("car")
    got = await one.get("car")
    assert got is not None and got.session_id == "car"  # the client's own id comes back
    await two.put(state("car", 1, clock()))
    assert len((await one.get("car")).frames) == 2 and len((await two.get("car")).frames) == 1
    assert await store.count() == 2


# ---------------------------------------------------------------------- the limits, built once
def test_the_limits_come_from_the_settings_once_and_are_checked() -> None:
    limits = StoreLimits.from_settings(
        Settings(session_ttl_s=30, tenant_max_sessions=0, max_session_bytes=0, retry_after_s=2)
    )
    assert (limits.ttl_s, limits.max_sessions_per_tenant, limits.max_bytes) == (30, None, None)
    assert (limits.retry_after_s, limits.admission_s) == (2, Settings().request_timeout_s)
    for bad in (dict(ttl_s=0), dict(max_pending=0), dict(max_sessions_per_tenant=0)):
        with pytest.raises(ValueError):
            StoreLimits(**{"ttl_s": 10, "max_sessions": 1, **bad})


# ---------------------------------------------------------------------- the Lua scripts' names
@pytest.mark.parametrize("name", ["append", "admit"])
def test_each_shipped_script_declares_its_keys_and_arguments(name: str) -> None:
    script = load(name)
    assert script.keys and script.args
    code = "\n".join(line.split("--")[0] for line in script.source.splitlines())
    used = {int(k) for k in re.findall(r"KEYS\[(\d+)\]", code)}
    assert used == set(range(1, len(script.keys) + 1))  # every key it touches, declared
    assert "redis.call('" in code and not re.search(r"\.\. *KEYS|KEYS\[\d+\] *\.\.", code)


def test_the_wheel_ships_every_script() -> None:
    """setuptools packages only the data files ``package-data`` names."""
    root = Path(__file__).resolve().parents[3]
    shipped = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = shipped["package-data"]["service"]
    scripts = sorted((root / "service").glob("store/lua/*.lua"))
    assert {p.stem for p in scripts} >= {"append", "admit"}
    assert all(any(p.relative_to(root / "service").match(g) for g in patterns) for p in scripts)


def test_a_script_is_called_by_its_declared_names_only() -> None:
    script = LuaScript.parse("demo", "-- KEYS: session\n-- ARGV: index rest...\nreturn ARGV[1]\n")
    assert (script.keys, script.args, script.variadic) == (("session",), ("index",), "rest")
    assert script.bind({"session": "k"}, {"index": 3}, ["a", "b"]) == (["k"], [3, "a", "b"])
    with pytest.raises(ValueError, match="takes arguments index; got frame_index"):
        script.bind({"session": "k"}, {"frame_index": 3})
    with pytest.raises(ValueError, match="takes keys session; got index"):
        script.bind({"index": "k"}, {"index": 3})
    with pytest.raises(ValueError, match="declares no"):
        LuaScript.parse("bare", "return 1\n")


@pytest.mark.parametrize(
    "url",
    ["redis://h:6379/0", "rediss://h:6380/1", "redis+cluster://h:7000", "rediss+cluster://h:7000"],
)
def test_the_store_url_picks_one_redis_or_a_cluster_by_its_scheme(url: str) -> None:
    assert Settings(session_store=url).session_store == url  # parsed only, never connected


@pytest.mark.parametrize("url", ["cluster://h:7000", "redis-cluster://h:7000", "h:6379"])
def test_an_unknown_store_url_is_refused_with_the_schemes_it_takes(url: str) -> None:
    with pytest.raises(pydantic.ValidationError, match="redis\\+cluster://host:port"):
        Settings(session_store=url)
