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
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    checkpoint: Path = DEFAULT_CHECKPOINT  # ``weights/curve-v1`` (or its .json)
    # "memory" (in-process) or a redis://host:port/db URL (several replicas; a later issue).
    session_store: str = "memory"
    # Comma-separated keys; unset or empty = no authentication.
    api_keys: Annotated[tuple[str, ...], NoDecode] = ()

    # --- sessions ----------------------------------------------------------------------------
    session_ttl_s: float = Field(300.0, gt=0)  # idle time after which a session is dropped
    max_sessions: int = Field(10_000, ge=1)
    # A session posted to more recently than this is never evicted for capacity; a new
    # session then gets 503 instead of pushing out a live stream.
    session_min_idle_s: float = Field(5.0, ge=0)
    # Requests waiting for one session's lock beyond this get 429.
    session_max_pending: int = Field(8, ge=1)

    # --- input limits ------------------------------------------------------------------------
    max_detections: int = Field(128, ge=0)  # per frame, anchors not counted
    max_body_bytes: int = Field(1_048_576, ge=1024)
    # A box may stick out of its image by this fraction of the image size (then it is clipped).
    bbox_tolerance: float = Field(0.02, ge=0, le=1)

    # --- inference worker --------------------------------------------------------------------
    torch_threads: int = Field(1, ge=1)
    queue_max_size: int = Field(64, ge=1)  # jobs waiting for the worker; beyond: 503
    inference_timeout_s: float = Field(10.0, gt=0)  # queue + compute; beyond: 503
    batch_max_size: int = Field(1, ge=1)  # 1 = no cross-session batching
    batch_max_wait_ms: float = Field(0.0, ge=0)  # how long the worker waits to fill a batch
    retry_after_s: int = Field(1, ge=1)  # Retry-After on 429/503

    # --- uncertainty drift -------------------------------------------------------------------
    drift_window: int = Field(500, ge=10)  # recent uncertainties compared with the reference
    drift_min_samples: int = Field(100, ge=1)  # below this, drift is not evaluated
    drift_psi_threshold: float = Field(0.25, gt=0)  # PSI > 0.25: a large shift (common reading)
    drift_ks_threshold: float = Field(0.2, gt=0)

    log_level: str = "info"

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
