"""Family cases after the verdict: the time line, the steps of the life cycle and the physical tests.

A case is a TA family: its EC records (written by the workers) and the records of its life-cycle steps
(``app.ta.lifecycle``), in time order. Its state, the official NEDC values, De and the verification
factor are derived from those rows each time (``CaseState``), never stored apart from the records that
carry them. Each step runs in one transaction under the lock that serialises the EC record chain
(``app.services.results``): it re-reads the case, checks the step, writes its record (and test) and
their ledger entries, so that of two authorities recording the same vehicle at once one wins and the
other gets a ``Conflict`` (409) with nothing written; the unique (family, vehicle, revision) and
previous-record indexes refuse any write that slipped past.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from datetime import date

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db.models import (
    CaseRecord,
    FamilyDraw,
    NotificationRecord,
    Organisation,
    PhysicalTest,
    Result,
    Submission,
    new_id,
    utc_now,
)
from app.db.session import insert_row
from app.inputs.errors import InputError, InputErrors
from app.security import Principal, scope
from app.services.lookup import NotFound
from app.services.results import lock_record_chain
from app.ta import lifecycle, policy
from app.ta.ledger import append_entries
from app.ta.records import RECORD_SCHEMA, build_step_record, chain_problems, record_sha256
from app.ta.signing import ServiceKey

REPORT_MEDIA_TYPES = {
    b"%PDF-": "application/pdf",
    b"PK\x03\x04": "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet",
}


class Conflict(Exception):
    """The step clashes with the case as it is now (HTTP 409); nothing was written."""


@dataclass(frozen=True)
class MeasuredTest:
    """A physical NEDC test as the authority enters it."""

    vehicle: str
    co2_g_km: float
    udc_g_km: float
    eudc_g_km: float
    laboratory: str
    test_reference: str
    test_date: date
    report: bytes
    report_filename: str
    far_from_prediction_confirmed: bool = False
    correction: bool = False
    reason: str | None = None


@dataclass
class CaseState:
    """A case as its rows give it: the correlation it follows, its state and what the last step chose."""

    family_id: str
    manufacturer_org_id: str | None
    result: Result
    draw: FamilyDraw
    state: str
    correlation_accepted: bool
    records: list[dict] = field(default_factory=list)  # the time line, oldest first
    tests: list[PhysicalTest] = field(default_factory=list)  # of the followed correlation, every revision

    @property
    def vehicles(self) -> list[str]:
        return [
            vehicle
            for vehicle in policy.VEHICLES
            if self.result.verdict["cycles"].get(policy.vehicle_cycle(vehicle))
        ]

    @property
    def confirmed(self) -> list[str]:
        return policy.confirmed_vehicles(self.result.verdict)

    def tested_vehicle(self, life_cycle_policy) -> str | None:
        if not self.draw.sampled:
            return None
        rate = self.draw.record["sampling_rate_pct"]
        return policy.tested_vehicle(self.draw.draw, rate, self.vehicles, life_cycle_policy)

    def required_tests(self, life_cycle_policy) -> list[str]:
        """The vehicles the case tests: the one its draw names when sampled, else those not confirmed."""
        if self.draw.sampled:
            return [self.tested_vehicle(life_cycle_policy)]
        return [vehicle for vehicle in self.vehicles if vehicle not in self.confirmed]

    def latest_test(self, vehicle: str) -> PhysicalTest | None:
        revisions = [test for test in self.tests if test.vehicle == vehicle]
        return max(revisions, key=lambda test: test.revision) if revisions else None

    def vehicle_values(self, life_cycle_policy) -> dict[str, dict | None]:
        """Per H / L: declared, predicted, the official value and its source once known, the latest test
        and, for the randomly tested vehicle, De and the verification factor."""
        tested = self.tested_vehicle(life_cycle_policy)
        values: dict[str, dict | None] = {}
        for vehicle in policy.VEHICLES:
            cycle = self.result.verdict["cycles"].get(policy.vehicle_cycle(vehicle))
            if not cycle:
                values[vehicle] = None
                continue
            test = self.latest_test(vehicle)
            measured = test.co2_g_km if test else None
            confirmed = vehicle in self.confirmed
            official, source = policy.official_value(
                cycle,
                confirmed=confirmed,
                measured_g_km=measured,
                correlation_accepted=self.correlation_accepted or (tested is not None and vehicle != tested),
            )
            random_test = test is not None and vehicle == tested
            declared = cycle["declared_g_km"]
            values[vehicle] = {
                "declared_g_km": declared,
                "predicted_g_km": cycle["predicted_g_km"],
                "confirmed": confirmed,
                "official_g_km": official,
                "official_source": source,
                "randomly_selected": vehicle == tested,
                "physical_test": None if test is None else test_summary(test),
                "deviation_factor": policy.deviation_factor(measured, declared, life_cycle_policy)
                if random_test
                else None,
                "verification_factor": policy.verification_factor(measured, declared, life_cycle_policy)
                if random_test
                else None,
            }
        return values


def test_summary(test: PhysicalTest) -> dict:
    return {
        "test_id": test.id,
        "vehicle": test.vehicle,
        "revision": test.revision,
        "corrects_test_id": test.corrects_test_id,
        "reason": test.reason,
        "co2_g_km": test.co2_g_km,
        "udc_g_km": test.udc_g_km,
        "eudc_g_km": test.eudc_g_km,
        "laboratory": test.laboratory,
        "test_reference": test.test_reference,
        "test_date": test.test_date,
        "far_from_prediction_confirmed": test.far_from_prediction_confirmed,
        "report_filename": test.report_filename,
        "report_media_type": test.report_media_type,
        "report_sha256": test.report_sha256,
        "recorded_at": test.created_at.isoformat(),
    }


def load_case(session: Session, family_id: str, principal: Principal) -> CaseState:
    """The case of ``family_id`` as ``principal`` may see it (``NotFound`` otherwise, also for a family
    without an EC record)."""
    visible = session.execute(
        select(Submission.id)
        .where(Submission.family_id == family_id, Submission.mode == "ta", scope(principal))
        .limit(1)
    ).first()
    draw = session.scalars(select(FamilyDraw).where(FamilyDraw.family_id == family_id)).first()
    if visible is None or draw is None:
        raise NotFound("case", family_id[:200])
    correlations = session.execute(
        select(NotificationRecord.record, NotificationRecord.created_at, NotificationRecord.result_id)
        .join(Result, Result.id == NotificationRecord.result_id)
        .where(Result.family_id == family_id)
    ).all()
    steps = session.execute(
        select(CaseRecord.record, CaseRecord.created_at, CaseRecord.result_id)
        .where(CaseRecord.family_id == family_id)
        .order_by(CaseRecord.sequence)
    ).all()
    time_line = sorted([*correlations, *steps], key=lambda row: row.created_at)
    state, correlation_accepted, followed = None, False, None
    for row in time_line:
        if row.record["schema"] == RECORD_SCHEMA:
            followed = row.result_id
            state = lifecycle.state_after_correlation(
                row.record["verdict"]["overall"], row.record["draw"]["sampled"]
            )
            correlation_accepted = False
        else:
            state = row.record["state"]
            correlation_accepted = correlation_accepted or row.record["step"] == "accept_correlation"
    result = session.get(Result, followed)
    manufacturer = session.scalar(
        select(Submission.manufacturer_org_id).where(Submission.id == result.submission_id)
    )
    tests = session.scalars(select(PhysicalTest).where(PhysicalTest.result_id == followed)).all()
    return CaseState(
        family_id,
        manufacturer,
        result,
        draw,
        state,
        correlation_accepted,
        [row.record for row in time_line],
        list(tests),
    )


def case_view(
    session_factory: sessionmaker[Session],
    settings: Settings,
    key: ServiceKey,
    family_id: str,
    principal: Principal,
) -> dict:
    with session_factory() as session:
        return case_view_in(session, settings, key, family_id, principal)


def case_view_in(
    session: Session, settings: Settings, key: ServiceKey, family_id: str, principal: Principal
) -> dict:
    return _view(load_case(session, family_id, principal), settings, key)


def _view(case: CaseState, settings: Settings, key: ServiceKey) -> dict:
    life_cycle_policy = settings.life_cycle_policy
    problems = chain_problems(case.records, key.public_key)
    return {
        "family_id": case.family_id,
        "state": case.state,
        "result_id": case.result.id,
        "draw": {
            "draw": case.draw.draw,
            "sampled": case.draw.sampled,
            "tested_vehicle": case.tested_vehicle(life_cycle_policy),
        },
        "verdict": case.result.verdict["overall"],
        "vehicles": case.vehicle_values(life_cycle_policy),
        "deviation_rule": policy.DEVIATION_RULE,
        "next_steps": lifecycle.next_steps(case.state),
        "records": [
            {
                "sequence": position,
                "record_id": record["record_id"],
                "step": record.get("step", lifecycle.CORRELATED),
                "state": record.get("state")
                or lifecycle.state_after_correlation(record["verdict"]["overall"], record["draw"]["sampled"]),
                "issued_at": record["issued_at"],
                "record_sha256": record_sha256(record),
                "verified": not found,
                "record": record,
            }
            for position, (record, found) in enumerate(zip(case.records, problems, strict=True), start=1)
        ],
        "chain": {
            "verified": not any(problems),
            "problems": [
                f"record {position}: {problem}"
                for position, found in enumerate(problems, start=1)
                for problem in found
            ],
            "key_id": key.key_id,
        },
        "tests": [
            test_summary(test) for test in sorted(case.tests, key=lambda test: (test.vehicle, test.revision))
        ],
        "policy": life_cycle_policy.model_dump(),
    }


def take_step(
    session_factory: sessionmaker[Session],
    settings: Settings,
    key: ServiceKey,
    family_id: str,
    step: str,
    principal: Principal,
    reason: str | None = None,
) -> dict:
    """One decision of the life cycle (``lifecycle.DECISIONS``) by ``principal``; the case's new view."""
    if step not in lifecycle.DECISIONS:
        raise InputErrors(
            [
                InputError(
                    "step", step[:100], "one_of", f"step must be one of {', '.join(lifecycle.DECISIONS)}"
                )
            ]
        )
    return _in_step(session_factory, settings, key, family_id, principal, step, None, reason)


