"""Family cases after the verdict (``app.ta.lifecycle``): the time line, the manufacturer's choice, the
authority's acceptance, physical tests and closing, each a new signed record chained to the first EC
record."""

from __future__ import annotations

from datetime import date
from typing import Annotated, Literal

from fastapi import APIRouter, File, Form, UploadFile
from fastapi.responses import Response
from pydantic import BaseModel, Field

from app.api.auth import DataReader, allow
from app.api.dependencies import Context
from app.inputs.errors import InputError, InputErrors
from app.security import AUTHORITY, MANUFACTURER, Principal
from app.services.audit import log_access
from app.services.cases import MeasuredTest, case_view, record_test, take_step, test_report
from app.ta.lifecycle import DECISIONS

router = APIRouter(prefix="/api/v1", tags=["cases"])
CaseActor = Annotated[Principal, allow(MANUFACTURER, AUTHORITY, action="take a step of a family case")]
TestRecorder = Annotated[Principal, allow(AUTHORITY, action="record a physical NEDC test")]


class StepRequest(BaseModel):
    step: Literal[DECISIONS] = Field(
        description="accept_declared, close (authority); accept_correlation, request_test (manufacturer)"
    )
    reason: str | None = Field(None, max_length=2000)


@router.get("/cases/{family_id}")
def get_case(family_id: str, context: Context, principal: DataReader) -> dict:
    view = case_view(context.session_factory, context.settings, context.key, family_id, principal)
    log_access(context.session_factory, principal, "read", "case", None, {"family_id": family_id})
    return view


@router.post("/cases/{family_id}/steps")
def post_step(family_id: str, body: StepRequest, context: Context, principal: CaseActor) -> dict:
    return take_step(
        context.session_factory, context.settings, context.key, family_id, body.step, principal, body.reason
    )


@router.post("/cases/{family_id}/tests", status_code=201)
def post_test(
    family_id: str,
    context: Context,
    principal: TestRecorder,
    vehicle: Annotated[Literal["H", "L"], Form()],
    co2_g_km: Annotated[float, Form(gt=0, description="measured NEDC CO2, combined")],
    udc_g_km: Annotated[float, Form(gt=0)],
    eudc_g_km: Annotated[float, Form(gt=0)],
    laboratory: Annotated[str, Form(min_length=1, max_length=200)],
    test_reference: Annotated[str, Form(min_length=1, max_length=200)],
    test_date: Annotated[date, Form(description="ISO 8601 date of the test")],
    report: Annotated[UploadFile, File(description="the test report, PDF or xlsx")],
    confirm_far_from_prediction: Annotated[bool, Form()] = False,
    correction: Annotated[
        bool, Form(description="corrects the vehicle's recorded test (needs a reason)")
    ] = False,
    reason: Annotated[str | None, Form(max_length=2000)] = None,
) -> dict:
    content = report.file.read(context.settings.max_upload_bytes + 1)
    if len(content) > context.settings.max_upload_bytes:
        raise InputErrors([InputError("report", report.filename, "max_size",
                                      f"the test report is larger than {context.settings.max_upload_bytes} bytes")])  # fmt: skip
    measured = MeasuredTest(
        vehicle=vehicle, co2_g_km=co2_g_km, udc_g_km=udc_g_km, eudc_g_km=eudc_g_km, laboratory=laboratory,
        test_reference=test_reference, test_date=test_date, report=content,
        report_filename=report.filename or "report", far_from_prediction_confirmed=confirm_far_from_prediction,
        correction=correction, reason=reason,
    )  # fmt: skip
    return record_test(context.session_factory, context.settings, context.key, family_id, measured, principal)


@router.get("/cases/{family_id}/tests/{test_id}/report", response_class=Response)
def get_test_report(family_id: str, test_id: str, context: Context, principal: DataReader) -> Response:
    test = test_report(context.session_factory, family_id, test_id, principal)
    log_access(context.session_factory, principal, "export", "test_report", test_id, {"family_id": family_id})
    return Response(
        test.report,
        media_type=test.report_media_type,
        headers={
            "Content-Disposition": f'attachment; filename="{test.report_filename}"',
            "X-Content-SHA256": test.report_sha256,
        },
    )
