"""Audit queries: the filterable list of results, deviation statistics, CSV/xlsx exports, the access log.

Every query reads ``audit_facts`` (one row per result, written in the result's transaction, covered by
the ledger) joined to its submission and restricted by ``app.security.scope``. Statistics follow the
layout of Fontaras et al. (2018), Table 5 and Fig. 12: per NEDC-H and NEDC-L the deviation
``(predicted / declared − 1) · 100`` in %: count, mean, sample standard deviation, quartiles (inclusive
method, as numpy's default linear percentile), min, max and the share within ±4 %, for all results and
grouped by fuel type and by gearbox type.
"""

from __future__ import annotations

import csv
import io
import statistics
from dataclasses import asdict, dataclass
from datetime import datetime

from sqlalchemy import Row, Select, and_, func, or_, select
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import (
    AccessLogEntry,
    AuditFact,
    FamilyDraw,
    Organisation,
    Oversight,
    Result,
    Submission,
)
from app.security import Principal, scope

NEDC_CYCLES = ("nedc_h", "nedc_l")
WITHIN_BAND_PCT = 4.0  # the paper's ±4 % band
MAX_PAGE = 1000
MAX_EXPORT_ROWS = 100_000


def audit_facts(submission: Row, result: Result, draw: FamilyDraw | Row | None) -> AuditFact:
    """The audit row of a result being written, from its submission, the result and its family draw
    (``None`` outside TA mode)."""
    vehicle = result.document.get("vehicle") or {}
    cycles = result.verdict["cycles"]
    return AuditFact(
        result_id=result.id,
        created_at=result.created_at,
        mode=submission.mode,
        family_id=submission.family_id,
        manufacturer_org_id=submission.manufacturer_org_id,
        fuel_type=vehicle.get("fuel_type"),
        gearbox_type=vehicle.get("gearbox_type"),
        model_version=result.document.get("model_version"),
        verdict=result.verdict["overall"],
        sampled=draw.sampled if draw else None,
        **{
            f"{cycle}_{name}": (cycles.get(cycle) or {}).get(field)
            for cycle in NEDC_CYCLES
            for name, field in (
                ("declared_g_km", "declared_g_km"),
                ("predicted_g_km", "predicted_g_km"),
                ("deviation_pct", "deviation_pct"),
            )
        },
    )


@dataclass(frozen=True)
class AuditFilters:
    manufacturer: str | None = None  # organisation name or WMI
    authority: str | None = None  # name of the authority overseeing the manufacturer
    fuel_type: str | None = None
    gearbox_type: str | None = None
    mode: str | None = None
    created_from: datetime | None = None
    created_to: datetime | None = None
    deviation_min_pct: float | None = None
    deviation_max_pct: float | None = None
    deviation_cycle: str | None = None  # nedc_h | nedc_l; None: either cycle in the range
    verdict: str | None = None
    sampled: bool | None = None
    model_version: str | None = None


def filters_detail(filters: AuditFilters, **extra) -> dict:
    """What the access log records of a filtered read or export: the filters set, and ``extra``."""
    chosen = {name: _plain(value) for name, value in vars(filters).items() if value is not None}
    return {**chosen, **extra}


def _deviation_in_range(cycle: str, filters: AuditFilters):
    column = getattr(AuditFact, f"{cycle}_deviation_pct")
    conditions = [column.is_not(None)]
    if filters.deviation_min_pct is not None:
        conditions.append(column >= filters.deviation_min_pct)
    if filters.deviation_max_pct is not None:
        conditions.append(column <= filters.deviation_max_pct)
    return and_(*conditions)


