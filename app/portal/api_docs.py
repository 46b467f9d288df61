"""The API's documentation, ``/openapi.json`` and its Swagger UI ``/docs``, for any valid key: sent as a
header (``Authorization: Bearer KEY`` or ``X-API-Key: KEY``), or held by the portal's session, so that
someone signed in to the portal can open ``/docs`` in the browser (the UI's own fetch of
``/openapi.json`` carries the session cookie). Without either: 401."""

from __future__ import annotations

from html import escape
from typing import Annotated

from anyio import to_thread
from fastapi import Depends, FastAPI, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.security import HTTPAuthorizationCredentials

from app.api.auth import api_key_header, authenticated, bearer_header
from app.api.dependencies import Context
from app.portal.routes import PREFIX, signed_in
from app.security import Principal, Unauthorized

DOCS_PATH, OPENAPI_PATH = "/docs", "/openapi.json"


Bearer = Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_header)]
ApiKey = Annotated[str | None, Depends(api_key_header)]


async def documentation_reader(
    request: Request, context: Context, bearer: Bearer, api_key: ApiKey
) -> Principal:
    """The caller of a key header, else of the portal session; ``Unauthorized`` with neither."""
    if not (bearer or api_key):
        principal = await signed_in(request, context)
        if principal is not None:
            return principal
    return await to_thread.run_sync(authenticated, request, context, bearer, api_key)


Reader = Annotated[Principal, Depends(documentation_reader)]


def install_api_docs(app: FastAPI) -> None:
    """Serves the schema and the UI (the app is built with ``openapi_url=None, docs_url=None``)."""

    @app.get(OPENAPI_PATH, include_in_schema=False)
    async def openapi_document(request: Request, _reader: Reader) -> JSONResponse:
        return JSONResponse(request.app.openapi())

    @app.get(DOCS_PATH, include_in_schema=False)
    async def swagger_ui(request: Request, context: Context, bearer: Bearer, api_key: ApiKey) -> HTMLResponse:
        try:
            await documentation_reader(request, context, bearer, api_key)
        except Unauthorized as refused:
            # a browser arriving here gets the way in, not only the JSON answer of the API
            return HTMLResponse(
                f"<!doctype html><title>co2ta API documentation</title><p>{escape(str(refused))}.</p>"
                f'<p><a href="{PREFIX}/sign-in?next={DOCS_PATH}">Sign in to the portal</a> to read the API '
                "documentation.</p>",
                status_code=401,
                headers={"WWW-Authenticate": "Bearer", "Cache-Control": "no-store"},
            )
        return get_swagger_ui_html(openapi_url=OPENAPI_PATH, title=f"{app.title} API")
