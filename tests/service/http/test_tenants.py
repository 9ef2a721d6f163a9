"""Tenants: keys from a file, a per-tenant session quota, protected docs and metrics."""

from __future__ import annotations

import asyncio
import hashlib
import logging
from pathlib import Path

import pytest

from service.auth import KeyConfigError, Tenants
from service.errors import TenantQuotaExceeded
from service.main import create_app
from service.settings import Settings
from service.store.base import StoreLimits
from service.store.memory import MemoryStore
from tests.service.helpers import FakeClock, Gate, frame, running, sample, until

ONE, TWO = {"X-API-Key": "key-one"}, {"Authorization": "Bearer key-two"}
DOCS = ("/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json")
PROBES = ("/health/live", "/health/ready", "/v2/health/live")


def key_file(tmp_path: Path, text: str | bytes) -> Path:
    path = tmp_path / "keys.txt"
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def assert_unauthorized(response, path: str) -> None:
    assert response.status_code == 401, (path, response.text)
    assert response.json()["type"] == "urn:curve:problem:unauthorized"
    assert response.headers["www-authenticate"].startswith('Bearer realm="curve"')


# --------------------------------------------------------------------------- key file
def test_keys_from_a_file_and_the_environment_are_merged(make_client, tmp_path: Path) -> None:
    path = key_file(
        tmp_path,
        "\ufeffzero=key-zero\n# staging keys\n\ntwo=key-two\n  key-three  \r\n# key-four\n"
        "hash=k#5\n",
    )
    client = make_client(api_keys=("one=key-one",), api_key_file=path)
    keys = ("key-zero", "key-two", "key-three", "k#5")  # a BOM is no part of the first key
    for headers in (ONE, *({"X-API-Key": k} for k in keys)):
        assert client.get("/v1/model", headers=headers).status_code == 200, headers
    for wrong in ("key-four", "# key-four", "two=key-two", "staging keys"):
        assert_unauthorized(client.get("/v1/model", headers={"X-API-Key": wrong}), wrong)
    # A file key is a tenant of its own: one's session is absent for two.
    assert client.post("/v1/sessions/car/frames", json=frame(0), headers=ONE).status_code == 200
    assert client.get("/v1/sessions/car", headers=TWO).status_code == 404
    assert client.get("/v1/sessions/car", headers=ONE).status_code == 200


def test_only_digests_of_the_keys_are_kept() -> None:
    tenants = Tenants.parse(["one=the-secret-key", "other-secret"])
    other = "sha256:" + hashlib.sha256(b"other-secret").hexdigest()[:16]
    assert tenants.names == ("one", other)
    assert all(len(digest) == 32 for digest, _ in tenants.keys)
    held = repr(tenants).encode() + b"".join(d for d, _ in tenants.keys)
    assert b"the-secret-key" not in held and b"other-secret" not in held
    assert tenants.identify(b"the-secret-key") == "one"
    assert tenants.identify(b"other-secret") == other
    assert tenants.identify(b"the-secret-ke") is None and tenants.identify(b"") is None


def test_a_bare_keys_tenant_is_its_own_whatever_its_place_in_the_list() -> None:
    """Replicas with different lists (a key being revoked on some) agree on every key's tenant,
    and never give one key's tenant to another."""
    a = Tenants.parse(["kOne", "kTwo", "named=kThree"])
    b = Tenants.parse(["kTwo"])
    c = Tenants.parse(["named=kThree", "kTwo", "kOne"])
    assert a.identify(b"kTwo") == b.identify(b"kTwo") == c.identify(b"kTwo")
    assert a.identify(b"kOne") == c.identify(b"kOne") != a.identify(b"kTwo")
    assert b.identify(b"kOne") is None
    assert a.identify(b"kThree") == c.identify(b"kThree") == "named"


