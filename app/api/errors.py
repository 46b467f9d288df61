"""Turning problems into clear JSON answers: every error names what was wrong; bad input is never a 500.

Answers are ``{"detail": str, "errors": [{"loc", "value", "rule", "message"}, …]}`` for invalid input
(422), ``{"detail": str}`` for other client errors, 503 with ``Retry-After`` when the database is
unavailable or a submission process died over the input, and for anything unexpected a 500 with an
``error_id`` that is also in the log.
"""

from __future__ import annotations

import logging
import uuid

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import OperationalError
from starlette.exceptions import HTTPException

from app.db.session import DatabaseNotMigrated
from app.inputs.errors import InputErrors, jsonable
from app.inputs.jsonform import found_value, plain_message
from app.services.cases import Conflict
from app.services.lookup import NotFound
from app.services.submission_pool import SubmissionUnavailable
from app.ta.lifecycle import WrongRole

log = logging.getLogger("co2ta.api")
DATABASE_RETRY_AFTER_SECONDS = 5


def invalid_input_response(errors: list[dict]) -> JSONResponse:
    return JSONResponse(
        {"detail": f"the input has {len(errors)} error(s); nothing was stored or queued", "errors": errors},
        status_code=422,
    )


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(InputErrors)
    async def _input_errors(_request: Request, error: InputErrors) -> JSONResponse:
        return invalid_input_response(error.as_list())

    @app.exception_handler(RequestValidationError)
    async def _request_validation(_request: Request, error: RequestValidationError) -> JSONResponse:
        return invalid_input_response(
            [
                {
                    "loc": ".".join(str(part) for part in problem["loc"]),
                    "value": jsonable(found_value(problem)),
                    "rule": problem["type"],
                    "message": plain_message(problem),
                }
                for problem in error.errors()
            ]
        )

    @app.exception_handler(NotFound)
    async def _not_found(_request: Request, error: NotFound) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=404)

    @app.exception_handler(Conflict)
    async def _conflict(_request: Request, error: Conflict) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=409)

    @app.exception_handler(WrongRole)
    async def _wrong_role(_request: Request, error: WrongRole) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=403)

    @app.exception_handler(HTTPException)
    async def _http(_request: Request, error: HTTPException) -> JSONResponse:
        return JSONResponse({"detail": error.detail}, status_code=error.status_code, headers=error.headers)

    @app.exception_handler(OperationalError)
    async def _database_unavailable(_request: Request, error: OperationalError) -> JSONResponse:
        log.warning("database unavailable: %s", error.orig)
        return _unavailable("the database is unavailable; try again shortly")

    @app.exception_handler(SubmissionUnavailable)
    async def _submission_unavailable(_request: Request, error: SubmissionUnavailable) -> JSONResponse:
        log.error("submission not judged: %s", error)
        return _unavailable(str(error))

    @app.exception_handler(DatabaseNotMigrated)
    async def _not_migrated(_request: Request, error: DatabaseNotMigrated) -> JSONResponse:
        return _unavailable(str(error))

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, error: Exception) -> JSONResponse:
        error_id = str(uuid.uuid4())
        log.exception("unexpected error %s on %s %s", error_id, request.method, request.url.path)
        return JSONResponse({"detail": "internal error", "error_id": error_id}, status_code=500)


def _unavailable(detail: str) -> JSONResponse:
    return JSONResponse(
        {"detail": detail}, status_code=503, headers={"Retry-After": str(DATABASE_RETRY_AFTER_SECONDS)}
    )

