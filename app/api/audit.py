"""The audit API (role auditor): filterable results, deviation statistics, CSV/xlsx exports, access log.

Filters (all optional, combined with AND): ``manufacturer`` (organisation name or WMI), ``authority``
(name of the authority overseeing the manufacturer), ``fuel_type``, ``gearbox_type``, ``mode``,
``created_from``/``created_to`` (ISO 8601, UTC when without zone; ``created_to`` exclusive), ``deviation_min_pct``/
``deviation_max_pct`` (on ``deviation_cycle`` nedc_h or nedc_l; either cycle when absent), ``verdict``,
``sampled``, ``model_version``. Every call is recorded in the access log.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query
from fastapi.responses import Response

from app.api.auth import Auditor
from app.api.dependencies import Context
from app.media import XLSX_MEDIA_TYPE
from app.services.audit import (
    AuditFilters,
    access_log_page,
    csv_bytes,
    export_csv,
    export_xlsx,
    filters_detail,
    log_access,
    results_page,
    statistics_view,
    xlsx_bytes,
)
from app.services.cases import DEVIATION_COLUMNS, deviation_factor_rows, deviation_factors

router = APIRouter(prefix="/api/v1/audit", tags=["audit"])


def audit_filters(
    manufacturer: str | None = Query(None, max_length=200, description="organisation name or WMI"),
    authority: str | None = Query(None, max_length=200, description="overseeing authority's name"),
    fuel_type: str | None = Query(None, max_length=32),
    gearbox_type: Literal["manual", "automatic", "cvt"] | None = None,
    mode: Literal["ta", "declaration", "engineering"] | None = None,
    created_from: Annotated[datetime | None, Query(description="ISO 8601, inclusive")] = None,
    created_to: Annotated[datetime | None, Query(description="ISO 8601, exclusive")] = None,
    deviation_min_pct: float | None = None,
    deviation_max_pct: float | None = None,
    deviation_cycle: Literal["nedc_h", "nedc_l"] | None = None,
    verdict: Literal["confirmed", "not_confirmed", "model_quality_failed", "not_declared"] | None = None,
    sampled: bool | None = None,
    model_version: str | None = Query(None, max_length=64),
) -> AuditFilters:
    return AuditFilters(
        manufacturer=manufacturer,
        authority=authority,
        fuel_type=fuel_type,
        gearbox_type=gearbox_type,
        mode=mode,
        created_from=_utc(created_from),
        created_to=_utc(created_to),
        deviation_min_pct=deviation_min_pct,
        deviation_max_pct=deviation_max_pct,
        deviation_cycle=deviation_cycle,
        verdict=verdict,
        sampled=sampled,
        model_version=model_version,
    )


Filters = Annotated[AuditFilters, Depends(audit_filters)]
Manufacturer = Annotated[str | None, Query(max_length=200, description="organisation name")]


def _utc(moment: datetime | None) -> datetime | None:
    """A time without a zone is taken as UTC (the service's time base)."""
    return moment.replace(tzinfo=UTC) if moment is not None and moment.tzinfo is None else moment


@router.get("/results")
def list_results(
    context: Context,
    principal: Auditor,
    filters: Filters,
    limit: int = Query(100, ge=1, le=1000),
    offset: int = Query(0, ge=0),
) -> dict:
    page = results_page(context.session_factory, principal, filters, limit, offset)
    log_access(
        context.session_factory,
        principal,
        "read",
        "audit_results",
        None,
        filters_detail(filters, offset=offset),
    )
    return page


@router.get("/statistics")
def get_statistics(context: Context, principal: Auditor, filters: Filters) -> dict:
    view = statistics_view(context.session_factory, principal, filters)
    log_access(context.session_factory, principal, "read", "audit_statistics", None, filters_detail(filters))
    return view


@router.get("/results.csv", response_class=Response, responses={200: {"content": {"text/csv": {}}}})
def export_results_csv(context: Context, principal: Auditor, filters: Filters) -> Response:
    data, rows = export_csv(context.session_factory, principal, filters)
    log_access(
        context.session_factory,
        principal,
        "export",
        "audit_results_csv",
        None,
        filters_detail(filters, rows=rows),
    )
    return Response(
        data,
        media_type="text/csv; charset=utf-8",
        headers={"Content-Disposition": 'attachment; filename="co2ta-audit-results.csv"'},
    )


@router.get("/results.xlsx", response_class=Response, responses={200: {"content": {XLSX_MEDIA_TYPE: {}}}})
def export_results_xlsx(context: Context, principal: Auditor, filters: Filters) -> Response:
    data, rows = export_xlsx(context.session_factory, principal, filters)
    log_access(
        context.session_factory,
        principal,
        "export",
        "audit_results_xlsx",
        None,
        filters_detail(filters, rows=rows),
    )
    return Response(
        data,
        media_type=XLSX_MEDIA_TYPE,
        headers={"Content-Disposition": 'attachment; filename="co2ta-audit-results.xlsx"'},
    )


@router.get("/access-log")
def get_access_log(
    context: Context,
    principal: Auditor,
    limit: int = Query(100, ge=1, le=1000),
    offset: int = Query(0, ge=0),
) -> dict:
    page = access_log_page(context.session_factory, limit, offset)
    log_access(context.session_factory, principal, "read", "access_log", None, {"offset": offset})
    return page


@router.get("/deviation-factors")
def get_deviation_factors(context: Context, principal: Auditor, manufacturer: Manufacturer = None) -> dict:
    """Per manufacturer: its sampled families, their De, the count of verification factor 1 and the fleet
    correction it implies."""
    view = deviation_factors(context.session_factory, context.settings, principal, manufacturer)
    log_access(context.session_factory, principal, "read", "deviation_factors", None, {"manufacturer": manufacturer})
    return view


@router.get("/deviation-factors.{extension}", response_class=Response,
            responses={200: {"content": {"text/csv": {}, XLSX_MEDIA_TYPE: {}}}})  # fmt: skip
def export_deviation_factors(
    extension: Literal["csv", "xlsx"], context: Context, principal: Auditor, manufacturer: Manufacturer = None
) -> Response:
    rows = deviation_factor_rows(deviation_factors(context.session_factory, context.settings, principal, manufacturer))
    log_access(context.session_factory, principal, "export", f"deviation_factors_{extension}", None,
               {"manufacturer": manufacturer, "rows": len(rows)})  # fmt: skip
    if extension == "csv":
        data, media_type = csv_bytes(DEVIATION_COLUMNS, rows), "text/csv; charset=utf-8"
    else:
        data, media_type = xlsx_bytes(DEVIATION_COLUMNS, rows, "deviation factors"), XLSX_MEDIA_TYPE
    return Response(
        data,
        media_type=media_type,
        headers={"Content-Disposition": f'attachment; filename="co2ta-deviation-factors.{extension}"'},
    )