def record_test(
    session_factory: sessionmaker[Session],
    settings: Settings,
    key: ServiceKey,
    family_id: str,
    measured: MeasuredTest,
    principal: Principal,
) -> dict:
    """Records a physical NEDC test (or, with ``measured.correction``, corrects one) for ``principal``,
    an authority overseeing the family's manufacturer; the case's new view."""
    media_type = _report_media_type(measured)
    step = "correct_test" if measured.correction else "record_test"
    return _in_step(
        session_factory, settings, key, family_id, principal, step, (measured, media_type), measured.reason
    )


def _report_media_type(measured: MeasuredTest) -> str:
    errors = []
    media_type = next(
        (kind for magic, kind in REPORT_MEDIA_TYPES.items() if measured.report.startswith(magic)), None
    )
    if media_type is None:
        errors.append(
            InputError(
                "report",
                measured.report_filename,
                "report_format",
                "the test report must be a PDF or an xlsx file",
            )
        )
    for name in ("co2_g_km", "udc_g_km", "eudc_g_km"):
        value = getattr(measured, name)
        if not math.isfinite(value) or value <= 0:
            errors.append(InputError(name, value, "positive", f"{name} must be a positive number of g/km"))
    if measured.test_date > date.today():
        errors.append(
            InputError(
                "test_date", measured.test_date.isoformat(), "not_in_future", "the test date is in the future"
            )
        )
    for name in ("laboratory", "test_reference"):
        if not getattr(measured, name).strip():
            errors.append(InputError(name, getattr(measured, name), "required", f"{name} must not be empty"))
    if measured.correction and not (measured.reason or "").strip():
        errors.append(InputError("reason", measured.reason, "required", "a correction needs a reason"))
    if errors:
        raise InputErrors(errors)
    return media_type


