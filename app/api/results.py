"""GET /api/v1/results/{id} (JSON with verdict, deviations and sampling) and its xlsx report."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from app.api.auth import DataReader
from app.api.dependencies import Context
from app.media import XLSX_MEDIA_TYPE
from app.services.audit import log_access
from app.services.results import report_xlsx, result_view

router = APIRouter(prefix="/api/v1", tags=["results"])


@router.get("/results/{result_id}")
def get_result(result_id: str, context: Context, principal: DataReader) -> dict:
    view = result_view(context.session_factory, result_id, principal)
    log_access(context.session_factory, principal, "read", "result", result_id)
    return view


@router.get(
    "/results/{result_id}/report.xlsx",
    response_class=Response,
    responses={200: {"content": {XLSX_MEDIA_TYPE: {}}}},
)
def get_report(result_id: str, context: Context, principal: DataReader) -> Response:
    report = report_xlsx(context.session_factory, result_id, principal)
    log_access(context.session_factory, principal, "export", "report", result_id)
    return Response(
        report,
        media_type=XLSX_MEDIA_TYPE,
        headers={"Content-Disposition": f'attachment; filename="co2ta-report-{result_id}.xlsx"'},
    )
