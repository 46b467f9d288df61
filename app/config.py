"""The one settings object of the service: every tunable comes from an environment variable ``CO2TA_*``.

Nested values use ``__`` (e.g. ``CO2TA_VERDICT_POLICY__TOLERANCE_PCT=4``). Components receive a
``Settings`` instance explicitly; nothing reads the environment on its own.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, Field, SecretStr, ValidationError
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.process.cores import usable_cores


class VerdictPolicy(BaseModel):
    """The versioned verdict and sampling policy; its values are recorded with every result."""

    version: str = "2026.2"  # 2026.2: each cycle's verdict with the prediction's interval
    tolerance_pct: float = Field(4.0, gt=0, description="largest deviation (%) that still confirms")
    sampling_rate_pct: int = Field(10, ge=0, le=100, description="share (%) of families drawn for a test")


class LifeCyclePolicy(BaseModel):
    """The versioned rules after the verdict (``app.ta.policy``, ``app.ta.lifecycle``); recorded in every
    life-cycle record."""

    version: str = "2026.1"
    lower_draws_test: Literal["H", "L"] = Field(
        "H",
        description="which vehicle a sampled family tests: the lower half of the sampled draws (90-94 at a 10 % "
        "sampling rate, as the DICE scenarios split them) tests this vehicle, the upper half (95-99) the other",
    )
    one_vehicle_family: Literal["its_vehicle"] = Field(
        "its_vehicle", description="a sampled one-vehicle family tests its one vehicle, whichever range"
    )
    far_from_prediction_pct: float = Field(
        15.0, gt=0, description="a measured NEDC further than this from the prediction needs a confirmation and a reason"
    )
    verification_tolerance_pct: float = Field(
        4.0, gt=0, description="a randomly tested vehicle measuring more than this above its declared value has verification factor 1"
    )
    deviation_decimals: int = Field(4, ge=0, le=10, description="De is rounded to this many decimals")


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CO2TA_", env_nested_delimiter="__", extra="ignore")

    data_dir: Path = Path("./var")
    database_url: str | None = Field(
        None, description="SQLAlchemy URL; default: SQLite file co2ta.sqlite3 in data_dir (WAL mode)"
    )

    worker_concurrency: int = Field(default_factory=usable_cores, ge=1)
    worker_niceness: int = Field(
        10,
        ge=0,
        le=19,
        description="added to the worker processes' nice value: where the API or the database share the "
        "cores with the workers, the short requests come before the model's long CPU-bound runs, which "
        "still have every core nothing else wants (0: the same priority)",
    )
    validation_processes: int = Field(
        default_factory=lambda: 2 * usable_cores(),
        ge=0,
        description="processes of the API that validate and store submissions beside its event loop (at most "
        "validating_at_once of them validate at a time); 0: in the API process itself",
    )
    validating_at_once: int = Field(
        default_factory=usable_cores,
        ge=1,
        description="how many of the submission processes validate an input at a time (default one per "
        "core: more would only share the cores); the others meanwhile store inputs already validated",
    )
    validation_time_limit_seconds: float = Field(
        120.0, gt=0, description="an input that takes longer to validate is refused (submission processes)"
    )
    lease_seconds: float = Field(30.0, gt=0, description="a claimed job is re-claimable after this")
    heartbeat_seconds: float = Field(5.0, gt=0, description="how often a running job renews its lease")
    poll_interval_seconds: float = Field(0.2, gt=0, description="idle worker's wait between claims")
    max_attempts: int = Field(3, ge=1)
    retry_backoff_seconds: float = Field(2.0, ge=0, description="first retry delay; doubles per attempt")
    job_time_limit_seconds: float = Field(300.0, gt=0)
    shutdown_grace_seconds: float = Field(
        10.0, ge=0, description="on SIGTERM a running job may finish within this, else it is released"
    )

    sqlite_busy_timeout_seconds: float = Field(
        60.0, gt=0, description="a SQLite writer waits this long for the lock, then the request gets 503"
    )

    log_level: str = Field("INFO", description="level of the service's and workers' logs")

    verdict_policy: VerdictPolicy = VerdictPolicy()
    life_cycle_policy: LifeCyclePolicy = LifeCyclePolicy()
    authority: str = Field("co2ta type-approval service", description="named as authority in EC records")

    notify_url: str | None = Field(None, description="EC notification receiver; no delivery when unset")
    notify_timeout_seconds: float = 10.0
    notify_backoff_seconds: float = Field(2.0, gt=0, description="first redelivery delay; doubles")
    notify_max_backoff_seconds: float = 600.0

    portal_session_secret: SecretStr | None = Field(
        None, description="signs the portal's session cookie; default: derived from the signing key"
    )
    portal_session_hours: float = Field(8.0, gt=0, description="a portal sign-in lasts this long")
    portal_secure_cookie: bool = Field(False, description="send the portal cookie over HTTPS only")

    signing_key_path: Path | None = Field(
        None, description="Ed25519 private key (PEM); default data_dir/keys/signing-key.pem, created once"
    )

    keep_alive_seconds: float = Field(
        75.0,
        gt=0,
        description="an idle HTTP connection stays open this long: longer than clients keep theirs (httpx 5 s), "
        "so that the client closes it first and never sends a request on a connection the server is closing",
    )
    max_body_bytes: int = Field(25 * 1024 * 1024, gt=0, description="largest accepted request body")
    max_upload_bytes: int = Field(20 * 1024 * 1024, gt=0, description="largest accepted input file")
    submission_rate_per_minute: float = Field(
        120.0, gt=0, description="submissions per API key and minute (a token bucket per key, in the database)"
    )
    submission_burst: int = Field(30, ge=1, description="submissions one key may make at once")

    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'co2ta.sqlite3').resolve()}"

    @property
    def resolved_signing_key_path(self) -> Path:
        return self.signing_key_path or self.data_dir / "keys" / "signing-key.pem"


class InvalidSettings(ValueError):
    """A ``CO2TA_*`` variable holds a value its setting refuses."""


def settings_from_environment() -> Settings:
    """``Settings()``, read from the environment; a refused value raises ``InvalidSettings``, whose
    message names each variable, its value and the rule."""
    try:
        return Settings()
    except ValidationError as error:
        raise InvalidSettings(
            "; ".join(
                f"CO2TA_{'__'.join(str(part) for part in problem['loc']).upper()}={problem['input']!r}: "
                f"{problem['msg']}"
                for problem in error.errors()
            )
        ) from error
