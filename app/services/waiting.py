"""Waiting for jobs to end, locally (database) or remotely (HTTP), and the printed result summary."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
from sqlalchemy.orm import Session, sessionmaker

from app.inputs.errors import refusal_line
from app.media import XLSX_MEDIA_TYPE
from app.security import Principal
from app.services.results import job_view

FINAL_STATES = ("succeeded", "failed")
XLSX_SUFFIXES = (".xlsx", ".xlsm")


class JobDidNotSucceed(RuntimeError):
    pass


def wait_for_job(
    session_factory: sessionmaker[Session], job_id: str, timeout_seconds: float, principal: Principal
) -> dict:
    deadline = time.monotonic() + timeout_seconds
    while True:
        job = job_view(session_factory, job_id, principal)
        if job["status"] in FINAL_STATES:
            return job
        if time.monotonic() > deadline:
            raise TimeoutError(f"job {job_id} still {job['status']} after {timeout_seconds:g} s")
        time.sleep(0.2)


def submit_file_and_wait(base_url: str, path: Path, mode: str, timeout_seconds: float, api_key: str) -> dict:
    """Submits ``path`` to a running service with ``api_key``, waits for its job and returns the result JSON.

    Raises ``JobDidNotSucceed`` with the service's explanation when the input is refused or the job fails."""
    with httpx.Client(base_url=base_url, timeout=30.0, headers={"Authorization": f"Bearer {api_key}"}) as client:
        data = path.read_bytes()
        if path.suffix.lower() in XLSX_SUFFIXES:
            response = client.post(
                "/api/v1/submissions", data={"mode": mode}, files={"file": (path.name, data, XLSX_MEDIA_TYPE)}
            )
        else:
            response = client.post(
                "/api/v1/submissions",
                params={"mode": mode},
                content=data,
                headers={"content-type": "application/json"},
            )
        if response.status_code != 202:
            raise JobDidNotSucceed(_refusal(response))
        job_url = response.json()["job_url"]
        deadline = time.monotonic() + timeout_seconds
        while (job := client.get(job_url).json())["status"] not in FINAL_STATES:
            if time.monotonic() > deadline:
                raise TimeoutError(f"job {job['job_id']} still {job['status']} after {timeout_seconds:g} s")
            time.sleep(0.5)
        if job["status"] != "succeeded":
            raise JobDidNotSucceed(
                f"job {job['job_id']} failed after {job['attempts']} attempt(s): {job['error']}"
            )
        return client.get(job["result_url"]).json()


def _refusal(response: httpx.Response) -> str:
    try:
        body = response.json()
    except ValueError:
        return f"HTTP {response.status_code}: {response.text[:500]}"
    lines = [f"HTTP {response.status_code}: {body.get('detail')}"]
    lines += [f"  {refusal_line(error)}" for error in body.get("errors", [])]
    return "\n".join(lines)


def result_summary(result: dict) -> str:
    """A few lines a person reads: per NEDC vehicle predicted vs declared, deviation, verdict, draw."""
    verdict = result["verdict"]
    lines = [
        f"result {result['result_id']}  family {result['family_id']}  mode {result['mode']}  "
        f"model {result['model_version']}  policy {result['policy_version']}",
    ]
    for cycle, values in verdict["cycles"].items():
        if values is None:
            lines.append(f"  {cycle.upper().replace('_', '-')}: not in this family (a one-vehicle family)")
            continue
        predicted, declared, deviation = (
            values["predicted_g_km"],
            values["declared_g_km"],
            values["deviation_pct"],
        )
        interval = values.get("interval_g_km")
        lines.append(
            f"  {cycle.upper().replace('_', '-')}: predicted {_number(predicted)} g/km"
            + (f" (95 % interval {_number(interval[0])}-{_number(interval[1])})" if interval else "")
            + f", declared {_number(declared)} g/km, deviation {_number(deviation, '+.2f')} % -> {values['message']}"
        )
    lines.append(f"  verdict: {verdict['overall']} ({verdict['message']})")
    for failure in verdict["failures"]:
        lines.append(f"    quality failure: {failure}")
    lines.append(f"  sampling: {result['sampling']['message']}")
    if result.get("notification_id"):
        lines.append(f"  EC record: {result['notification_url']}")
    return "\n".join(lines)


def _number(value: float | None, spec: str = ".1f") -> str:
    return "n/a" if value is None else format(value, spec)