def _query(principal: Principal, filters: AuditFilters) -> Select:
    manufacturer = Organisation.__table__.alias("manufacturer")
    query = (
        select(
            AuditFact, Submission.manufacturer.label("wmi"), manufacturer.c.name.label("manufacturer_name")
        )
        .join(Result, Result.id == AuditFact.result_id)
        .join(Submission, Submission.id == Result.submission_id)
        .outerjoin(manufacturer, manufacturer.c.id == AuditFact.manufacturer_org_id)
        .where(scope(principal))
    )
    if filters.manufacturer is not None:
        query = query.where(
            or_(manufacturer.c.name == filters.manufacturer, Submission.manufacturer == filters.manufacturer)
        )
    if filters.authority is not None:
        authority = Organisation.__table__.alias("authority")
        overseen = (
            select(Oversight.manufacturer_id)
            .join(authority, authority.c.id == Oversight.authority_id)
            .where(authority.c.name == filters.authority)
        )
        query = query.where(AuditFact.manufacturer_org_id.in_(overseen))
    for name in ("fuel_type", "gearbox_type", "mode", "verdict", "sampled", "model_version"):
        if (value := getattr(filters, name)) is not None:
            query = query.where(getattr(AuditFact, name) == value)
    if filters.created_from is not None:
        query = query.where(AuditFact.created_at >= filters.created_from)
    if filters.created_to is not None:
        query = query.where(AuditFact.created_at < filters.created_to)
    if filters.deviation_min_pct is not None or filters.deviation_max_pct is not None:
        cycles = (filters.deviation_cycle,) if filters.deviation_cycle else NEDC_CYCLES
        query = query.where(or_(*(_deviation_in_range(cycle, filters) for cycle in cycles)))
    return query


def _item(facts: AuditFact, wmi: str | None, manufacturer_name: str | None) -> dict:
    return {
        "result_id": facts.result_id,
        "created_at": facts.created_at.isoformat(),
        "mode": facts.mode,
        "family_id": facts.family_id,
        "manufacturer": manufacturer_name,
        "wmi": wmi,
        "fuel_type": facts.fuel_type,
        "gearbox_type": facts.gearbox_type,
        "model_version": facts.model_version,
        "verdict": facts.verdict,
        "sampled": facts.sampled,
        **{
            cycle: {
                name: getattr(facts, f"{cycle}_{name}")
                for name in ("declared_g_km", "predicted_g_km", "deviation_pct")
            }
            for cycle in NEDC_CYCLES
        },
        "result_url": f"/api/v1/results/{facts.result_id}",
    }


def results_page(
    session_factory: sessionmaker[Session],
    principal: Principal,
    filters: AuditFilters,
    limit: int,
    offset: int,
) -> dict:
    query = _query(principal, filters)
    with session_factory() as session:
        total = session.scalar(select(func.count()).select_from(query.subquery()))
        rows = session.execute(
            query.order_by(AuditFact.created_at, AuditFact.result_id)
            .limit(min(limit, MAX_PAGE))
            .offset(offset)
        ).all()
    return {
        "total": total,
        "limit": limit,
        "offset": offset,
        "filters": {name: _plain(value) for name, value in asdict(filters).items() if value is not None},
        "items": [_item(*row) for row in rows],
    }


def _plain(value):
    return value.isoformat() if isinstance(value, datetime) else value


def _all_rows(session_factory, principal, filters) -> list[tuple]:
    with session_factory() as session:
        return session.execute(
            _query(principal, filters)
            .order_by(AuditFact.created_at, AuditFact.result_id)
            .limit(MAX_EXPORT_ROWS)
        ).all()


def deviation_statistics(values: list[float]) -> dict:
    """Count, mean, sample std, quartiles, min, max and share within ±4 % of deviations in %."""
    if not values:
        return {"count": 0}
    quartiles = statistics.quantiles(values, n=4, method="inclusive") if len(values) > 1 else values * 3
    return {
        "count": len(values),
        "mean_pct": statistics.fmean(values),
        "std_pct": statistics.stdev(values) if len(values) > 1 else None,
        "min_pct": min(values),
        "q1_pct": quartiles[0],
        "median_pct": quartiles[1],
        "q3_pct": quartiles[2],
        "max_pct": max(values),
        "within_4_pct_share": 100.0 * sum(abs(value) <= WITHIN_BAND_PCT for value in values) / len(values),
    }


