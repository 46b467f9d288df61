"""The ``co2ta`` command line: one group, one thin command per job.

Each command translates its options into a call of a service function and prints the answer;
the work itself lives in the modules the commands import (lazily, so that ``co2ta --help`` is fast).
"""

from __future__ import annotations

import sys
from pathlib import Path

import click


class _Commands(click.Group):
    """The ``co2ta`` group: a refused ``CO2TA_*`` setting is a usage error that names the variable, its
    value and the rule (exit status 1), not a traceback."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except ValueError as error:
            # Only a command that read the settings can have refused one: the others (run, check) do not
            # import app.config and its pydantic-settings (0.12 s).
            config = sys.modules.get("app.config")
            if config is not None and isinstance(error, config.InvalidSettings):
                raise click.ClickException(f"invalid setting {error}") from error
            raise


@click.group(cls=_Commands)
@click.version_option(package_name="co2ta")
def main() -> None:
    """co2ta: WLTP to NEDC CO2 correlation for type approval."""


def _service_logging(level: str) -> None:
    from app.observability import configure_logging

    configure_logging(level)


@main.command()
def migrate() -> None:
    """Create or upgrade the service database (CO2TA_DATABASE_URL, default SQLite in CO2TA_DATA_DIR)."""
    from app.config import settings_from_environment
    from app.db.session import upgrade

    settings = settings_from_environment()
    revision = upgrade(settings.resolved_database_url)
    click.echo(f"database at migration {revision}")


@main.command()
@click.option("--host", default="127.0.0.1", show_default=True)
@click.option("--port", default=8000, show_default=True, type=int)
@click.option("--concurrency", type=click.IntRange(min=0), help="embedded worker processes [one per core]; 0: none")
def serve(host: str, port: int, concurrency: int | None) -> None:
    """Run the API with an embedded pool of worker processes."""
    from app.config import settings_from_environment
    from app.process.forkserver import start_fork_server

    settings = settings_from_environment()
    if concurrency != 0 or settings.validation_processes:  # else no child process is ever forked
        start_fork_server()
    import uvicorn

    from app.db.session import DatabaseNotMigrated
    from app.jobs.worker import WorkerPool
    from app.main import create_app
    from app.process.memory import freeze_loaded_objects

    _service_logging(settings.log_level)
    try:
        app = create_app(settings)
    except DatabaseNotMigrated as error:
        raise click.ClickException(str(error)) from error
    pool = WorkerPool(settings, concurrency) if concurrency != 0 else None
    if pool:
        pool.start()
    freeze_loaded_objects()
    try:
        uvicorn.run(
            app,
            host=host,
            port=port,
            timeout_keep_alive=settings.keep_alive_seconds,
            http="httptools",
            loop="uvloop",
            log_config=None,  # logs go through _service_logging's handler
        )
    finally:
        if pool:
            pool.stop()


@main.command()
@click.option("--concurrency", type=click.IntRange(min=1), help="worker processes [CO2TA_WORKER_CONCURRENCY]")
def worker(concurrency: int | None) -> None:
    """Run worker processes against the configured (shared) database until SIGTERM or Ctrl-C."""
    from app.process.forkserver import start_fork_server

    start_fork_server()
    import signal
    import threading

    from app.config import settings_from_environment
    from app.db.session import DatabaseNotMigrated, ensure_migrated, make_engine
    from app.jobs.worker import WorkerPool

    settings = settings_from_environment()
    _service_logging(settings.log_level)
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
@click.option("--key", "api_key", envvar="CO2TA_API_KEY", required=True, help="API key [env CO2TA_API_KEY]")
def submit(file: Path, url: str, mode: str, timeout: float, as_json: bool, api_key: str) -> None:
    """Submit FILE (CO2MPAS xlsx or JSON case), wait for its result and print it."""
    import json

    from app.services.waiting import JobDidNotSucceed, result_summary, submit_file_and_wait

    try:
        result = submit_file_and_wait(url, file, mode, timeout, api_key)
    except (JobDidNotSucceed, TimeoutError) as error:
        raise click.ClickException(str(error)) from error
    click.echo(json.dumps(result, indent=2) if as_json else result_summary(result))


@main.command()
@click.argument("record", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--url", help="fetch the public key from this service's /api/v1/keys")
@click.option("--public-key", type=click.Path(exists=True, dir_okay=False, path_type=Path), help="PEM or base64")
def verify(record: Path, url: str | None, public_key: Path | None) -> None:
    """Check an EC record's signature and recompute its draw, or check a family's chain of records (a
    JSON list of them, or the /api/v1/cases/FAMILY answer) (key: --url, --public-key or the local key)."""
    import json

    from app.config import settings_from_environment
    from app.services.verification import chain_of, published_key, verify_document
    from app.ta.signing import load_or_create_key, load_public_key

    document = json.loads(record.read_text(encoding="utf-8"))
    if url:
        first = (chain_of(document) or [document])[0] if document else {}
        key = published_key(url, (first.get("record") or first).get("key_id"))
    elif public_key:
        key = load_public_key(public_key.read_text(encoding="ascii"))
    else:
        key = load_or_create_key(settings_from_environment().resolved_signing_key_path).public_key
    problems, checked = verify_document(document, key)
    if problems:
        raise click.ClickException(f"{checked}: " + "; ".join(problems))
    click.echo(f"valid: {checked}; signatures verified and draws recomputed")


@main.command()
@click.option("--timeout", default=600.0, show_default=True, help="seconds to wait for the result")
def demo(timeout: float) -> None:
    """Migrate the local database, start a worker and correlate the shipped CO2MPAS demo input (TA mode)."""
    from importlib.resources import files

    from app.config import settings_from_environment
    from app.db.session import make_engine, make_session_factory, upgrade
    from app.jobs.worker import WorkerPool
    from app.media import XLSX_MEDIA_TYPE
    from app.security import SERVICE
    from app.services.results import result_view
    from app.services.submissions import submit as submit_input
    from app.services.waiting import result_summary, wait_for_job

    settings = settings_from_environment()
    upgrade(settings.resolved_database_url)
    demo_input = "co2mpas_conventional_ta.xlsx"
    data = files("app.data").joinpath(demo_input).read_bytes()
    session_factory = make_session_factory(make_engine(settings.resolved_database_url))
    accepted = submit_input(
        session_factory, settings, data, mode="ta", principal=SERVICE, filename=demo_input,
        content_type=XLSX_MEDIA_TYPE,
    )
    click.echo(f"submitted {demo_input} (family {accepted.family_id}) as job {accepted.job_id}; correlating…")
    with WorkerPool(settings.model_copy(update={"log_level": "WARNING"}), concurrency=1):
        job = wait_for_job(session_factory, accepted.job_id, timeout, SERVICE)
    if job["status"] != "succeeded":
        raise click.ClickException(f"job {job['job_id']} failed: {job['error']}")
    click.echo(result_summary(result_view(session_factory, accepted.job_id, SERVICE)))
    click.echo(f"database: {settings.resolved_database_url}")


@main.command()
@click.argument("folder", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--workers", type=click.IntRange(min=1), help="worker processes [one per usable core]")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def validate(folder: Path, workers: int | None, as_json: bool) -> None:
    """Correlate every case folder under FOLDER and print the accuracy table against truth.json."""
    import json
    import time

    started = time.perf_counter()
    import app.process.one_blas_thread  # noqa: F401 - before numpy loads: the processes are the parallelism
    from app.process.cores import usable_cores
    from app.validation import (
        CYCLES,
        PHASES,
        case_folders,
        leave_one_set_out,
        phase_summary,
        self_check_structural_pct,
        shipped_coverage,
        structural_estimate,
        summary,
    )
    from app.validation import validate as validate_cases

    total = len(case_folders(folder))
    if total == 0:
        raise click.ClickException(f"no case folder (with a case.xlsx) under {folder}")
    workers = min(workers or usable_cores(), total)
    with click.progressbar(length=total, label="cases", file=click.get_text_stream("stderr")) as bar:
        outcomes = validate_cases(folder, workers, on_done=lambda _: bar.update(1))
    table, phase_table = summary(outcomes), phase_summary(outcomes)
    checks = [check for outcome in outcomes for check in outcome.intervals]
    shipped, estimate = shipped_coverage(outcomes), structural_estimate(checks)
    self_check_pct, left_out = self_check_structural_pct(checks), leave_one_set_out(outcomes)
    seconds = time.perf_counter() - started
    speed = {"cases": total, "workers": workers, "seconds": seconds, "cases_per_s": total / seconds}
    if as_json:
        cases = [
            {
                "case": o.case,
                "set": o.case_set,
                "predicted_g_km": o.predicted_g_km,
                "truth_g_km": o.truth_g_km,
                "error_pct": {c: o.error_pct(c) for c in CYCLES},
                "phase_error_pct": {c: {p: o.phase_error_pct(c, p) for p in PHASES} for c in CYCLES},
                "error": o.error,
            }
            for o in outcomes
        ]
        click.echo(json.dumps(
            {"summary": table, "phase_summary": phase_table, "shipped_interval_coverage": shipped,
             "structural_estimate": {"pct": estimate.pct, "counts": estimate.counts,
                                     "self_check_pct": self_check_pct},
             "leave_one_set_out": {case_set: {"structural_pct": item.fit.pct, "counts": item.fit.counts,
                                              "coverage": item.coverage, "meets_target": item.meets_target()}
                                   for case_set, item in left_out.items()},
             "cases": cases, "speed": speed}, indent=1
        ))
        return
    for o in outcomes:
        errors = "  ".join(
            f"{c} {e:+6.2f} %" if (e := o.error_pct(c)) is not None else f"{c}    n/a" for c in CYCLES
        )
        click.echo(f"{o.case_set + '/' + o.case:<44} {errors}" + (f"  ERROR {o.error}" if o.error else ""))
    click.echo(f"\n{'':12}{'n':>6}{'mean':>8}{'std':>8}{'min':>8}{'max':>8}{'±2.5%':>8}{'±4%':>8}{'IQR':>8}")
    for cycle, row in (table | phase_table).items():
        click.echo(
            f"{cycle:<12}{row['count']:>6}{row['mean_pct']:>8.2f}{row['std_pct']:>8.2f}{row['min_pct']:>8.2f}"
            f"{row['max_pct']:>8.2f}{row['within_2_5_pct']:>7.0f}%{row['within_4_pct']:>7.0f}%{row['iqr_pct']:>8.2f}"
        )
    for line in _interval_lines(shipped, estimate, self_check_pct, left_out):
        click.echo(line)
    click.echo(f"\n{total} cases in {seconds:.1f} s on {workers} processes: {speed['cases_per_s']:.1f} cases/s "
               "(from the command's start: imports, reading, correlations, statistics)")


def _interval_lines(shipped: dict, estimate, self_check_pct: float, left_out: dict) -> list[str]:
    """The interval part of ``co2ta validate``'s table: the shipped intervals' coverage, the structural terms
    re-estimated from the validated sets and, with several sets, the leave-one-set-out table."""
    from app.validation import NEDC_PHASES, TARGET_COVERAGE_PCT, TARGET_MEAN_HALF_WIDTH_PCT
    from simcore.uncertainty import SELF_CHECK_STRUCTURAL_ERROR_PCT, STRUCTURAL_ERROR_PCT

    header = f"  {'set':<36}{'gearbox':<11}" + "".join(f"{phase + ': n  cover  half-w':>24}" for phase in NEDC_PHASES)

    def rows(table: dict) -> list[str]:
        lines = []
        for case_set, by_gearbox in table.items():
            for n, (gearbox, by_phase) in enumerate(by_gearbox.items()):
                cells = "".join(
                    f"{row['count']:>10}{row['coverage_pct']:>6.0f} %{row['mean_half_width_pct']:>6.2f} %"
                    if (row := by_phase.get(phase)) else f"{'':>24}" for phase in NEDC_PHASES
                )
                lines.append(f"  {'' if n else case_set:<36}{gearbox:<11}{cells}")
        return lines

    def terms(pct: dict[str, dict[str, float]], fit=None) -> list[str]:
        lines = []
        for phase, values in pct.items():
            text = ", ".join(f"{term} {value:.2f}" for term, value in values.items()) or "none"
            if fit is not None and (pooled := fit.pooled(phase)):
                text += "; too few values (the largest gearbox term for a gearbox type, pooled for a state): " + ", ".join(
                    f"{term} ({n})" for term, n in pooled.items())
            lines.append(f"    {phase:<9} {text}")
        return lines

    lines = ["", "95 % intervals as `co2ta run` ships them (simcore.uncertainty.STRUCTURAL_ERROR_PCT): NEDC",
             header, *rows(shipped["nedc"]),
             "WLTP self-checks (judged against the bags they were fitted on)", header, *rows(shipped["wltp"]),
             "", "Structural terms [% of the value, 1 σ] re-estimated from all these sets (maximum likelihood beside "
             "the other sources; what STRUCTURAL_ERROR_PCT holds when it is current):",
             *terms(estimate.pct, estimate), f"    WLTP self-check {self_check_pct:.2f}",
             "  shipped:", *terms(STRUCTURAL_ERROR_PCT), f"    WLTP self-check {SELF_CHECK_STRUCTURAL_ERROR_PCT:.2f}"]
    if left_out:
        low, high = TARGET_COVERAGE_PCT
        lines += ["", "Leave one set out: the structural terms re-estimated from the other sets, the NEDC intervals "
                  "rebuilt with them, on the set left out", f"(target: {low:.0f}–{high:.0f} % coverage and a mean "
                  f"half-width ≤ {TARGET_MEAN_HALF_WIDTH_PCT:g} % in every phase)", header]
        for case_set, item in left_out.items():
            lines += rows({case_set: item.coverage})
            lines += [f"    {'meets' if item.meets_target() else 'misses'} the target; the terms without it:",
                      *terms(item.fit.pct, item.fit)]
    return lines


@main.command()
@click.argument("folder", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--workers", type=click.IntRange(min=1), help="worker processes [one per usable core]")
def checks(folder: Path, workers: int | None) -> None:
    """The calibration checks' false alarms on every case under FOLDER and their detection of broken copies."""
    import app.process.one_blas_thread  # noqa: F401 - before numpy loads: the processes are the parallelism
    from app.evidence.broken_inputs import check_corpus, format_quality_term, format_rates
    from app.process.cores import usable_cores

    try:
        outcomes = check_corpus(folder, workers or usable_cores())
    except FileNotFoundError as error:
        raise click.ClickException(str(error)) from None
    click.echo(format_rates(outcomes))
    click.echo(format_quality_term(outcomes))


