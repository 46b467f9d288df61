"""``co2ta orgs``, ``co2ta keys`` and ``co2ta audit``: organisations, API keys and the ledger, run against
the configured database (``CO2TA_DATABASE_URL``) by whoever operates the service."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import click

EXIT_LEDGER_MISMATCH = 1


@contextmanager
def _database():
    """The settings and a session factory on the configured, migrated database."""
    from app.config import settings_from_environment
    from app.db.session import DatabaseNotMigrated, ensure_migrated, make_engine, make_session_factory

    settings = settings_from_environment()
    engine = make_engine(settings.resolved_database_url)
    try:
        ensure_migrated(engine)
    except DatabaseNotMigrated as error:
        raise click.ClickException(str(error)) from error
    try:
        yield settings, make_session_factory(engine)
    finally:
        engine.dispose()


def _refuse(error) -> click.ClickException:
    return click.ClickException(f"{error.field} {error.value!r}: {error} (rule {error.rule})")


@click.group()
def orgs() -> None:
    """Organisations: manufacturers (with their WMIs), authorities, the Commission."""


@orgs.command("create")
@click.argument("name")
@click.option("--kind", type=click.Choice(["manufacturer", "authority", "commission"]), required=True)
@click.option("--wmi", "wmis", multiple=True, help="a manufacturer's World Manufacturer Identifier (repeatable)")
@click.option("--overseen-by", "overseen_by", multiple=True, help="an authority overseeing it (repeatable)")
def create_organisation(name: str, kind: str, wmis: tuple[str, ...], overseen_by: tuple[str, ...]) -> None:
    """Create the organisation NAME."""
    from app.services.access import AccessError, create_organisation

    try:
        with _database() as (_, session_factory):
            created = create_organisation(session_factory, name, kind, wmis, overseen_by)
    except AccessError as error:
        raise _refuse(error) from error
    click.echo(
        f"organisation {created['name']} ({created['kind']}) id {created['id']}"
        + (f", WMIs {', '.join(created['wmis'])}" if created["wmis"] else "")
        + (f", overseen by {', '.join(created['overseen_by'])}" if created["overseen_by"] else "")
    )


@orgs.command("list")
def list_organisations() -> None:
    """List the organisations."""
    from app.services.access import list_organisations

    with _database() as (_, session_factory):
        organisations = list_organisations(session_factory)
    for organisation in organisations:
        click.echo(
            f"{organisation['name']}\t{organisation['kind']}\t{','.join(organisation['wmis']) or '-'}\t"
            f"{','.join(organisation['overseen_by']) or '-'}"
        )


@click.group()
def keys() -> None:
    """API keys: created for an organisation and role, shown once, stored as a hash, revocable."""


@keys.command("create")
@click.option("--org", "organisation", required=True, help="organisation name")
@click.option("--role", type=click.Choice(["manufacturer", "authority", "auditor", "admin"]), required=True)
@click.option("--valid-days", type=float, default=365.0, show_default=True, help="days until the key expires")
@click.option("--no-expiry", is_flag=True, help="the key never expires")
@click.option("--label", help="a note for whom the key is")
def create_key(organisation: str, role: str, valid_days: float, no_expiry: bool, label: str | None) -> None:
    """Create a key. The key alone is printed on stdout, once; it cannot be shown again."""
    from app.services.access import AccessError, create_key

    try:
        with _database() as (_, session_factory):
            created = create_key(session_factory, organisation, role, None if no_expiry else valid_days, label)
    except AccessError as error:
        raise _refuse(error) from error
    expiry = created.expires_at.isoformat() if created.expires_at else "never"
    click.echo(
        f"API key {created.key_id} for {created.organisation} (role {created.role}), expires {expiry}; "
        "store it now: it is shown only this once",
        err=True,
    )
    click.echo(created.key)


@keys.command("revoke")
@click.argument("key_id")
def revoke_key(key_id: str) -> None:
    """Revoke the key with public id KEY_ID (the part after ``co2ta_``)."""
    from app.services.access import AccessError, revoke_key

    try:
        with _database() as (_, session_factory):
            revoked_at = revoke_key(session_factory, key_id)
    except AccessError as error:
        raise _refuse(error) from error
    click.echo(f"API key {key_id} revoked at {revoked_at.isoformat()}")


@keys.command("list")
def list_keys() -> None:
    """List the keys (ids, organisations, roles, expiry, revocation; never the keys)."""
    from app.services.access import list_keys

    with _database() as (_, session_factory):
        rows = list_keys(session_factory)
    for key in rows:
        click.echo(
            f"{key['key_id']}\t{key['organisation']}\t{key['role']}\texpires {key['expires_at'] or 'never'}\t"
            + (f"revoked {key['revoked_at']}" if key["revoked_at"] else "active")
        )


@click.group()
def audit() -> None:
    """The tamper-evident ledger of results, draws and EC records."""


def _public_key(settings, public_key: Path | None):
    from app.ta.signing import load_or_create_key, load_public_key, public_key_id

    if public_key is None:
        key = load_or_create_key(settings.resolved_signing_key_path)
        return key.public_key, key.key_id
    loaded = load_public_key(public_key.read_text(encoding="ascii"))
    return loaded, public_key_id(loaded)


@audit.command("verify")
@click.option(
    "--public-key", type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="the service's public key (PEM or base64) [the local signing key]",
)  # fmt: skip
def verify_ledger(public_key: Path | None) -> None:
    """Recompute the chain, its signatures and every stored object; exit 1 naming the first mismatch."""
    from app.ta.ledger import verify

    with _database() as (settings, session_factory), session_factory() as session:
        key, key_id = _public_key(settings, public_key)
        outcome = verify(session, key, key_id)
    if outcome.first is None:
        click.echo(f"ledger verified: {outcome.entries} entries, chain, signatures (key {key_id}) and objects match")
        return
    click.echo(f"LEDGER MISMATCH at {outcome.first}", err=True)
    for problem in outcome.problems[1:]:
        click.echo(f"  also: {problem}", err=True)
    click.echo(f"{len(outcome.problems)} problem(s) in {outcome.entries} entries", err=True)
    raise SystemExit(EXIT_LEDGER_MISMATCH)


@audit.command("correct")
@click.argument("kind", type=click.Choice(["result", "draw", "record"]))
@click.argument("object_id")
@click.option("--reason", required=True, help="why the stored object was corrected")
def correct(kind: str, object_id: str, reason: str) -> None:
    """Record a deliberate correction of a stored object as a new, signed ledger entry."""
    from app.ta.ledger import NotInLedger, append_correction
    from app.ta.signing import load_or_create_key

    try:
        with _database() as (settings, session_factory), session_factory.begin() as session:
            key = load_or_create_key(settings.resolved_signing_key_path)
            entry = append_correction(session, key, kind, object_id, reason)
    except (NotInLedger, ValueError) as error:
        raise click.ClickException(str(error)) from error
    click.echo(f"correction entry {entry.id} (sequence {entry.sequence}) corrects entry {entry.corrects_entry_id}")


@audit.command("deviation-factors")
@click.option("--manufacturer", help="one manufacturer organisation [all]")
@click.option("--format", "file_format", type=click.Choice(["csv", "xlsx"]), default="csv", show_default=True)
@click.option("--output", type=click.Path(dir_okay=False, path_type=Path), help="write here [standard output, csv only]")
def deviation_factors(manufacturer: str | None, file_format: str, output: Path | None) -> None:
    """Export the sampled families with their De and verification factor (as GET /api/v1/audit/deviation-factors)."""
    from app.security import SERVICE
    from app.services.audit import csv_bytes, xlsx_bytes
    from app.services.cases import DEVIATION_COLUMNS, deviation_factor_rows
    from app.services.cases import deviation_factors as sampled_families

    if file_format == "xlsx" and output is None:
        raise click.UsageError("--format xlsx needs --output FILE")
    with _database() as (settings, session_factory):
        view = sampled_families(session_factory, settings, SERVICE, manufacturer)
    rows = deviation_factor_rows(view)
    data = csv_bytes(DEVIATION_COLUMNS, rows) if file_format == "csv" else xlsx_bytes(DEVIATION_COLUMNS, rows, "deviation factors")
    if output is None:
        click.echo(data.decode("utf-8"), nl=False)
    else:
        output.write_bytes(data)
    for summary in view["manufacturers"]:
        click.echo(
            f"{summary['manufacturer']}: {summary['sampled_families']} sampled, {summary['tested']} tested, "
            f"{summary['verification_factor_1']} with verification factor 1, fleet correction factor "
            f"{summary['fleet_correction_factor']} (provisional)",
            err=True,
        )