def test_duplicate_credentials_are_400_before_anything_is_read(make_client) -> None:
    client = make_client(api_keys=("one=key-one", "key-two"))
    ambiguous = {
        "two X-API-Key": [("X-API-Key", "key-two"), ("X-API-Key", "key-one")],
        "the same key twice": [("X-API-Key", "key-one"), ("X-API-Key", "key-one")],
        "two Authorization": [("Authorization", "Bearer key-one"), ("Authorization", "Bearer x")],
        "X-API-Key and Bearer": [("X-API-Key", "key-one"), ("Authorization", "Bearer key-one")],
    }
    for case, headers in ambiguous.items():
        for method, path in (("POST", "/v1/sessions/dup/frames"), ("GET", "/v2/models/curve")):
            response = client.request(method, path, json=frame(0), headers=headers)
            assert response.status_code == 400, (case, path, response.text)
            assert response.headers["content-type"] == "application/problem+json"
            assert response.json()["type"] == "urn:curve:problem:bad-request"
            challenge = response.headers["www-authenticate"]
            assert challenge == 'Bearer realm="curve", error="invalid_request"', case
    assert client.get("/v1/sessions/dup", headers=ONE).status_code == 404  # nothing was created
    # One key, and a scheme that is not ours (a proxy's own), is one credential.
    other_scheme = [("X-API-Key", "key-one"), ("Authorization", "Basic cHJveHk6cGFzcw==")]
    assert client.get("/v1/model", headers=other_scheme).status_code == 200
    # Open paths need no key, so their headers are not read.
    assert client.get("/health/ready", headers=ambiguous["two X-API-Key"]).status_code == 200


def test_without_keys_duplicate_headers_mean_nothing(client) -> None:
    headers = [("X-API-Key", "a"), ("X-API-Key", "b")]
    assert client.get("/v1/model", headers=headers).status_code == 200


def test_a_non_ascii_key_matches_its_utf8_bytes(make_client) -> None:
    client = make_client(api_keys=("clé-ünïcode",))
    key = "clé-ünïcode".encode()
    assert client.get("/v1/model", headers={"X-API-Key": key}).status_code == 200
    assert client.get("/v1/model", headers={"Authorization": b"Bearer " + key}).status_code == 200


@pytest.mark.parametrize(
    ("env_keys", "file_text", "message"),
    [
        (("one=s3cret-a",), "two=s3cret-a\n", "keys.txt line 1: the same key as CURVE_API_KEYS"),
        ((), "s3cret-a\n# c\ns3cret-a\n", "keys.txt line 3: the same key as CURVE_API_KEY_FILE"),
        (("one=s3cret-a",), "one=s3cret-b\n", "line 1: the same tenant name as CURVE_API_KEYS"),
        ((), "\nsha256:0123=s3cret-b\n", "line 2: names starting with 'sha256:' are for bare"),
        ((), "a/b=s3cret-a\n", "line 1: a tenant name is 1-64 characters"),
        ((), "empty=\n", "line 1: the key is empty"),
        (("s3cret-a",), "# only a comment\n\n", "no keys in it"),
        ((), b"k\xff\xfes3cret-a\n", "not UTF-8 text"),
    ],
)
def test_a_bad_key_configuration_stops_startup(
    make_settings, tmp_path: Path, env_keys, file_text, message: str
) -> None:
    settings = make_settings(api_keys=env_keys, api_key_file=key_file(tmp_path, file_text))
    with pytest.raises(KeyConfigError, match=message) as error:
        create_app(settings)
    assert "s3cret" not in str(error.value)  # where the entry is, never what the key is


def test_an_unreadable_key_file_stops_startup(make_settings, tmp_path: Path) -> None:
    with pytest.raises(KeyConfigError, match="cannot read it"):
        create_app(make_settings(api_key_file=tmp_path / "missing.txt"))
    with pytest.raises(KeyConfigError, match="cannot read it"):
        create_app(make_settings(api_key_file=tmp_path))  # a directory


def test_keys_are_never_logged(make_client, tmp_path: Path, caplog) -> None:
    caplog.set_level(logging.DEBUG)
    path = key_file(tmp_path, "two=s3cret-two\ns3cret-bare\n")
    client = make_client(api_keys=("one=s3cret-one",), api_key_file=path)
    client.get("/v1/model", headers={"X-API-Key": "s3cret-one"})
    client.get("/v1/model", headers={"X-API-Key": "s3cret-wrong"})
    assert "3 tenants (one, two, 1 unnamed)" in caplog.text
    assert "s3cret" not in caplog.text
    assert hashlib.sha256(b"s3cret-bare").hexdigest()[:8] not in caplog.text  # nor its digest


def test_tenant_settings_from_the_environment(monkeypatch, tmp_path: Path) -> None:
    path = key_file(tmp_path, "k1\n")
    for name, value in {
        "CURVE_API_KEY_FILE": str(path),
        "CURVE_TENANT_MAX_SESSIONS": "5",
        "CURVE_PROTECT_DOCS": "false",
        "CURVE_PROTECT_METRICS": "true",
    }.items():
        monkeypatch.setenv(name, value)
    settings = Settings()
    assert settings.api_key_file == path and settings.tenant_max_sessions == 5
    assert not settings.protect_docs and settings.protect_metrics
    defaults = Settings.model_fields
    assert defaults["tenant_max_sessions"].default == 0  # no quota but CURVE_MAX_SESSIONS
    assert defaults["protect_docs"].default is True and defaults["protect_metrics"].default is False


