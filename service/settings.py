"""Service settings: every knob is a ``CURVE_*`` environment variable with a safe default."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationInfo, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

# The shipped checkpoint, next to the package (the repository's weights/ folder).
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "weights" / "curve-v3"


class Settings(BaseSettings):
    """Configuration of one service process (SPEC §4); read from ``CURVE_*`` variables."""

    model_config = SettingsConfigDict(env_prefix="CURVE_", extra="ignore", frozen=True)

    # --- network and model -------------------------------------------------------------------
    host: str = Field("127.0.0.1", description="bind address")
    port: int = Field(8000, ge=0, le=65535, description="bind port")
    checkpoint: Path = Field(
        DEFAULT_CHECKPOINT,
        description="checkpoint stem (or its `.json`); the default is the shipped one",
    )
    checkpoint_sha256: str | None = Field(
        None,
        description="when set, start-up refuses weights whose sha256 differs (pinning: the hash "
        "beside the weights catches corruption, this catches substitution)",
    )
    session_store: str = Field(
        "memory",
        description="`memory` (in-process), a `redis://host:port/db` URL (`rediss://`: TLS): "
        "sessions in one Redis, or a `redis+cluster://host:port` URL (`rediss+cluster://`) naming "
        "any node of a Redis Cluster: sessions spread over its masters by hash slot; shared by "
        "every process that names it (`service/store/redis.py`)",
    )
    session_store_replicas: int = Field(
        0,
        ge=0,
        description="with Redis: replicas that must confirm each frame (`WAIT`) before it is "
        "acknowledged, so a failover loses no acknowledged frame; fewer within "
        "`CURVE_SESSION_STORE_WAIT_MS`: 503 (a shard without a live replica refuses frames); "
        "0: acknowledged once its master applied it",
    )
    session_store_wait_ms: int = Field(
        500,
        ge=1,
        le=1900,
        description="how long a frame waits for `CURVE_SESSION_STORE_REPLICAS` replicas (below "
        "the store's 2 s socket timeout)",
    )
    workers: int = Field(
        1,
        ge=1,
        description="worker processes of `curve serve` on one listening socket, each with its "
        "own model, inference thread and `/metrics`; more than 1 needs a shared "
        "`CURVE_SESSION_STORE` (`redis://`), and is refused with `memory` "
        "(`service/server.py`)",
    )
    api_keys: Annotated[tuple[str, ...], NoDecode] = Field(
        (),
        description="comma-separated keys, each a tenant (`name=key`, or a bare key, whose "
        "tenant is named `sha256:` and 16 hex digits of its digest, the same on every replica "
        "whatever the list); when set, `/v1/*` and `/v2/models/*` need one `X-API-Key: <key>` "
        "or `Authorization: Bearer <key>` (401 without or wrong, 400 with two, before the body "
        "is read), and each tenant sees only its own sessions; unset: no authentication",
    )

    # --- sessions ----------------------------------------------------------------------------
    session_ttl_s: float = Field(
        300.0, gt=0, description="idle time (no frame posted) after which a session is evicted"
    )
    max_sessions: int = Field(
        10_000, ge=1, description="capacity; a new session evicts the least recently used one"
    )
    session_min_idle_s: float = Field(
        5.0,
        ge=0,
        description="a session posted to more recently is never evicted for capacity; "
        "a new session then gets 503",
    )
    max_session_bytes: int = Field(
        256 * 2**20,
        ge=0,
        description="memory budget of all sessions' records, bytes (frames' node, edge and "
        "embedding blocks); over it the least recently used idle session is evicted; 0: none",
    )
    session_max_pending: int = Field(
        8, ge=1, description="requests that may wait for one session; beyond: 429"
    )

    # --- tenants (service/auth.py) -----------------------------------------------------------
    api_key_file: Path | None = Field(
        None,
        description="file of API keys, one a line (`name=key` or a bare key; blank lines and "
        "lines starting with `#` ignored), merged with `CURVE_API_KEYS`; a duplicate key or "
        "name, an unreadable file or one without keys stops start-up",
    )
    tenant_max_sessions: int = Field(
        0,
        ge=0,
        description="sessions one tenant may hold (stored or being created); a new one beyond "
        "gets 429 `tenant-quota` and never evicts another tenant's session; 0: no limit but "
        "`CURVE_MAX_SESSIONS`",
    )
    protect_docs: bool = Field(
        True,
        description="with keys set, `/docs`, `/redoc` and `/openapi.json` need a key too (the "
        "contract is also `openapi.yaml`; false opens them to a browser)",
    )
    protect_metrics: bool = Field(
        False,
        description="with keys set, `/metrics` needs a key too (off: Prometheus scrapes from "
        "inside; it holds aggregate counts, no session data)",
    )

    # --- input limits ------------------------------------------------------------------------
    max_detections: int = Field(128, ge=0, description="detections per frame (anchors not counted)")
    max_body_bytes: int = Field(1_048_576, ge=1024, description="request body limit (413)")
    bbox_tolerance: float = Field(
        0.02,
        ge=0,
        le=1,
        description="how far (fraction of the image) a box may stick out; it is then clipped",
    )

    # --- inference worker --------------------------------------------------------------------
    torch_threads: int = Field(
        1, ge=1, description="torch intra-op threads of the one inference thread"
    )
    model_backend: Literal["torchscript", "aoti", "fused", "eager"] = Field(
        "torchscript",
        description="how the model runs (`curve_core/model/compiled.py`, each equal to the "
        "eager model within 1e-5): `torchscript`, its inference path scripted and frozen; "
        "`aoti`, the same compiled by AOTInductor (needs a C++ compiler; the first start "
        "builds for tens of seconds, then loads from `~/.cache/curve/aoti`); `fused`, the "
        "inference path uncompiled; `eager`, the reference model. A checkpoint without an "
        "inference path, or a build that fails, falls back with the reason logged",
    )
    queue_max_size: int = Field(64, ge=1, description="inference jobs that may wait; beyond: 503")
    request_timeout_s: float = Field(
        10.0,
        gt=0,
        description="one deadline per request: the session lock wait, the queue and the compute; "
        "a client's `X-Request-Timeout` header (seconds) can only shorten it; past it: 503, "
        "and the frame is not applied",
    )
    batch_max_size: int = Field(
        8,
        ge=1,
        description="cross-session batching: most jobs per model call (1: none); a batch takes "
        "what waits in the queue, so an idle server still answers each frame alone",
    )
    batch_max_wait_ms: float = Field(
        0.0, ge=0, description="how long the worker waits to fill a batch (0: never waits)"
    )
    retry_after_s: int = Field(1, ge=1, description="`Retry-After` of 429/503 answers")

    # --- uncertainty drift -------------------------------------------------------------------
    drift_window: int = Field(
        500, ge=10, description="recent uncertainties compared with the checkpoint's reference"
    )
    drift_min_samples: int = Field(
        200,
        ge=1,
        description="predictions needed before drift is evaluated (200: 20 sessions of 10 frames, "
        "2 effective values per PSI bin)",
    )
    drift_psi_threshold: float = Field(
        0.25,
        gt=0,
        description="`curve_uncertainty_drift_detected` is 1 above this PSI (0.25: a large shift) "
        "and above its critical value for the window's effective size",
    )
    drift_ks_threshold: float = Field(
        0.2,
        gt=0,
        description="... or above this Kolmogorov-Smirnov distance (and its critical value)",
    )
    drift_bins: int = Field(
        10, ge=2, description="equal-frequency bins of the reference over which PSI is taken"
    )
    drift_frames_per_sample: float | None = Field(
        None,
        ge=1,
        description="consecutive predictions of a session worth one independent value (a "
        "window of n is worth n / this); unset: the reference's measured `frames_per_sample` "
        "(about T for sessions of T frames), else 10",
    )
    drift_alpha: float = Field(
        1e-3,
        gt=0,
        lt=1,
        description="false-alarm level of one drift evaluation, split (Bonferroni) between the "
        "uncertainty's PSI/KS test and the collision probability's mean test (half each)",
    )
    drift_mean_threshold: float = Field(
        0.05,
        gt=0,
        lt=1,
        description="`curve_uncertainty_drift_detected` is also 1 when the recent mean collision "
        "probability moved by more than this from the reference's (and its critical value); "
        'gauge `curve_uncertainty_drift{statistic="probability_mean_shift"}`',
    )

    # --- connections and shutdown (service/server.py) ----------------------------------------
    keep_alive_s: int = Field(
        75,
        ge=1,
        description="an idle keep-alive connection is closed after this many seconds; longer than "
        "clients and proxies keep one idle (httpx 5 s, nginx's upstream `keepalive_timeout` and "
        "AWS ALB 60 s), so the client, which knows when it sends, closes first: a server closing "
        "an idle connection can cross a request on its way, which then gets no answer",
    )
    read_timeout_s: float = Field(
        10.0,
        gt=0,
        description="a request's headers and body must arrive within this many seconds of its "
        "first byte (of the connection's opening, for its first request); else the connection "
        "is closed (slow or half-open clients)",
    )
    max_header_bytes: int = Field(
        16_384,
        ge=1024,
        description="request line and headers, bytes; beyond: 431 `headers-too-large`",
    )
    limit_concurrency: int = Field(
        1024,
        ge=0,
        description="requests in flight beyond which a request gets 503 `concurrency-limit` "
        "before its key or body is read (`/health/live` excepted); it bounds the bodies held in "
        "memory to this many times `CURVE_MAX_BODY_BYTES`; open connections do not count "
        "(`CURVE_MAX_CONNECTIONS`); 0: no limit",
    )
    max_connections: int = Field(
        4096,
        ge=16,
        description="open connections; past it the one that has waited longest for a request "
        "(idle, silent, or still sending its headers) is closed, so idle connections never lock "
        "requests out; more than `CURVE_LIMIT_CONCURRENCY`; start-up raises the open-files "
        "limit to fit it or refuses to start",
    )
    shutdown_grace_s: float = Field(
        30.0,
        gt=0,
        description="on SIGTERM, readiness answers 503 and new sessions get 503 `shutting-down` "
        "at once; requests in flight have this long from the signal to be answered, and one "
        "still unanswered then gets 503 `shutting-down` (the orchestrator's kill deadline, "
        "e.g. `terminationGracePeriodSeconds`, must be longer)",
    )
    shutdown_lame_duck_s: int = Field(
        5,
        ge=0,
        description="seconds after SIGTERM the server still accepts connections (every answer "
        "closes its connection) while load balancers stop routing here, so a request on its way "
        "is answered, not refused; 5 s: Kubernetes takes a terminating pod out of its "
        "endpoints when it signals it, and kube-proxy and ingress controllers apply that "
        "within a few seconds (behind a balancer that polls `/health/ready`, set its interval "
        "times its unhealthy threshold); then the listener closes, answering every connection "
        "the kernel accepted; part of the grace, so shorter",
    )

    @field_validator("max_connections")
    @classmethod
    def _connections_above_requests(cls, value: int, info: ValidationInfo) -> int:
        # Past the bound a waiting connection is closed; with room for only the requests in
        # flight, there might be none waiting, and a new client would be turned away.
        limit = info.data.get("limit_concurrency")
        if limit and value <= limit:
            raise ValueError("CURVE_MAX_CONNECTIONS must be above CURVE_LIMIT_CONCURRENCY")
        return value

    @field_validator("shutdown_lame_duck_s")
    @classmethod
    def _lame_duck_within_grace(cls, value: int, info: ValidationInfo) -> int:
        grace = info.data.get("shutdown_grace_s")
        if grace is not None and value >= grace:
            raise ValueError("CURVE_SHUTDOWN_LAME_DUCK_S must be shorter than the grace")
        return value

    log_level: Literal["critical", "error", "warning", "info", "debug", "trace"] = Field(
        "info", description="uvicorn and service log level"
    )
    access_log: bool = Field(
        False,
        description="uvicorn's per-request access log (off: `curve_http_request_duration_seconds` "
        "counts every request, and the log line costs CPU on every frame)",
    )

    @field_validator("api_keys", mode="before")
    @classmethod
    def _split_keys(cls, value: Any) -> Any:
        if value is None:
            return ()
        if isinstance(value, str):
            return tuple(k.strip() for k in value.split(",") if k.strip())
        return value

    @field_validator("log_level", mode="before")
    @classmethod
    def _lower_level(cls, value: Any) -> Any:
        return value.lower() if isinstance(value, str) else value

    @field_validator("session_store")
    @classmethod
    def _store_url(cls, value: str) -> str:
        schemes = ("redis://", "rediss://", "redis+cluster://", "rediss+cluster://")
        if value != "memory" and not value.startswith(schemes):
            raise ValueError(
                "CURVE_SESSION_STORE must be 'memory', a redis://host:port/db URL or a "
                "redis+cluster://host:port URL (rediss:// and rediss+cluster:// for TLS)"
            )
        return value

    @field_validator("workers")
    @classmethod
    def _workers_share_a_store(cls, value: int, info: ValidationInfo) -> int:
        # Each worker is a process of its own: with the in-process store each would hold its
        # own sessions, and a client's next frame could land on one that never saw the others.
        if value > 1 and info.data.get("session_store") == "memory":  # None: already refused
            raise ValueError(
                f"{value} workers need a shared session store: set "
                "CURVE_SESSION_STORE=redis://host:port/db (with the in-process store, memory, "
                "each worker would hold sessions of its own)"
            )
        return value


@lru_cache
def get_settings() -> Settings:
    """The process's settings, read once from the environment."""
    return Settings()