def _in_step(session_factory, settings, key, family_id, principal, step, test, reason) -> dict:
    life_cycle_policy = settings.life_cycle_policy
    try:
        with session_factory.begin() as session:
            lock_record_chain(session)
            case = load_case(session, family_id, principal)
            try:
                lifecycle.check_step(case.state, step, principal.role)
            except lifecycle.StepRefused as refused:
                raise Conflict(str(refused)) from None
            written: list[tuple[str, object]] = []
            if test is not None:
                written.append(
                    ("physical_test", _new_test(session, case, step, *test, principal, life_cycle_policy))
                )
            to_state = _state_after(case, step, life_cycle_policy)
            record = _step_record(session, key, settings, case, step, to_state, principal, reason)
            insert_row(session, record)
            written.append(("case_record", record))
            append_entries(session, key, written)
            return case_view_in(session, settings, key, family_id, principal)
    except IntegrityError:  # another step of this case committed first
        raise Conflict(
            f"the case of family {family_id} changed while this step was taken; nothing was written"
        ) from None


def _new_test(
    session, case: CaseState, step, measured: MeasuredTest, media_type, principal, life_cycle_policy
) -> PhysicalTest:
    vehicle = measured.vehicle
    if vehicle not in case.vehicles:
        raise InputErrors(
            [InputError("vehicle", vehicle, "in_family", f"family {case.family_id} has no vehicle {vehicle}")]
        )
    required = case.required_tests(life_cycle_policy)
    if vehicle not in required:
        why = (
            f"the draw {case.draw.draw} names vehicle {required[0]} (policy {life_cycle_policy.version}: the lower "
            f"half of the sampled draws tests vehicle {life_cycle_policy.lower_draws_test})"
            if case.draw.sampled
            else f"the declared value of vehicle {vehicle} was confirmed"
        )
        raise InputErrors(
            [InputError("vehicle", vehicle, "test_required", f"no test of vehicle {vehicle} is due: {why}")]
        )
    previous = case.latest_test(vehicle)
    if step == "record_test" and previous is not None:
        raise Conflict(
            f"vehicle {vehicle} of family {case.family_id} already has test {previous.id}; record a correction with a reason"
        )
    if step == "correct_test" and previous is None:
        raise Conflict(f"vehicle {vehicle} of family {case.family_id} has no test to correct")
    predicted = case.result.verdict["cycles"][policy.vehicle_cycle(vehicle)]["predicted_g_km"]
    if policy.far_from_prediction(measured.co2_g_km, predicted, life_cycle_policy):
        if not measured.far_from_prediction_confirmed or not (measured.reason or "").strip():
            raise InputErrors([InputError(
                "co2_g_km", measured.co2_g_km, "far_from_prediction",
                f"{measured.co2_g_km:g} g/km is {policy.deviation_pct(measured.co2_g_km, predicted):+.1f} % from the "
                f"prediction {predicted:.2f} g/km (more than {life_cycle_policy.far_from_prediction_pct:g} %): confirm "
                "the value and give a reason",
            )])  # fmt: skip
    revisions = session.scalars(
        select(PhysicalTest.revision).where(
            PhysicalTest.family_id == case.family_id, PhysicalTest.vehicle == vehicle
        )
    ).all()
    test = PhysicalTest(
        id=new_id(),
        family_id=case.family_id,
        vehicle=vehicle,
        revision=max(revisions, default=0) + 1,
        corrects_test_id=previous.id if step == "correct_test" else None,
        reason=(measured.reason or "").strip() or None,
        result_id=case.result.id,
        created_at=utc_now(),
        co2_g_km=measured.co2_g_km,
        udc_g_km=measured.udc_g_km,
        eudc_g_km=measured.eudc_g_km,
        laboratory=measured.laboratory.strip(),
        test_reference=measured.test_reference.strip(),
        test_date=measured.test_date.isoformat(),
        far_from_prediction_confirmed=measured.far_from_prediction_confirmed,
        recorded_by_org_id=principal.organisation_id,
        recorded_by_key_id=principal.key_id,
        report_filename=measured.report_filename[:255],
        report_media_type=media_type,
        report_sha256=hashlib.sha256(measured.report).hexdigest(),
        report=measured.report,
    )
    insert_row(session, test)
    case.tests.append(test)
    return test