# --------------------------------------------------------------------------- docs and metrics
@pytest.mark.parametrize("protect_docs", [True, False])
@pytest.mark.parametrize("protect_metrics", [True, False])
def test_docs_and_metrics_protection(make_client, protect_docs, protect_metrics) -> None:
    client = make_client(
        api_keys=("one=key-one",), protect_docs=protect_docs, protect_metrics=protect_metrics
    )
    for paths, protected in ((DOCS, protect_docs), (("/metrics",), protect_metrics)):
        for path in paths:
            anonymous = client.get(path)
            if protected:
                assert_unauthorized(anonymous, path)
                assert_unauthorized(client.get(path, headers={"X-API-Key": "nope"}), path)
            else:
                assert anonymous.status_code == 200, path
            assert client.get(path, headers=ONE).status_code == 200, path
    for path in PROBES:  # the orchestrator's probes never need a key
        assert client.get(path).status_code == 200, path


def test_by_default_keys_close_the_docs_and_leave_metrics_to_the_scraper(make_client) -> None:
    client = make_client(api_keys=("one=key-one",))
    for path in DOCS:
        assert_unauthorized(client.get(path), path)
    assert client.get("/metrics").status_code == 200
    # Without keys nothing is protected, whatever the switches say.
    open_client = make_client(protect_docs=True, protect_metrics=True)
    for path in (*DOCS, "/metrics", "/v1/model"):
        assert open_client.get(path).status_code == 200, path


# --------------------------------------------------------------------------- session quota
def test_a_tenant_at_its_quota_gets_429_and_others_are_unaffected(make_client) -> None:
    client = make_client(api_keys=("one=key-one", "two=key-two"), tenant_max_sessions=2)
    post = client.post
    for sid in ("a", "b"):
        assert post(f"/v1/sessions/{sid}/frames", json=frame(0), headers=ONE).status_code == 200
    refused = post("/v1/sessions/c/frames", json=frame(0), headers=ONE)
    assert refused.status_code == 429
    assert refused.headers["content-type"] == "application/problem+json"
    assert refused.headers["retry-after"] == "1"
    assert refused.json()["type"] == "urn:curve:problem:tenant-quota"
    assert client.get("/v1/sessions/c", headers=ONE).status_code == 404  # nothing was created
    # Its existing sessions go on; another tenant creates sessions as usual.
    assert post("/v1/sessions/a/frames", json=frame(1), headers=ONE).status_code == 200
    for sid in ("a", "c"):
        assert post(f"/v1/sessions/{sid}/frames", json=frame(0), headers=TWO).status_code == 200
    # Deleting a session frees its slot.
    assert client.delete("/v1/sessions/b", headers=ONE).status_code == 204
    assert post("/v1/sessions/c/frames", json=frame(0), headers=ONE).status_code == 200
    text = client.get("/metrics").text
    assert sample(None, text, "curve_requests_rejected_total", reason="tenant_quota") == 1
    assert sample(None, text, "curve_sessions_active") == 4


def test_an_expired_session_frees_its_slot(make_client, clock: FakeClock) -> None:
    client = make_client(tenant_max_sessions=1, session_ttl_s=30, retry_after_s=4)
    assert client.post("/v1/sessions/a/frames", json=frame(0)).status_code == 200
    refused = client.post("/v1/sessions/b/frames", json=frame(0))  # no keys: one tenant
    assert refused.status_code == 429 and refused.headers["retry-after"] == "4"
    clock.advance(31)
    assert client.post("/v1/sessions/b/frames", json=frame(0)).status_code == 200


def test_a_tenant_at_its_quota_never_evicts_another_tenants_session(
    make_client, clock: FakeClock
) -> None:
    client = make_client(
        api_keys=("one=key-one", "two=key-two"),
        max_sessions=3,
        session_min_idle_s=5,
        tenant_max_sessions=2,
    )
    assert client.post("/v1/sessions/x/frames", json=frame(0), headers=TWO).status_code == 200
    for sid in ("a", "b"):
        response = client.post(f"/v1/sessions/{sid}/frames", json=frame(0), headers=ONE)
        assert response.status_code == 200
    clock.advance(60)  # every session is idle: capacity would push out x, the oldest
    refused = client.post("/v1/sessions/c/frames", json=frame(0), headers=ONE)
    assert refused.status_code == 429
    assert refused.json()["type"] == "urn:curve:problem:tenant-quota"
    assert client.get("/v1/sessions/x", headers=TWO).status_code == 200
    text = client.get("/metrics").text
    assert sample(None, text, "curve_sessions_evicted_total", reason="capacity") == 0