def statistics_view(
    session_factory: sessionmaker[Session], principal: Principal, filters: AuditFilters
) -> dict:
    rows = [facts for facts, _wmi, _name in _all_rows(session_factory, principal, filters)]
    cycles = {}
    for cycle in NEDC_CYCLES:
        with_deviation = [facts for facts in rows if getattr(facts, f"{cycle}_deviation_pct") is not None]

        def grouped(attribute: str, with_deviation=with_deviation, cycle=cycle) -> dict:
            groups: dict[str, list[float]] = {}
            for facts in with_deviation:
                label = getattr(facts, attribute) or "unknown"
                groups.setdefault(label, []).append(getattr(facts, f"{cycle}_deviation_pct"))
            return {label: deviation_statistics(values) for label, values in sorted(groups.items())}

        cycles[cycle] = {
            "all": deviation_statistics(
                [getattr(facts, f"{cycle}_deviation_pct") for facts in with_deviation]
            ),
            "by_fuel_type": grouped("fuel_type"),
            "by_gearbox_type": grouped("gearbox_type"),
        }
    return {
        "results": len(rows),
        "deviation": "(predicted / declared - 1) * 100, in %",
        "band_pct": WITHIN_BAND_PCT,
        "filters": {name: _plain(value) for name, value in asdict(filters).items() if value is not None},
        "cycles": cycles,
    }


EXPORT_COLUMNS = (
    "result_id", "created_at", "mode", "family_id", "manufacturer", "wmi", "fuel_type", "gearbox_type",
    "model_version", "verdict", "sampled",
    "nedc_h_declared_g_km", "nedc_h_predicted_g_km", "nedc_h_deviation_pct",
    "nedc_l_declared_g_km", "nedc_l_predicted_g_km", "nedc_l_deviation_pct",
)  # fmt: skip


def _export_rows(session_factory, principal, filters) -> list[list]:
    rows = []
    for row in _all_rows(session_factory, principal, filters):
        item = _item(*row)
        for cycle in NEDC_CYCLES:
            for name, value in item.pop(cycle).items():
                item[f"{cycle}_{name}"] = value
        rows.append([item[column] for column in EXPORT_COLUMNS])
    return rows


def csv_bytes(columns: tuple[str, ...], rows: list[list]) -> bytes:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(rows)
    return buffer.getvalue().encode("utf-8")


def xlsx_bytes(columns: tuple[str, ...], rows: list[list], sheet_name: str) -> bytes:
    from openpyxl import Workbook

    workbook = Workbook(write_only=True)
    sheet = workbook.create_sheet(sheet_name)
    sheet.append(list(columns))
    for row in rows:
        sheet.append(row)
    buffer = io.BytesIO()
    workbook.save(buffer)
    return buffer.getvalue()


def export_csv(
    session_factory: sessionmaker[Session], principal: Principal, filters: AuditFilters
) -> tuple[bytes, int]:
    rows = _export_rows(session_factory, principal, filters)
    return csv_bytes(EXPORT_COLUMNS, rows), len(rows)


def export_xlsx(
    session_factory: sessionmaker[Session], principal: Principal, filters: AuditFilters
) -> tuple[bytes, int]:
    rows = _export_rows(session_factory, principal, filters)
    return xlsx_bytes(EXPORT_COLUMNS, rows, "results"), len(rows)


def log_access(
    session_factory: sessionmaker[Session],
    principal: Principal,
    action: str,
    object_kind: str,
    object_id: str | None = None,
    detail: dict | None = None,
) -> None:
    with session_factory.begin() as session:
        session.add(
            AccessLogEntry(
                key_id=principal.key_id,
                organisation_id=principal.organisation_id or "service",
                role=principal.role,
                action=action,
                object_kind=object_kind,
                object_id=object_id,
                detail=detail or {},
            )
        )


def access_log_page(session_factory: sessionmaker[Session], limit: int, offset: int) -> dict:
    with session_factory() as session:
        total = session.scalar(select(func.count()).select_from(AccessLogEntry))
        rows = session.execute(
            select(AccessLogEntry, Organisation.name)
            .outerjoin(Organisation, Organisation.id == AccessLogEntry.organisation_id)
            .order_by(AccessLogEntry.at.desc(), AccessLogEntry.id)
            .limit(min(limit, MAX_PAGE))
            .offset(offset)
        ).all()
    return {
        "total": total,
        "limit": limit,
        "offset": offset,
        "items": [
            {
                "at": entry.at.isoformat(),
                "key_id": entry.key_id,
                "organisation": name,
                "role": entry.role,
                "action": entry.action,
                "object_kind": entry.object_kind,
                "object_id": entry.object_id,
                "detail": entry.detail,
            }
            for entry, name in rows
        ],
    }
