"""Organisations and API keys (what ``co2ta orgs``/``co2ta keys`` and the admin routes call), and who owns
a new submission. The rules themselves are described in ``app.security``."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import bindparam, select
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import ApiKey, ManufacturerWmi, Organisation, Oversight, utc_now
from app.security import (
    AUTHORITY,
    MANUFACTURER,
    ORGANISATION_KINDS,
    ROLES_BY_KIND,
    Forbidden,
    Principal,
    key_sha256,
    new_api_key,
)

WMI_LENGTH = 3
MAX_VALID_DAYS = 3650  # keys without an end are --no-expiry, not a huge number


class AccessError(ValueError):
    """A request about organisations or keys that breaks a rule; names the field, value and rule."""

    def __init__(self, field: str, value: object, rule: str, message: str):
        self.field, self.value, self.rule = field, value, rule
        super().__init__(message)

    def as_dict(self) -> dict:
        return {"loc": self.field, "value": self.value, "rule": self.rule, "message": str(self)}


@dataclass(frozen=True)
class CreatedKey:
    """A new key. ``key`` is shown to its owner once and is nowhere stored."""

    key_id: str
    key: str
    organisation: str
    role: str
    expires_at: datetime | None


def _organisation_named(session: Session, name: str, field: str = "organisation") -> Organisation:
    organisation = session.scalars(select(Organisation).where(Organisation.name == name)).first()
    if organisation is None:
        raise AccessError(field, name, "exists", f"no organisation named {name!r}")
    return organisation


def create_organisation(
    session_factory: sessionmaker[Session],
    name: str,
    kind: str,
    wmis: tuple[str, ...] = (),
    overseen_by: tuple[str, ...] = (),
) -> dict:
    """A new organisation; a manufacturer with its WMIs and the authorities that oversee it."""
    name = name.strip()
    wmis = tuple(sorted({wmi.strip().upper() for wmi in wmis}))
    overseen_by = tuple(sorted(set(overseen_by)))
    if not name:
        raise AccessError("name", name, "required", "an organisation needs a name")
    if kind not in ORGANISATION_KINDS:
        raise AccessError("kind", kind, "one_of", f"kind must be one of {', '.join(ORGANISATION_KINDS)}")
    if kind != "manufacturer" and (wmis or overseen_by):
        raise AccessError("kind", kind, "manufacturer_only", "only manufacturers have WMIs and overseeing authorities")
    with session_factory.begin() as session:
        if session.scalars(select(Organisation.id).where(Organisation.name == name)).first():
            raise AccessError("name", name, "unique", f"an organisation named {name!r} exists already")
        organisation = Organisation(name=name, kind=kind)
        session.add(organisation)
        session.flush()
        for wmi in wmis:
            if len(wmi) != WMI_LENGTH or not wmi.isalnum():
                raise AccessError("wmi", wmi, "format", f"a WMI is {WMI_LENGTH} letters or digits, got {wmi!r}")
            owner = session.get(ManufacturerWmi, wmi)
            if owner is not None:
                raise AccessError("wmi", wmi, "unique", f"WMI {wmi} belongs to another manufacturer already")
            session.add(ManufacturerWmi(wmi=wmi, organisation_id=organisation.id))
        for authority_name in overseen_by:
            authority = _organisation_named(session, authority_name, "overseen_by")
            if authority.kind != "authority":
                raise AccessError("overseen_by", authority_name, "authority", f"{authority_name!r} is not an authority")
            session.add(Oversight(authority_id=authority.id, manufacturer_id=organisation.id))
        return {
            "id": organisation.id,
            "name": organisation.name,
            "kind": kind,
            "wmis": list(wmis),
            "overseen_by": list(overseen_by),
        }


def list_organisations(session_factory: sessionmaker[Session]) -> list[dict]:
    with session_factory() as session:
        organisations = session.scalars(select(Organisation).order_by(Organisation.name)).all()
        wmis = session.execute(select(ManufacturerWmi.organisation_id, ManufacturerWmi.wmi)).all()
        oversight = session.execute(
            select(Oversight.manufacturer_id, Organisation.name).join(
                Organisation, Organisation.id == Oversight.authority_id
            )
        ).all()
    return [
        {
            "id": organisation.id,
            "name": organisation.name,
            "kind": organisation.kind,
            "wmis": sorted(wmi for owner, wmi in wmis if owner == organisation.id),
            "overseen_by": sorted(name for owned, name in oversight if owned == organisation.id),
        }
        for organisation in organisations
    ]


def create_key(
    session_factory: sessionmaker[Session],
    organisation: str,
    role: str,
    valid_days: float | None = 365,
    label: str | None = None,
) -> CreatedKey:
    """A new API key of ``role`` for the organisation named ``organisation``; the role must suit its kind."""
    with session_factory.begin() as session:
        owner = _organisation_named(session, organisation)
        if role not in ROLES_BY_KIND[owner.kind]:
            raise AccessError(
                "role", role, "role_for_kind",
                f"a {owner.kind} organisation holds keys of role {', '.join(ROLES_BY_KIND[owner.kind])}",
            )  # fmt: skip
        if valid_days is not None and not 0 < valid_days <= MAX_VALID_DAYS:
            raise AccessError(
                "valid_days", valid_days, "range", f"a key is valid for more than 0 and at most {MAX_VALID_DAYS} days"
            )
        key_id, key = new_api_key()
        expires_at = utc_now() + timedelta(days=valid_days) if valid_days is not None else None
        session.add(
            ApiKey(
                key_id=key_id,
                key_sha256=key_sha256(key),
                organisation_id=owner.id,
                role=role,
                label=label,
                expires_at=expires_at,
            )
        )
    return CreatedKey(key_id, key, owner.name, role, expires_at)


def revoke_key(session_factory: sessionmaker[Session], key_id: str) -> datetime:
    """Revokes the key with public id ``key_id`` (idempotent: returns when it was revoked)."""
    with session_factory.begin() as session:
        row = session.get(ApiKey, key_id)
        if row is None:
            raise AccessError("key_id", key_id[:40], "exists", f"no API key with id {key_id[:40]!r}")
        if row.revoked_at is None:
            row.revoked_at = utc_now()
        return row.revoked_at


def list_keys(session_factory: sessionmaker[Session]) -> list[dict]:
    with session_factory() as session:
        rows = session.execute(
            select(ApiKey, Organisation.name)
            .join(Organisation, Organisation.id == ApiKey.organisation_id)
            .order_by(ApiKey.created_at)
        ).all()
    return [
        {
            "key_id": key.key_id,
            "organisation": name,
            "role": key.role,
            "label": key.label,
            "created_at": key.created_at.isoformat(),
            "expires_at": key.expires_at.isoformat() if key.expires_at else None,
            "revoked_at": key.revoked_at.isoformat() if key.revoked_at else None,
        }
        for key, name in rows
    ]


_WMI_OWNER = select(ManufacturerWmi.organisation_id).where(ManufacturerWmi.wmi == bindparam("wmi"))


def submission_owner(session: Session, principal: Principal, wmi: str | None) -> str | None:
    """The manufacturer organisation a new input of ``principal`` belongs to, or ``Forbidden``.

    The owner of the WMI; a manufacturer may submit only its own WMIs (or inputs without a family id),
    an authority only WMIs of manufacturers it oversees."""
    owner = session.scalar(_WMI_OWNER, {"wmi": wmi}) if wmi else None
    if principal.is_service:
        return owner
    if principal.role == MANUFACTURER:
        if wmi is not None and owner != principal.organisation_id:
            raise Forbidden(
                f"the input's family id names manufacturer {wmi!r} (WMI), which is not registered to "
                f"{principal.organisation_name}; a manufacturer submits only for its own WMIs"
            )
        return principal.organisation_id
    if principal.role == AUTHORITY:
        if wmi is None:
            raise Forbidden("an authority's input needs a vehicle family id naming the manufacturer (WMI)")
        overseen = owner is not None and session.get(Oversight, (principal.organisation_id, owner)) is not None
        if not overseen:
            raise Forbidden(
                f"the input's family id names manufacturer {wmi!r} (WMI), which {principal.organisation_name} "
                "does not oversee"
            )
        return owner
    raise Forbidden(f"a key with role {principal.role!r} may not submit")
