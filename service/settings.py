"""Service settings: every knob is a ``CURVE_*`` environment variable with a safe default."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

# The shipped checkpoint, next to the package (the repository's weights/ folder).
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "weights" / "curve-v1"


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
        description="`memory` (in-process); a `redis://host:port/db` URL is accepted by the "
        "settings but refused at startup in this version",
    )
    api_keys: Annotated[tuple[str, ...], NoDecode] = Field(
        (),
        description="comma-separated keys, each a tenant (`name=key`, or a bare key named "
        "`tenant-<k>`); when set, `/v1/*` and `/v2/models/*` need `X-API-Key: <key>` or "
        "`Authorization: Bearer <key>` (401 without or wrong, before the body is read), and "
        "each tenant sees only its own sessions; unset: no authentication",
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
        100, ge=1, description="predictions needed before drift is evaluated"
    )
    drift_psi_threshold: float = Field(
        0.25,
        gt=0,
        description="`curve_uncertainty_drift_detected` is 1 above this PSI (0.25: a large shift)",
    )
    drift_ks_threshold: float = Field(
        0.2, gt=0, description="... or above this Kolmogorov-Smirnov distance"
    )

    log_level: str = Field("info", description="uvicorn and service log level")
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

    @field_validator("session_store")
    @classmethod
    def _store_url(cls, value: str) -> str:
        if value != "memory" and not value.startswith(("redis://", "rediss://")):
            raise ValueError("CURVE_SESSION_STORE must be 'memory' or a redis://host:port/db URL")
        return value


@lru_cache
def get_settings() -> Settings:
    """The process's settings, read once from the environment."""
    return Settings()
