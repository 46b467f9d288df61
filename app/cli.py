"""The ``co2ta`` command line: one group, one thin command per job.

Each command translates its options into a call of a service function and prints the answer;
the work itself lives in the modules the commands import (lazily, so that ``co2ta --help`` is fast).
"""

from __future__ import annotations

from pathlib import Path

import click


@click.group()
@click.version_option(package_name="co2ta")
def main() -> None:
    """co2ta: WLTP to NEDC CO2 correlation for type approval."""


def _service_logging() -> None:
    import logging

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")


@main.command()
def migrate() -> None:
    """Create or upgrade the service database (CO2TA_DATABASE_URL, default SQLite in CO2TA_DATA_DIR)."""
    from app.config import Settings
    from app.db.session import upgrade

    settings = Settings()
    revision = upgrade(settings.resolved_database_url)
    click.echo(f"database at migration {revision}")


@main.command()
@click.option("--host", default="127.0.0.1", show_default=True)
@click.option("--port", default=8000, show_default=True, type=int)
@click.option("--concurrency", type=click.IntRange(min=0), help="embedded worker processes [one per core]; 0: none")
def serve(host: str, port: int, concurrency: int | None) -> None:
    """Run the API with an embedded pool of worker processes."""
    import uvicorn

    from app.config import Settings
    from app.db.session import DatabaseNotMigrated
    from app.jobs.worker import WorkerPool
    from app.main import create_app

    _service_logging()
    settings = Settings()
    try:
        app = create_app(settings)
    except DatabaseNotMigrated as error:
        raise click.ClickException(str(error)) from error
    pool = WorkerPool(settings, concurrency) if concurrency != 0 else None
    if pool:
        pool.start()
    try:
        uvicorn.run(app, host=host, port=port)
    finally:
        if pool:
            pool.stop()


@main.command()
@click.option("--concurrency", type=click.IntRange(min=1), help="worker processes [CO2TA_WORKER_CONCURRENCY]")
def worker(concurrency: int | None) -> None:
    """Run worker processes against the configured (shared) database until SIGTERM or Ctrl-C."""
    import signal
    import threading

    from app.config import Settings
    from app.db.session import DatabaseNotMigrated, ensure_migrated, make_engine
    from app.jobs.worker import WorkerPool

    _service_logging()
    settings = Settings()
    engine = make_engine(settings.resolved_database_url)
    try:
        ensure_migrated(engine)
    except DatabaseNotMigrated as error:
        raise click.ClickException(str(error)) from error
    finally:
        engine.dispose()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with WorkerPool(settings, concurrency):
        stop.wait()


@main.command()
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--url", required=True, help="base URL of the service, e.g. http://127.0.0.1:8000")
@click.option("--mode", type=click.Choice(["ta", "declaration", "engineering"]), default="ta", show_default=True)
@click.option("--timeout", default=600.0, show_default=True, help="seconds to wait for the result")
@click.option("--json", "as_json", is_flag=True, help="print the whole result JSON")
def submit(file: Path, url: str, mode: str, timeout: float, as_json: bool) -> None:
    """Submit FILE (CO2MPAS xlsx or JSON case), wait for its result and print it."""
    import json

    from app.services.waiting import JobDidNotSucceed, result_summary, submit_file_and_wait

    try:
        result = submit_file_and_wait(url, file, mode, timeout)
    except (JobDidNotSucceed, TimeoutError) as error:
        raise click.ClickException(str(error)) from error
    click.echo(json.dumps(result, indent=2) if as_json else result_summary(result))


@main.command()
@click.argument("record", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--url", help="fetch the public key from this service's /api/v1/keys")
@click.option("--public-key", type=click.Path(exists=True, dir_okay=False, path_type=Path), help="PEM or base64")
def verify(record: Path, url: str | None, public_key: Path | None) -> None:
    """Check an EC record's signature and recompute its draw (key: --url, --public-key or the local key)."""
    import json

    from app.config import Settings
    from app.services.verification import published_key, verify_document
    from app.ta.signing import load_or_create_key, load_public_key

    document = json.loads(record.read_text(encoding="utf-8"))
    if url:
        key = published_key(url, (document.get("record") or document).get("key_id"))
    elif public_key:
        key = load_public_key(public_key.read_text(encoding="ascii"))
    else:
        key = load_or_create_key(Settings().resolved_signing_key_path).public_key
    problems, checked = verify_document(document, key)
    if problems:
        raise click.ClickException(f"{checked}: " + "; ".join(problems))
    click.echo(f"valid: {checked}; signature verified and draw recomputed")


@main.command()
@click.option("--timeout", default=600.0, show_default=True, help="seconds to wait for the result")
def demo(timeout: float) -> None:
    """Migrate the local database, start a worker and correlate the shipped CO2MPAS demo input (TA mode)."""
    from importlib.resources import files

    from app.config import Settings
    from app.db.session import make_engine, make_session_factory, upgrade
    from app.jobs.worker import WorkerPool
    from app.services.results import result_view
    from app.services.submissions import submit as submit_input
    from app.services.waiting import XLSX_MEDIA_TYPE, result_summary, wait_for_job

    settings = Settings()
    upgrade(settings.resolved_database_url)
    demo_input = "co2mpas_conventional_ta.xlsx"
    data = files("app.data").joinpath(demo_input).read_bytes()
    session_factory = make_session_factory(make_engine(settings.resolved_database_url))
    accepted = submit_input(
        session_factory, settings, data, mode="ta", filename=demo_input, content_type=XLSX_MEDIA_TYPE
    )
    click.echo(f"submitted {demo_input} (family {accepted.family_id}) as job {accepted.job_id}; correlating…")
    with WorkerPool(settings, concurrency=1):
        job = wait_for_job(session_factory, accepted.job_id, timeout)
    if job["status"] != "succeeded":
        raise click.ClickException(f"job {job['job_id']} failed: {job['error']}")
    click.echo(result_summary(result_view(session_factory, accepted.job_id)))
    click.echo(f"database: {settings.resolved_database_url}")


if __name__ == "__main__":
    main()