@pytest.mark.anyio
async def test_new_sessions_racing_against_the_quota_admit_exactly_the_quota(
    make_settings,
) -> None:
    quota, racing = 3, 12
    app = create_app(
        make_settings(api_keys=("one=key-one", "two=key-two"), tenant_max_sessions=quota)
    )
    async with running(app) as client:
        store: MemoryStore = app.state.store
        gate = Gate(app)  # nothing finishes: every admitted session stays reserved
        ones = [
            asyncio.create_task(
                client.post(f"/v1/sessions/s{i}/frames", json=frame(0), headers=ONE)
            )
            for i in range(racing)
        ]
        two = asyncio.create_task(client.post("/v1/sessions/s0/frames", json=frame(0), headers=TWO))

        # Every request of one is either admitted (reserved) or already answered.
        async def admitted_or_answered() -> bool:
            return await store.tenant_count("one") + sum(t.done() for t in ones) == racing

        await until(admitted_or_answered)
        assert await store.tenant_count("one") == quota
        refused = [t.result() for t in ones if t.done()]
        assert len(refused) == racing - quota
        assert all(r.status_code == 429 for r in refused)
        assert all(r.json()["type"] == "urn:curve:problem:tenant-quota" for r in refused)
        gate.opened.set()
        answers = await asyncio.gather(*ones)
        assert sorted(r.status_code for r in answers) == [200] * quota + [429] * (racing - quota)
        assert (await two).status_code == 200
        admitted = {f"s{i}" for i, r in enumerate(answers) if r.status_code == 200}
        for i in range(racing):
            got = await client.get(f"/v1/sessions/s{i}", headers=ONE)
            assert got.status_code == (200 if f"s{i}" in admitted else 404)
        assert await store.tenant_count("one") == quota and await store.tenant_count("two") == 1
        text = (await client.get("/metrics")).text
        rejected = sample(None, text, "curve_requests_rejected_total", reason="tenant_quota")
        assert rejected == racing - quota
        assert sample(None, text, "curve_sessions_evicted_total", reason="capacity") == 0


@pytest.mark.anyio
async def test_a_failed_first_frame_gives_its_quota_slot_back(make_settings) -> None:
    app = create_app(make_settings(tenant_max_sessions=1))
    async with running(app) as client:
        gate = Gate(app)
        timed_out = await client.post(
            "/v1/sessions/a/frames", json=frame(0), headers={"X-Request-Timeout": "0.05"}
        )
        assert timed_out.status_code == 503  # its reservation was released
        assert await app.state.store.tenant_count("default") == 0
        gate.opened.set()
        assert (await client.post("/v1/sessions/b/frames", json=frame(0))).status_code == 200


@pytest.mark.anyio
async def test_the_per_tenant_count_follows_every_way_in_and_out() -> None:
    from service.store.base import SessionState, TenantStore

    clock = FakeClock()
    store = MemoryStore(
        StoreLimits(ttl_s=10, max_sessions=3, max_sessions_per_tenant=2), clock=clock
    )
    one, two = TenantStore(store, "one"), TenantStore(store, "two")

    def state(sid: str) -> SessionState:
        return SessionState.new(sid, clock())

    await one.reserve("a")
    await one.put(state("a"))  # the reservation becomes the session
    await one.put(state("a"))  # an update is no new session
    await two.put(state("x"))  # stored without a reservation
    assert (await store.tenant_count("one"), await store.tenant_count("two")) == (1, 1)
    await one.reserve("b")
    await one.release("b")
    await one.release("b")  # twice: counted once
    assert await store.tenant_count("one") == 1
    await one.reserve("b")
    with pytest.raises(TenantQuotaExceeded, match="CURVE_TENANT_MAX_SESSIONS"):
        await one.reserve("c")
    await one.put(state("b"))
    assert await one.delete("a") and await store.tenant_count("one") == 1
    clock.advance(11)
    assert await store.sweep() == 2  # b and x expire
    assert (await store.tenant_count("one"), await store.tenant_count("two")) == (0, 0)
    with pytest.raises(ValueError, match="max_sessions_per_tenant"):
        StoreLimits(ttl_s=10, max_sessions=3, max_sessions_per_tenant=0)
