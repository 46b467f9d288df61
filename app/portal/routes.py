"""The authority portal under ``/portal``: server-rendered pages over the same services as the API.

Sign-in takes an API key; the session cookie (signed by Starlette's ``SessionMiddleware``) holds the key
encrypted (Fernet), and every request re-checks it with ``app.security.authenticate``, so that a revoked
or expired key ends the session at once. Every POST form carries the session's CSRF token. Pages work
without JavaScript; the small script only adds drag-and-drop and live job status.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import secrets
from collections.abc import Callable
from dataclasses import dataclass, fields
from datetime import UTC, date, datetime
from functools import partial
from pathlib import Path
from urllib.parse import quote

from anyio import to_thread
from cryptography.fernet import Fernet, InvalidToken
from fastapi import APIRouter, FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates
from sqlalchemy.orm import Session, sessionmaker
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException
from starlette.middleware.sessions import SessionMiddleware

from app.api.dependencies import Context, ServiceContext, submit_input
from app.config import Settings
from app.inputs.errors import InputError, InputErrors
from app.media import XLSX_MEDIA_TYPE
from app.portal.plots import TEST_NAMES, histogram, result_figures
from app.portal.queries import recent_jobs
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
)
from app.services import audit
from app.services.cases import Conflict, MeasuredTest, case_view, record_test, take_step, test_report
from app.services.lookup import NotFound
from app.services.results import job_view, notification_view, report_xlsx, result_view
from app.services.submissions import MODES
from app.ta.lifecycle import WrongRole
from app.ta.policy import VEHICLES
from app.ta.signing import ServiceKey

PACKAGE_DIR = Path(__file__).parent
PREFIX = "/portal"
SESSION_COOKIE = "co2ta_portal"
SUBMITTING_ROLES = (MANUFACTURER, AUTHORITY)
MODE_LABELS = {
    "ta": "type approval (verdict, family sampling draw, EC record)",
    "declaration": "declaration (verdict, no draw)",
    "engineering": "engineering (not for type approval)",
}
OUTCOME_LABELS = {
    "confirmed": "confirmed",
    "not_confirmed": "not confirmed: physical test may be requested",
    "model_quality_failed": "model quality limits failed",
    "not_declared": "no declared value",
}
DEVIATION_BIN_PCT = 1.0
# Pages load nothing from elsewhere, cannot be framed (clickjacking) and post only to the portal.
PAGE_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; frame-ancestors 'none'; form-action 'self'; base-uri 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
    "Cache-Control": "no-store",
}

templates = Jinja2Templates(directory=PACKAGE_DIR / "templates")
templates.env.filters["utc"] = lambda moment: moment[:19].replace("T", " ") if moment else "—"
templates.env.globals.update(
    test_name=lambda name: TEST_NAMES.get(name, name),
    outcome_label=OUTCOME_LABELS.get,
    xlsx_media_type=XLSX_MEDIA_TYPE,
)
router = APIRouter(prefix=PREFIX, include_in_schema=False)


class SignInRequired(Exception):
    """The page needs a signed-in user; answered with a redirect to the sign-in page."""


def _derived_secret(key: ServiceKey, purpose: bytes) -> bytes:
    """A secret for ``purpose`` derived from the service's signing key, so that a deployment needs no
    extra secret and every API process agrees on it."""
    private = key.private_key.private_bytes_raw()
    return hmac.new(private, b"co2ta portal " + purpose, hashlib.sha256).digest()


def install_portal(app: FastAPI, settings: Settings, key: ServiceKey) -> None:
    """Mounts the portal pages and static files and the session cookie they use."""
    configured = settings.portal_session_secret
    session_secret = (
        configured.get_secret_value().encode() if configured else _derived_secret(key, b"session")
    )
    cipher_key = hmac.new(session_secret, b"co2ta portal api key", hashlib.sha256).digest()
    app.state.portal_cipher = Fernet(base64.urlsafe_b64encode(cipher_key))
    app.add_middleware(
        SessionMiddleware,
        secret_key=session_secret.hex(),
        session_cookie=SESSION_COOKIE,
        max_age=int(settings.portal_session_hours * 3600),
        path="/",  # the portal's session also opens the API documentation (/docs, /openapi.json)
        same_site="lax",
        https_only=settings.portal_secure_cookie,
    )
    app.mount(f"{PREFIX}/static", StaticFiles(directory=PACKAGE_DIR / "static"), name="portal-static")
    app.include_router(router)

    @app.exception_handler(SignInRequired)
    async def _sign_in_first(request: Request, _error: SignInRequired) -> RedirectResponse:
        target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
        return RedirectResponse(f"{PREFIX}/sign-in?next={quote(target, safe='/')}", status_code=303)

    @app.exception_handler(_Refused)
    async def _not_for_role(request: Request, refused: _Refused) -> HTMLResponse:
        return _problem_page(
            request, refused.principal, 403, "Not for your role",
            f"A key with role {refused.principal.role} may not open this page; it needs one of the roles "
            f"{', '.join(refused.roles)}.",
        )  # fmt: skip


def csrf_token(request: Request) -> str:
    if "csrf" not in request.session:
        request.session["csrf"] = secrets.token_urlsafe(32)
    return request.session["csrf"]


def _csrf_valid(request: Request, presented: object) -> bool:
    expected = request.session.get("csrf")
    return bool(expected) and isinstance(presented, str) and hmac.compare_digest(expected, presented)


def _authenticated(context: ServiceContext, api_key: str) -> Principal:
    with context.session_factory() as session:
        return authenticate(session, api_key)


async def signed_in(request: Request, context: ServiceContext) -> Principal | None:
    token = request.session.get("key")
    if not token:
        return None
    try:
        api_key = request.app.state.portal_cipher.decrypt(token.encode("ascii")).decode("utf-8")
        return await to_thread.run_sync(_authenticated, context, api_key)
    except (InvalidToken, Unauthorized):
        request.session.pop("key", None)
        return None


async def require_principal(
    request: Request, context: ServiceContext, roles: tuple[str, ...] | None = None
) -> Principal:
    principal = await signed_in(request, context)
    if principal is None:
        raise SignInRequired()
    if roles is not None and principal.role not in roles:
        raise _Refused(principal, roles)
    return principal


class _Refused(Exception):
    def __init__(self, principal: Principal, roles: tuple[str, ...]):
        self.principal, self.roles = principal, roles


def render(
    request: Request, name: str, principal: Principal | None, status_code: int = 200, **context
) -> HTMLResponse:
    return templates.TemplateResponse(
        request,
        name,
        {"principal": principal, "csrf_token": csrf_token(request), "prefix": PREFIX, **context},
        status_code=status_code,
        headers=PAGE_HEADERS,
    )


def _problem_page(
    request: Request, principal: Principal | None, status_code: int, heading: str, message: str
):
    return render(request, "problem.html", principal, status_code, heading=heading, message=message)


def _not_found(request: Request, principal: Principal, error: NotFound) -> HTMLResponse:
    return _problem_page(
        request,
        principal,
        404,
        f"No such {error.kind}",
        f"There is no {error.kind} with id {error.object_id} that your organisation may see.",
    )


def _home_of(principal: Principal) -> str:
    return f"{PREFIX}/audit/statistics" if principal.role == AUDITOR else f"{PREFIX}/jobs"


@router.get("", include_in_schema=False)
async def portal_home(request: Request, context: Context) -> RedirectResponse:
    principal = await signed_in(request, context)
    return RedirectResponse(_home_of(principal) if principal else f"{PREFIX}/sign-in", status_code=303)


@router.get("/sign-in")
async def sign_in_page(request: Request, context: Context, next: str = "") -> HTMLResponse:
    return render(request, "sign_in.html", await signed_in(request, context), next=next)


def _safe_next(target: str) -> str | None:
    """Only a path inside the portal, or the API documentation: never an absolute URL (no open redirect)."""
    inside = target.startswith(f"{PREFIX}/") and not target.startswith("//") and "\\" not in target
    return target if inside or target == "/docs" else None


@router.post("/sign-in")
async def sign_in(request: Request, context: Context) -> Response:
    form = await request.form(max_files=0, max_fields=5)
    target = str(form.get("next") or "")
    if not _csrf_valid(request, form.get("csrf_token")):
        return render(request, "sign_in.html", None, 400, next=target,
                      error="The form had expired. Please sign in again.")  # fmt: skip
    api_key = str(form.get("api_key") or "").strip()
    try:
        principal = await to_thread.run_sync(_authenticated, context, api_key)
    except Unauthorized as error:
        message = "Enter your API key." if not api_key else str(error).replace("the API key", "This API key")
        return render(request, "sign_in.html", None, 401, next=target, error=message)
    if principal.role == ADMIN:
        return render(request, "sign_in.html", None, 403, next=target,
                      error="Admin keys manage organisations and keys with the co2ta command line; "
                            "they read no type-approval data, so the portal has nothing to show them.")  # fmt: skip
    request.session.clear()  # a fresh CSRF token after sign-in: a token seen before it is worthless
    request.session["key"] = request.app.state.portal_cipher.encrypt(api_key.encode("utf-8")).decode("ascii")
    return RedirectResponse(_safe_next(target) or _home_of(principal), status_code=303)


@router.post("/sign-out")
async def sign_out(request: Request) -> Response:
    form = await request.form(max_files=0, max_fields=2)
    if not _csrf_valid(request, form.get("csrf_token")):
        return _problem_page(
            request, None, 400, "The form had expired", "Reload the page and sign out again."
        )
    request.session.clear()
    return RedirectResponse(f"{PREFIX}/sign-in?signed_out=1", status_code=303)


@router.get("/upload")
async def upload_page(request: Request, context: Context) -> HTMLResponse:
    principal = await require_principal(request, context, SUBMITTING_ROLES)
    return render(request, "upload.html", principal, modes=MODE_LABELS, mode="ta")


def _field_error(loc: str, value, rule: str, message: str) -> dict:
    return {"loc": loc, "value": value, "rule": rule, "message": message}


@router.post("/upload")
async def upload(request: Request, context: Context) -> Response:
    principal = await require_principal(request, context, SUBMITTING_ROLES)
    settings = context.settings
    try:
        form = await request.form(max_files=1, max_fields=5, max_part_size=settings.max_upload_bytes)
    except HTTPException as unreadable:  # e.g. a part over the size limit
        problem = _field_error("file", None, "form", f"the upload could not be read: {unreadable.detail}")
        return render(request, "upload.html", principal, 422, modes=MODE_LABELS, mode="ta", errors=[problem])
    mode = str(form.get("mode") or "ta")
    upload_file = form.get("file")
    errors = []
    if not _csrf_valid(request, form.get("csrf_token")):
        errors.append(
            _field_error("form", None, "csrf", "the form had expired; choose the file again and upload")
        )
    if mode not in MODES:
        errors.append(_field_error("mode", mode[:200], "one_of", f"mode must be one of {', '.join(MODES)}"))
    data = b""
    if not isinstance(upload_file, UploadFile) or not upload_file.filename:
        errors.append(_field_error("file", None, "required", "choose a CO2MPAS input file (.xlsx) to upload"))
    else:
        data = await upload_file.read()
        if not data:
            errors.append(_field_error("file", upload_file.filename, "not_empty", "the chosen file is empty"))
        elif len(data) > settings.max_upload_bytes:
            errors.append(_field_error("file", upload_file.filename, "max_size",
                                       f"the file is larger than the limit of {settings.max_upload_bytes} bytes"))  # fmt: skip
    if not errors:
        try:
            accepted = await submit_input(
                request,
                context,
                data,
                mode=mode,
                filename=upload_file.filename,
                content_type=upload_file.content_type or None,
                principal=principal,
            )
        except InputErrors as invalid:
            errors = invalid.as_list()
        except RateLimited as limited:
            errors = [_field_error("file", upload_file.filename, "rate_limit", "too many uploads with this key; "
                                   f"try again in {max(1, round(limited.retry_after_seconds + 0.5))} s")]  # fmt: skip
        except Forbidden as refused:
            errors = [_field_error("family_id", None, "tenancy", str(refused))]
        else:
            return RedirectResponse(f"{PREFIX}/jobs/{accepted.job_id}", status_code=303)
    filename = upload_file.filename if isinstance(upload_file, UploadFile) else None
    return render(
        request, "upload.html", principal, 422, modes=MODE_LABELS, mode=mode, errors=errors, filename=filename
    )


@router.get("/jobs")
async def jobs_page(request: Request, context: Context) -> HTMLResponse:
    principal = await require_principal(request, context)
    jobs = await to_thread.run_sync(recent_jobs, context.session_factory, principal)
    return render(request, "jobs.html", principal, jobs=jobs, may_submit=principal.role in SUBMITTING_ROLES)


@router.get("/jobs/status.json")
async def jobs_status(request: Request, context: Context, job_id: str | None = None) -> JSONResponse:
    """What the status script polls: the caller's recent jobs, or the one ``job_id`` (401 once the
    session has ended)."""
    principal = await signed_in(request, context)
    if principal is None:
        return JSONResponse({"detail": "signed out"}, status_code=401)
    jobs = await to_thread.run_sync(partial(recent_jobs, context.session_factory, principal, job_id=job_id))
    for job in jobs:
        job["verdict_label"] = OUTCOME_LABELS.get(job["verdict"], job["verdict"])
        job["result_url"] = f"{PREFIX}/results/{job['job_id']}" if job["status"] == "succeeded" else None
    return JSONResponse({"jobs": jobs}, headers={"Cache-Control": "no-store"})


@router.get("/jobs/{job_id}")
async def job_page(request: Request, context: Context, job_id: str) -> HTMLResponse:
    principal = await require_principal(request, context)
    try:
        job = await to_thread.run_sync(job_view, context.session_factory, job_id, principal)
    except NotFound as error:
        return _not_found(request, principal, error)
    job["progress_pct"] = round(100 * (job["progress"] or 0.0))
    return render(request, "job.html", principal, job=job, active=job["status"] in ("queued", "running"))


@router.get("/results/{result_id}")
async def result_page(request: Request, context: Context, result_id: str) -> HTMLResponse:
    principal = await require_principal(request, context)
    try:
        view = await to_thread.run_sync(result_view, context.session_factory, result_id, principal)
    except NotFound as error:
        return _not_found(request, principal, error)
    await to_thread.run_sync(
        audit.log_access, context.session_factory, principal, "read", "result", result_id
    )
    document = view["document"]
    figures = await to_thread.run_sync(result_figures, document)
    quality = [
        {"test": test, **check} for test, report in (document.get("calibration") or {}).items()
        for check in report["quality"]
    ]  # fmt: skip
    wltp = {test: document[test] for test in ("wltp_h", "wltp_l", "wltp_m") if document.get(test)}
    phased = {cycle: document[cycle] for cycle in ("nedc_h", "nedc_l")
              if (document.get(cycle) or {}).get("phase_intervals_g_km")}  # documents of schema 4 on
    return render(request, "result.html", principal, result=view, document=document, figures=figures,
                  quality=quality, wltp=wltp, phased=phased)  # fmt: skip


@dataclass(frozen=True)
class Download:
    """A file the signed-in caller downloads, and what the access log records of it."""

    content: bytes
    media_type: str
    filename: str
    logged_kind: str
    logged_id: str | None = None
    detail: dict | None = None


async def _download(
    request: Request,
    context: ServiceContext,
    lookup: Callable[[sessionmaker[Session], Principal], Download],
    roles: tuple[str, ...] | None = None,
) -> Response:
    """What every download route does: the signed-in caller (of ``roles``), ``lookup`` in a thread (a
    404 page for what the caller's organisation may not see), the access log, the attachment."""
    principal = await require_principal(request, context, roles)
    try:
        download = await to_thread.run_sync(lookup, context.session_factory, principal)
    except NotFound as error:
        return _not_found(request, principal, error)
    await to_thread.run_sync(
        audit.log_access, context.session_factory, principal, "export", download.logged_kind,
        download.logged_id, download.detail,
    )  # fmt: skip
    return Response(
        download.content,
        media_type=download.media_type,
        headers={"Content-Disposition": f'attachment; filename="{download.filename}"'},
    )


def _json_bytes(value: dict) -> bytes:
    return json.dumps(value, indent=2, ensure_ascii=False).encode("utf-8")


def _report(
    context: ServiceContext, result_id: str, session_factory: sessionmaker[Session], principal: Principal
) -> Download:
    content = report_xlsx(session_factory, context.settings, context.key, result_id, principal)
    return Download(content, XLSX_MEDIA_TYPE, f"co2ta-report-{result_id}.xlsx", "report", result_id)


def _result(result_id: str, session_factory: sessionmaker[Session], principal: Principal) -> Download:
    content = _json_bytes(result_view(session_factory, result_id, principal))
    return Download(content, "application/json", f"co2ta-result-{result_id}.json", "result", result_id)


def _ec_record(result_id: str, session_factory: sessionmaker[Session], principal: Principal) -> Download:
    notification_id = result_view(session_factory, result_id, principal)["notification_id"]
    if not notification_id:  # only type-approval runs send one
        raise NotFound("EC record of result", result_id)
    record = notification_view(session_factory, notification_id, principal)["record"]
    return Download(_json_bytes(record), "application/json", f"co2ta-ec-record-{result_id}.json",
                    "notification", notification_id)  # fmt: skip


@router.get("/results/{result_id}/report.xlsx")
async def report_download(request: Request, context: Context, result_id: str) -> Response:
    return await _download(request, context, partial(_report, context, result_id))


@router.get("/results/{result_id}/result.json")
async def result_download(request: Request, context: Context, result_id: str) -> Response:
    return await _download(request, context, partial(_result, result_id))


@router.get("/results/{result_id}/ec-record.json")
async def record_download(request: Request, context: Context, result_id: str) -> Response:
    return await _download(request, context, partial(_ec_record, result_id))


AUDIT_TEXT_FILTERS = (
    "manufacturer",
    "authority",
    "fuel_type",
    "gearbox_type",
    "mode",
    "verdict",
    "model_version",
    "deviation_cycle",
)


def audit_filters(query: dict[str, str]) -> tuple[audit.AuditFilters, dict[str, str], list[dict]]:
    """The audit filters from the page's query string: the filters, the form's values and the errors
    (each naming the field, the value and the rule, shown next to the form)."""
    values = {field.name: query.get(field.name, "").strip() for field in fields(audit.AuditFilters)}
    chosen, errors = {}, []
    for name in AUDIT_TEXT_FILTERS:
        if values[name]:
            chosen[name] = values[name]
    for name in ("deviation_min_pct", "deviation_max_pct"):
        if values[name]:
            try:
                chosen[name] = float(values[name])
            except ValueError:
                errors.append(_field_error(name, values[name], "number", "must be a number, e.g. -2.5"))
    for name in ("created_from", "created_to"):
        if values[name]:
            try:
                moment = datetime.fromisoformat(values[name])
                chosen[name] = moment if moment.tzinfo else moment.replace(tzinfo=UTC)
            except ValueError:
                errors.append(_field_error(name, values[name], "date", "must be a date as YYYY-MM-DD"))
    if values["sampled"] in ("yes", "no"):
        chosen["sampled"] = values["sampled"] == "yes"
    elif values["sampled"]:
        errors.append(_field_error("sampled", values["sampled"], "one_of", "must be yes or no"))
    if errors:
        return audit.AuditFilters(), values, errors
    return audit.AuditFilters(**chosen), values, errors


AUDIT_PAGE_ROWS = 100


@router.get("/audit/results")
async def audit_results_page(request: Request, context: Context, offset: int = 0) -> HTMLResponse:
    principal = await require_principal(request, context, (AUDITOR,))
    filters, values, errors = audit_filters(dict(request.query_params))
    page = await to_thread.run_sync(
        audit.results_page, context.session_factory, principal, filters, AUDIT_PAGE_ROWS, max(offset, 0)
    )
    await to_thread.run_sync(
        audit.log_access,
        context.session_factory,
        principal,
        "read",
        "audit_results",
        None,
        {"page": "portal"},
    )
    query = {name: value for name, value in values.items() if value}
    return render(request, "audit_results.html", principal, page=page, values=values, errors=errors,
                  query=query, page_rows=AUDIT_PAGE_ROWS)  # fmt: skip


AUDIT_EXPORTS = {
    "csv": (audit.export_csv, "text/csv; charset=utf-8"),
    "xlsx": (audit.export_xlsx, XLSX_MEDIA_TYPE),
}


@router.get("/audit/results.{extension}")
async def audit_export(request: Request, context: Context, extension: str) -> Response:
    """The results the page's filters select, as the audit API's CSV or xlsx export (and logged as it)."""
    if extension not in AUDIT_EXPORTS:
        principal = await require_principal(request, context, (AUDITOR,))
        return _problem_page(request, principal, 404, "No such export",
                             f"Exports are {' and '.join(AUDIT_EXPORTS)} files, not {extension[:20]}.")  # fmt: skip
    export, media_type = AUDIT_EXPORTS[extension]
    filters, _values, errors = audit_filters(dict(request.query_params))
    if errors:
        principal = await require_principal(request, context, (AUDITOR,))
        return _problem_page(request, principal, 422, "Filters to fix", "; ".join(
            f"{error['loc']} {error['value']!r}: {error['message']}" for error in errors))  # fmt: skip

    def exported(session_factory: sessionmaker[Session], principal: Principal) -> Download:
        content, rows = export(session_factory, principal, filters)
        return Download(content, media_type, f"co2ta-audit-results.{extension}", f"audit_results_{extension}",
                        detail=audit.filters_detail(filters, rows=rows, page="portal"))  # fmt: skip

    return await _download(request, context, exported, (AUDITOR,))


def _all_deviations(
    context: ServiceContext, principal: Principal, filters: audit.AuditFilters
) -> dict[str, list[float]]:
    deviations: dict[str, list[float]] = {cycle: [] for cycle in audit.NEDC_CYCLES}
    offset = 0
    while True:
        page = audit.results_page(context.session_factory, principal, filters, audit.MAX_PAGE, offset)
        for item in page["items"]:
            for cycle in audit.NEDC_CYCLES:
                if item[cycle]["deviation_pct"] is not None:
                    deviations[cycle].append(item[cycle]["deviation_pct"])
        offset += len(page["items"])
        if not page["items"] or offset >= page["total"]:
            return deviations


@router.get("/audit/statistics")
async def audit_statistics_page(request: Request, context: Context) -> HTMLResponse:
    principal = await require_principal(request, context, (AUDITOR,))
    filters, values, errors = audit_filters(dict(request.query_params))
    statistics = await to_thread.run_sync(audit.statistics_view, context.session_factory, principal, filters)
    deviations = await to_thread.run_sync(_all_deviations, context, principal, filters)
    await to_thread.run_sync(
        audit.log_access,
        context.session_factory,
        principal,
        "read",
        "audit_statistics",
        None,
        {"page": "portal"},
    )
    tolerance = context.settings.verdict_policy.tolerance_pct
    histograms = {
        cycle: histogram(
            f"{TEST_NAMES[cycle]}: deviation of predicted from declared CO2",
            "deviation (predicted / declared - 1) [%]",
            values_pct,
            DEVIATION_BIN_PCT,
            [
                (-statistics["band_pct"], f"-{statistics['band_pct']:g} %"),
                (tolerance, f"tolerance {tolerance:g} %"),
            ],
        )
        for cycle, values_pct in deviations.items()
    }
    query = {name: value for name, value in values.items() if value}
    return render(request, "audit_statistics.html", principal, statistics=statistics, histograms=histograms, bin_pct=DEVIATION_BIN_PCT,
                  values=values, errors=errors, query=query)  # fmt: skip


STEP_LABELS = {
    "accept_declared": "Accept the confirmed declared values",
    "accept_correlation": "Take the correlation values as official",
    "request_test": "Ask for a physical NEDC test",
    "close": "Close the case with its official values",
}
TEST_FORM_FIELDS = ("vehicle", "co2_g_km", "udc_g_km", "eudc_g_km", "laboratory", "test_reference", "test_date")


async def _case_page(
    request: Request, context: ServiceContext, principal: Principal, family_id: str, status_code: int = 200,
    **shown,
) -> HTMLResponse:
    """The family's time line, values and the forms of the steps the signed-in role may take now."""
    try:
        case = await to_thread.run_sync(case_view, context.session_factory, context.settings, context.key,
                                        family_id, principal)  # fmt: skip
    except NotFound as error:
        return _not_found(request, principal, error)
    mine = [step["step"] for step in case["next_steps"] if step["role"] == principal.role]
    return render(request, "case.html", principal, status_code, case=case, steps=mine, step_labels=STEP_LABELS,
                  test_fields=TEST_FORM_FIELDS, **shown)  # fmt: skip


@router.get("/cases/{family_id}")
async def case_page(request: Request, context: Context, family_id: str) -> HTMLResponse:
    principal = await require_principal(request, context)
    page = await _case_page(request, context, principal, family_id)
    if page.status_code == 200:
        await to_thread.run_sync(audit.log_access, context.session_factory, principal, "read", "case", None,
                                 {"family_id": family_id, "page": "portal"})  # fmt: skip
    return page


def _chain(family_id: str, context: ServiceContext, session_factory, principal: Principal) -> Download:
    view = case_view(session_factory, context.settings, context.key, family_id, principal)
    records = [item["record"] for item in view["records"]]
    return Download(_json_bytes(records), "application/json", f"co2ta-chain-{family_id}.json", "case_chain",
                    detail={"family_id": family_id})  # fmt: skip


def _case_record(family_id: str, sequence: int, context: ServiceContext, session_factory, principal) -> Download:
    records = case_view(session_factory, context.settings, context.key, family_id, principal)["records"]
    if not 1 <= sequence <= len(records):
        raise NotFound(f"record of case {family_id} with sequence", str(sequence))
    record = records[sequence - 1]["record"]
    return Download(_json_bytes(record), "application/json", f"co2ta-record-{family_id}-{sequence}.json",
                    "case_record", record["record_id"], {"family_id": family_id})  # fmt: skip


def _test_report_file(family_id: str, test_id: str, session_factory, principal) -> Download:
    test = test_report(session_factory, family_id, test_id, principal)
    return Download(test.report, test.report_media_type, test.report_filename, "test_report", test.id,
                    {"family_id": family_id})  # fmt: skip


@router.get("/cases/{family_id}/chain.json")
async def case_chain_download(request: Request, context: Context, family_id: str) -> Response:
    return await _download(request, context, partial(_chain, family_id, context))


@router.get("/cases/{family_id}/records/{sequence}.json")
async def case_record_download(request: Request, context: Context, family_id: str, sequence: int) -> Response:
    return await _download(request, context, partial(_case_record, family_id, sequence, context))


@router.get("/cases/{family_id}/tests/{test_id}/report")
async def case_test_report_download(request: Request, context: Context, family_id: str, test_id: str) -> Response:
    return await _download(request, context, partial(_test_report_file, family_id, test_id))


async def _case_action(request, context, principal, family_id: str, act: Callable[[], dict], values: dict) -> Response:
    """Runs a step for the portal: back to the case page on success, or the page with what went wrong."""
    try:
        await to_thread.run_sync(act)
    except InputErrors as invalid:
        return await _case_page(request, context, principal, family_id, 422, errors=invalid.as_list(), values=values)
    except (Conflict, WrongRole) as refused:
        status = 409 if isinstance(refused, Conflict) else 403
        return await _case_page(request, context, principal, family_id, status, refusal=str(refused), values=values)
    except NotFound as error:
        return _not_found(request, principal, error)
    return RedirectResponse(f"{PREFIX}/cases/{quote(family_id)}", status_code=303)


FORM_EXPIRED = InputError("form", None, "csrf", "the form had expired; reload the page and send it again")


@router.post("/cases/{family_id}/steps")
async def case_step(request: Request, context: Context, family_id: str) -> Response:
    principal = await require_principal(request, context, SUBMITTING_ROLES)
    form = await request.form(max_files=0, max_fields=4)
    step, reason = str(form.get("step") or ""), str(form.get("reason") or "")[:2000] or None

    def act() -> dict:
        if not _csrf_valid(request, form.get("csrf_token")):
            raise InputErrors([FORM_EXPIRED])
        return take_step(context.session_factory, context.settings, context.key, family_id, step, principal, reason)

    return await _case_action(request, context, principal, family_id, act, {"reason": reason or ""})


@router.post("/cases/{family_id}/tests")
async def case_test(request: Request, context: Context, family_id: str) -> Response:
    principal = await require_principal(request, context, (AUTHORITY,))
    form = await request.form(max_files=1, max_fields=14, max_part_size=context.settings.max_upload_bytes)
    values = {name: str(form.get(name) or "").strip() for name in (*TEST_FORM_FIELDS, "reason")}
    upload_file = form.get("report")
    report = await upload_file.read() if isinstance(upload_file, UploadFile) and upload_file.filename else b""

    def act() -> dict:
        errors = [] if _csrf_valid(request, form.get("csrf_token")) else [FORM_EXPIRED]
        numbers = {}
        for name in ("co2_g_km", "udc_g_km", "eudc_g_km"):
            try:
                numbers[name] = float(values[name])
            except ValueError:
                errors.append(InputError(name, values[name], "number", f"{name} must be a number of g/km, e.g. 158.4"))
        try:
            test_date = date.fromisoformat(values["test_date"])
        except ValueError:
            errors.append(InputError("test_date", values["test_date"], "date", "the test date must be YYYY-MM-DD"))
        if values["vehicle"] not in VEHICLES:
            errors.append(InputError("vehicle", values["vehicle"], "one_of", "the vehicle must be H or L"))
        if not report:
            errors.append(InputError("report", None, "required", "choose the test report (PDF or xlsx)"))
        if errors:
            raise InputErrors(errors)
        measured = MeasuredTest(
            vehicle=values["vehicle"], laboratory=values["laboratory"], test_reference=values["test_reference"],
            test_date=test_date, report=report, report_filename=upload_file.filename,
            far_from_prediction_confirmed=form.get("confirm_far_from_prediction") == "yes",
            correction=form.get("correction") == "yes", reason=values["reason"] or None, **numbers,
        )  # fmt: skip
        return record_test(context.session_factory, context.settings, context.key, family_id, measured, principal)

    return await _case_action(request, context, principal, family_id, act, values)
