"""GET /metrics: Prometheus text format (queue depth, job durations, failures, deliveries, requests), for
admin and auditor keys (Prometheus sends one with its ``authorization`` scrape setting)."""

from __future__ import annotations

from fastapi import APIRouter, FastAPI, Request
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from sqlalchemy.orm import Session, sessionmaker

from app.api.auth import MetricsReader
from app.observability import RequestMetricsMiddleware, ServiceMetrics

router = APIRouter(tags=["health"])


@router.get("/metrics", response_class=Response, responses={200: {"content": {CONTENT_TYPE_LATEST: {}}}})
def metrics(request: Request, _reader: MetricsReader) -> Response:
    return Response(generate_latest(request.app.state.metrics.registry), media_type=CONTENT_TYPE_LATEST)


def install_metrics(app: FastAPI, session_factory: sessionmaker[Session]) -> None:
    """Times every request (outermost middleware, so refusals by the other middleware count too) and
    serves ``/metrics``."""
    app.state.metrics = ServiceMetrics(session_factory)
    app.include_router(router)
    app.add_middleware(RequestMetricsMiddleware, metrics=app.state.metrics)
