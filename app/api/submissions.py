"""POST /api/v1/submissions: a JSON case as the body, or a CO2MPAS workbook as a multipart upload."""

from __future__ import annotations

import logging
import time
from typing import Literal

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import JSONResponse
from pydantic import TypeAdapter, ValidationError

from app.api.auth import Submitter
from app.api.dependencies import Context, submit_input
from app.api.errors import invalid_input_response
from app.inputs.schema import CaseInput
from app.observability import submission_stages
from app.services.submissions import MODES, AcceptedSubmission

router = APIRouter(prefix="/api/v1", tags=["submissions"])
log = logging.getLogger("co2ta.api")
_MODE = TypeAdapter(Literal["ta", "declaration", "engineering"])


def case_schema_components() -> dict:
    """The JSON input format (``app.inputs.schema.CaseInput``) and its parts, as OpenAPI components."""
    schema = CaseInput.model_json_schema(ref_template="#/components/schemas/{model}")
    components = schema.pop("$defs", {})
    components["CaseInput"] = schema
    return components


_REQUEST_BODY = {
    "required": True,
    "content": {
        "application/json": {"schema": {"$ref": "#/components/schemas/CaseInput"}},
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "properties": {
                    "file": {"type": "string", "format": "binary", "description": "CO2MPAS input workbook"},
                    "mode": {"type": "string", "enum": list(MODES)},
                },
                "required": ["file"],
            }
        },
    },
}


@router.post(
    "/submissions",
    status_code=202,
    openapi_extra={"requestBody": _REQUEST_BODY},
    responses={
        202: {
            "description": "accepted and queued",
            "headers": {
                "Location": {"description": "the job's URL", "schema": {"type": "string"}},
                "Server-Timing": {
                    "description": "validation;dur=…, persistence;dur=… (in the submission process) and "
                    "total;dur=… (the request in the API), in ms",
                    "schema": {"type": "string"},
                },
            },
        },
        413: {"description": "too large"},
        422: {},
    },
)
async def create_submission(
    request: Request,
    context: Context,
    principal: Submitter,
    mode: Literal["ta", "declaration", "engineering"] = Query(
        "declaration", description="how the case is judged"
    ),
) -> JSONResponse:
    """Validates the input synchronously. Invalid input gets 422 with every error and nothing is stored;
    valid input is stored and queued, and the answer names the job to poll. Its ``Server-Timing``
    header says where the time went (``server_timing``)."""
    started = time.perf_counter()
    content_type = request.headers.get("content-type", "")
    filename = None
    if content_type.startswith("multipart/form-data"):
        form = await request.form(max_files=1, max_fields=5, max_part_size=context.settings.max_upload_bytes)
        upload = form.get("file")
        if upload is None or isinstance(upload, str):
            return invalid_input_response(
                [
                    {
                        "loc": "file",
                        "value": None,
                        "rule": "required",
                        "message": "a multipart upload needs a file field.",
                    }
                ]
            )
        if "mode" in form:
            try:
                mode = _MODE.validate_python(form["mode"])
            except ValidationError:
                return invalid_input_response(
                    [
                        {
                            "loc": "mode",
                            "value": str(form["mode"])[:200],
                            "rule": "one_of",
                            "message": f"{str(form['mode'])[:200]!r} is not one of {', '.join(MODES)}.",
                        }
                    ]
                )
        data = await upload.read()
        filename, content_type = upload.filename, upload.content_type
    else:
        data = await request.body()
    if len(data) > context.settings.max_upload_bytes:
        raise HTTPException(413, f"input larger than the limit of {context.settings.max_upload_bytes} bytes")
    accepted = await submit_input(
        request, context, data, mode=mode, principal=principal, filename=filename, content_type=content_type or None
    )
    job_url = f"/api/v1/jobs/{accepted.job_id}"
    log.info(
        "submission %s (%s, mode %s, family %s) queued",
        accepted.submission_id,
        accepted.source_format,
        accepted.mode,
        accepted.family_id,
        extra={"job_id": accepted.job_id},
    )
    return JSONResponse(
        {
            "job_id": accepted.job_id,
            "job_url": job_url,
            "status": "queued",
            "submission_id": accepted.submission_id,
            "mode": accepted.mode,
            "family_id": accepted.family_id,
            "input_sha256": accepted.input_sha256,
            "source_format": accepted.source_format,
            "warnings": accepted.warnings,
            "result_url": f"/api/v1/results/{accepted.job_id}",
        },
        status_code=202,
        headers={"Location": job_url, "Server-Timing": server_timing(accepted, time.perf_counter() - started)},
    )


def server_timing(accepted: AcceptedSubmission, total_seconds: float) -> str:
    """The ``Server-Timing`` header (W3C) of an accepted submission, durations in ms: ``validation`` and
    ``persistence`` as the submission process timed them (absent for a submission recovered after its
    process was lost), and ``total``, the request in the API: reading its body, waiting for a free
    submission process and handing the input over included."""
    stages = {**submission_stages(accepted), "total": total_seconds}
    return ", ".join(f"{stage};dur={seconds * 1000:.2f}" for stage, seconds in stages.items())