def _state_after(case: CaseState, step: str, life_cycle_policy) -> str:
    rule = lifecycle.STEPS[step]
    if step == "record_test":
        done = {test.vehicle for test in case.tests}
        if not set(case.required_tests(life_cycle_policy)) <= done:
            return case.state  # a requested test of the other vehicle is still due
    return rule.to_state


def _step_record(session, key, settings, case: CaseState, step, to_state, principal, reason) -> CaseRecord:
    case.state, case.correlation_accepted = (
        to_state,
        case.correlation_accepted or step == "accept_correlation",
    )
    vehicles = case.vehicle_values(settings.life_cycle_policy)
    carries_de = any(values and values["deviation_factor"] is not None for values in vehicles.values())
    organisation = session.get(Organisation, principal.organisation_id)
    manufacturer = session.get(Organisation, case.manufacturer_org_id) if case.manufacturer_org_id else None
    first = case.records[0]
    record_id, issued_at = new_id(), utc_now()
    record = build_step_record(
        key=key,
        record_id=record_id,
        family_id=case.family_id,
        sequence=len(case.records) + 1,
        step=step,
        state=to_state,
        first_record_id=first["record_id"],
        first_record_sha256=record_sha256(first),
        previous_record_sha256=record_sha256(case.records[-1]),
        result_id=case.result.id,
        manufacturer=manufacturer.name if manufacturer else None,
        actor={
            "organisation": organisation.name if organisation else None,
            "role": principal.role,
            "key_id": principal.key_id,
        },
        vehicles=vehicles,
        deviation_rule=policy.DEVIATION_RULE if carries_de else None,
        reason=(reason or "").strip() or None,
        policy=settings.life_cycle_policy.model_dump(mode="json"),
        issued_at=issued_at.isoformat(),
    )
    return CaseRecord(
        id=record_id,
        family_id=case.family_id,
        sequence=record["sequence"],
        step=step,
        state=to_state,
        result_id=case.result.id,
        created_at=issued_at,
        actor_org_id=principal.organisation_id,
        actor_key_id=principal.key_id,
        record=record,
        record_sha256=record_sha256(record),
        previous_sha256=record["previous_record_sha256"],
    )


