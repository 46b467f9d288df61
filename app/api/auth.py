"""The caller of a route: its API key (``Authorization: Bearer KEY`` or ``X-API-Key: KEY``), role checks,
the submission rate limit, and the 401/403/429 answers. The key is never logged or echoed."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, FastAPI, Request
from fastapi.responses import JSONResponse
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from app.api.dependencies import Context
from app.security import (
    ADMIN,
    AUDITOR,
    AUTHORITY,
    MANUFACTURER,
    Forbidden,
    Principal,
    RateLimited,
    Unauthorized,
    authenticate,
    require_role,
)

bearer_header = HTTPBearer(auto_error=False, description="an API key as a bearer token")
api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False, description="an API key")


def authenticated(
    request: Request,
    context: Context,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_header)],
    api_key: Annotated[str | None, Depends(api_key_header)],
) -> Principal:
    """The principal of the request's key (401 without a valid one); cached for the request."""
    presented = api_key or (bearer.credentials if bearer else None)
    with context.session_factory() as session:
        principal = authenticate(session, presented)
    request.state.principal = principal
    return principal


def allow(*roles: str, action: str):
    """A dependency giving the caller when its role is one of ``roles``, else 403."""

    async def check(principal: Annotated[Principal, Depends(authenticated)]) -> Principal:  # no thread hop
        require_role(principal, roles, action)
        return principal

    return Depends(check)


Submitter = Annotated[Principal, allow(MANUFACTURER, AUTHORITY, action="submit inputs")]
DataReader = Annotated[
    Principal, allow(MANUFACTURER, AUTHORITY, AUDITOR, action="read jobs, results and EC records")
]
Auditor = Annotated[Principal, allow(AUDITOR, action="use the audit API")]
Admin = Annotated[Principal, allow(ADMIN, action="manage organisations and keys")]
# The metrics name no tenant but show every tenant's activity (request and job counts): only the
# Commission's keys read them, and a scraper needs no more than an auditor's read-only key.
MetricsReader = Annotated[Principal, allow(ADMIN, AUDITOR, action="read the service metrics")]


def install_access_control(app: FastAPI) -> None:
    """The 401/403/429 answers (after ``app.state.context`` is set)."""
    settings = app.state.context.settings

    @app.exception_handler(Unauthorized)
    async def _unauthorized(_request: Request, error: Unauthorized) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=401, headers={"WWW-Authenticate": "Bearer"})

    @app.exception_handler(Forbidden)
    async def _forbidden(_request: Request, error: Forbidden) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=403)

    @app.exception_handler(RateLimited)
    async def _limited(_request: Request, error: RateLimited) -> JSONResponse:
        seconds = max(1, round(error.retry_after_seconds + 0.5))
        return JSONResponse(
            {
                "detail": f"too many submissions with this key: at most {settings.submission_burst} at once and "
                f"{settings.submission_rate_per_minute:g} per minute (CO2TA_SUBMISSION_RATE_PER_MINUTE); "
                f"retry in {seconds} s"
            },
            status_code=429,
            headers={"Retry-After": str(seconds)},
        )