@main.command()
@click.argument("folder", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--workers", type=click.IntRange(min=1), help="worker processes [one per usable core]")
def constants(folder: Path, workers: int | None) -> None:
    """Every constant fitted on development data, and its choice with each set under FOLDER left out."""
    import app.process.one_blas_thread  # noqa: F401 - before numpy loads: the processes are the parallelism
    from app.evidence.constants import format_tables, run_grid
    from app.process.cores import usable_cores

    click.echo(format_tables(run_grid(folder, workers or usable_cores())))


INPUT_MODES = click.Choice(["ta", "declaration", "engineering"])
EXIT_INVALID_INPUT = 2


def _load_or_exit(file: Path, mode: str, as_json: bool):
    """The validated input, or the list of its errors and exit 2 (never a traceback)."""
    import json

    from app.inputs import InputErrors, load_input_path
    from app.inputs.errors import refusal_line

    try:
        return load_input_path(file, mode=mode)
    except InputErrors as error:
        errors = error.as_list()
    except Exception as error:  # a defect of the reader must still not end in a traceback
        raise click.ClickException(
            f"{file}: internal error while reading the input: {type(error).__name__}: {error}"
        ) from error
    if as_json:
        click.echo(json.dumps({"valid": False, "mode": mode, "errors": errors}, indent=2))
    else:
        click.echo(f"{file}: INVALID in {mode} mode, {len(errors)} error(s):", err=True)
        for item in errors:
            click.echo(f"  - {refusal_line(item)}", err=True)
    raise SystemExit(EXIT_INVALID_INPUT)


@main.command()
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--mode", type=INPUT_MODES, default="declaration", show_default=True)
@click.option("--json", "as_json", is_flag=True, help="print the outcome as JSON")
def check(file: Path, mode: str, as_json: bool) -> None:
    """Validate FILE (CO2MPAS xlsx or JSON case): exit 0 when valid, 2 with the list of errors."""
    import json

    validated = _load_or_exit(file, mode, as_json)
    if as_json:
        click.echo(json.dumps({
            "valid": True, "mode": mode, "family_id": validated.family_id, "source_format": validated.source_format,
            "input_sha256": validated.sha256(), "warnings": [w.as_dict() for w in validated.warnings],
        }, indent=2))
        return
    click.echo(f"{file}: valid in {mode} mode ({validated.source_format}, family "
               f"{validated.family_id or '-'}), {len(validated.warnings)} warning(s)")
    for warning in validated.warnings:
        click.echo(f"  ! {warning.loc}: {warning.message}")


@main.command()
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--mode", type=INPUT_MODES, default="declaration", show_default=True)
@click.option("--json", "as_json", is_flag=True,
              help="print the whole result document as JSON: its canonical form, the bytes the service stores")
@click.option("--report", type=click.Path(dir_okay=False, path_type=Path), help="also write the xlsx report here")
def run(file: Path, mode: str, as_json: bool, report: Path | None) -> None:
    """Correlate FILE locally (no service): WLTP calibration and NEDC prediction, printed."""
    from app.canonical import large_canonical_json
    from app.correlation import run_correlation
    from app.reports.document import summary_lines

    validated = _load_or_exit(file, mode, as_json)
    document = run_correlation(validated)
    if report is not None:
        from app.reports.excel import write_report

        report.write_bytes(write_report(document))
    if as_json:
        # the stored form (orjson, keys sorted, 0.5 ms) rather than json.dumps (4.7 ms) of the same values
        click.echo(large_canonical_json(document))
    else:
        click.echo("\n".join(summary_lines(document)))


@main.command()
@click.option("--input", "input_path", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="case to benchmark [the shipped CO2MPAS demo input]")
@click.option("--repeats", type=click.IntRange(min=1), default=20, show_default=True,
              help="simulate runs per cycle; the correlation runs a quarter as often (at least once)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def bench(input_path: Path | None, repeats: int, as_json: bool) -> None:
    """Time simulate() on the WLTC and NEDC, a whole correlation, reading the demo workbook, and the
    imports of co2ta run in a fresh interpreter."""
    import json

    from app.benchmarks.model import format_table, run_bench

    figures = run_bench(input_path, simulate_runs=repeats, correlate_runs=max(1, repeats // 4))
    click.echo(json.dumps(figures) if as_json else format_table(figures))


from app.cli_access import audit, keys, orgs  # noqa: E402 - the access-control groups (organisations, keys, ledger)

main.add_command(orgs)
main.add_command(keys)
main.add_command(audit)

if __name__ == "__main__":
    main()