def test_report(
    session_factory: sessionmaker[Session], family_id: str, test_id: str, principal: Principal
) -> PhysicalTest:
    """A recorded test with its report file, for a caller who may see the family."""
    with session_factory() as session:
        load_case(session, family_id, principal)
        test = session.get(PhysicalTest, test_id)
        if test is None or test.family_id != family_id:
            raise NotFound("physical test", test_id[:100])
        test.report  # noqa: B018 - loaded (deferred) before the session closes
        return test


DEVIATION_COLUMNS = (
    "manufacturer", "family_id", "draw", "tested_vehicle", "state", "declared_g_km", "measured_g_km",
    "deviation_factor", "verification_factor", "official_g_km", "official_source", "test_id", "test_date",
    "rule_provisional",
)  # fmt: skip


def deviation_factors(
    session_factory: sessionmaker[Session],
    settings: Settings,
    principal: Principal,
    manufacturer: str | None = None,
) -> dict:
    """Per manufacturer (organisation name, or all): its sampled families, each with the randomly tested
    vehicle's De and verification factor once its test is recorded, the count of verification factor 1
    and the fleet correction it implies: the manufacturer's average NEDC CO2 multiplied by
    1 + the mean De of its randomly tested vehicles, when any has verification factor 1 (provisional,
    as ``policy.DEVIATION_RULE``)."""
    life_cycle_policy = settings.life_cycle_policy
    with session_factory() as session:
        query = (
            select(FamilyDraw.family_id, Organisation.name)
            .join(Submission, Submission.family_id == FamilyDraw.family_id)
            .outerjoin(Organisation, Organisation.id == Submission.manufacturer_org_id)
            .where(FamilyDraw.sampled, scope(principal))
            .distinct()
            .order_by(Organisation.name, FamilyDraw.family_id)
        )
        if manufacturer is not None:
            query = query.where(Organisation.name == manufacturer)
        families = session.execute(query).all()
        rows = []
        for family_id, name in families:
            case = load_case(session, family_id, principal)
            vehicle = case.tested_vehicle(life_cycle_policy)
            values = case.vehicle_values(life_cycle_policy)[vehicle]
            test = values["physical_test"]
            rows.append({
                "manufacturer": name, "family_id": family_id, "draw": case.draw.draw, "tested_vehicle": vehicle,
                "state": case.state, "declared_g_km": values["declared_g_km"],
                "measured_g_km": test["co2_g_km"] if test else None, "deviation_factor": values["deviation_factor"],
                "verification_factor": values["verification_factor"], "official_g_km": values["official_g_km"],
                "official_source": values["official_source"], "test_id": test["test_id"] if test else None,
                "test_date": test["test_date"] if test else None, "rule_provisional": policy.DEVIATION_RULE["provisional"],
            })  # fmt: skip
    summaries = []
    for name in dict.fromkeys(row["manufacturer"] for row in rows):
        own = [row for row in rows if row["manufacturer"] == name]
        factors = [row["deviation_factor"] for row in own if row["deviation_factor"] is not None]
        flagged = sum(row["verification_factor"] == 1 for row in own)
        mean = sum(factors) / len(factors) if factors else None
        summaries.append({
            "manufacturer": name, "sampled_families": len(own), "tested": len(factors),
            "mean_deviation_factor": None if mean is None else round(mean, life_cycle_policy.deviation_decimals),
            "verification_factor_1": flagged,
            "fleet_correction_factor": round(1 + mean, life_cycle_policy.deviation_decimals) if flagged else 1.0,
        })  # fmt: skip
    return {"deviation_rule": policy.DEVIATION_RULE, "manufacturers": summaries, "families": rows}


def deviation_factor_rows(view: dict) -> list[list]:
    return [[row[column] for column in DEVIATION_COLUMNS] for row in view["families"]]
