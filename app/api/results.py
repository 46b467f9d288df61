"""GET /api/v1/results/{id} (JSON with verdict, deviations and sampling) and its xlsx report."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field

from app.api.auth import DataReader
from app.api.dependencies import Context
from app.media import XLSX_MEDIA_TYPE
from app.services.audit import log_access
from app.services.results import report_xlsx, result_view

router = APIRouter(prefix="/api/v1", tags=["results"])


class _Open(BaseModel):
    """A documented part of the result view; it may hold more fields than are described."""

    model_config = ConfigDict(extra="allow")


class PredictedCycle(_Open):
    """A predicted cycle of the result document (NEDC-H/L, or a WLTP self-check)."""

    co2_g_km: float | None
    phases_g_km: dict[str, float | None]
    interval_g_km: list[float] = Field(description="95 % interval [low, high] of the prediction", min_length=2, max_length=2)
    sigma_g_km: float = Field(description="standard deviation of the prediction")
    variance_shares: dict[str, float] = Field(
        description="share of the variance from each source: co2_parameters, engine_speed, coolant_temperature, "
        "alternator, structural"
    )
    phase_intervals_g_km: dict[str, list[float]] | None = Field(
        None, description="per NEDC phase (udc, eudc): its own 95 % interval [low, high]; absent on a WLTP self-check"
    )
    phase_sigmas_g_km: dict[str, float] | None = Field(None, description="per NEDC phase: its standard deviation")
    interval_widened_by: list[str] | None = Field(
        None, description="what widened the structural part of an NEDC's intervals beyond its gearbox type's term: "
        "shape_terms_at_priors, quality_check_failed, load_signal_left_out, gearbox_without_truth"
    )


class ResultDocument(_Open):
    """The stored result document (schema co2ta.result/4); a vehicle a one-vehicle family lacks is null."""

    schema_: str = Field(alias="schema")
    model_version: str
    nedc_h: PredictedCycle | None
    nedc_l: PredictedCycle | None
    wltp_h: PredictedCycle | None
    wltp_l: PredictedCycle | None


class CycleVerdict(_Open):
    declared_g_km: float | None
    predicted_g_km: float | None
    interval_g_km: list[float] | None = Field(description="the prediction's 95 % interval [g/km]")
    deviation_pct: float | None = Field(description="(predicted / declared − 1) · 100")
    deviation_interval_pct: list[float] | None = Field(description="the deviation at the interval's bounds")
    declared_in_interval: bool | None = Field(description="whether the declared value lies inside the interval")
    outcome: str
    message: str


class Verdict(_Open):
    overall: str
    message: str
    cycles: dict[str, CycleVerdict | None]
    policy: dict


class ResultView(_Open):
    """A result: the verdict, the deviations with their intervals, the sampling draw and the document."""

    result_id: str
    policy_version: str
    verdict: Verdict
    deviation_pct: dict[str, float | None]
    document: ResultDocument


@router.get("/results/{result_id}", responses={200: {"model": ResultView}})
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
    report = report_xlsx(context.session_factory, context.settings, context.key, result_id, principal)
    log_access(context.session_factory, principal, "export", "report", result_id)
    return Response(
        report,
        media_type=XLSX_MEDIA_TYPE,
        headers={"Content-Disposition": f'attachment; filename="co2ta-report-{result_id}.xlsx"'},
    )
