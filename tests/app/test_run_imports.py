"""``co2ta run FILE --json`` in a fresh interpreter imports the input layer, the model and their
libraries, and nothing the command does not use: no web framework, database or settings layer, no
scikit-learn (only a CVT's calibration needs it), no scipy (the calibrations' two solvers are simcore's
own), and no openpyxl (the workbook reader reads the zip itself; openpyxl writes the xlsx reports). ``co2ta bench``'s ``import_s`` times exactly these imports."""

from __future__ import annotations

import subprocess
import sys

from app.benchmarks.model import run_import_statement
from app.inputs import demo_path

UNUSED_BY_RUN = {
    "sklearn", "fastapi", "starlette", "uvicorn", "sqlalchemy", "alembic", "psycopg", "httpx", "jinja2",
    "pydantic_settings", "prometheus_client", "cryptography", "scipy",
    "app.config", "app.db", "app.services", "app.jobs", "openpyxl", "lxml",
}


def _imported(*arguments: str) -> set[str]:
    completed = subprocess.run(
        [sys.executable, "-X", "importtime", *arguments], capture_output=True, text=True, timeout=300, check=True
    )
    return {
        line.rsplit("|", 1)[1].strip()
        for line in completed.stderr.splitlines()
        if line.startswith("import time:") and "self [us]" not in line
    }


def test_co2ta_run_imports_what_it_uses_and_bench_times_those_imports():
    by_run = _imported("-m", "app.cli", "run", str(demo_path()), "--json")
    assert {"numpy", "simcore.calibrate.solvers", "app.inputs.xlsx", "pydantic", "simcore.correlate"} <= by_run
    assert not UNUSED_BY_RUN & by_run
    timed_by_bench = _imported("-c", run_import_statement())
    assert {name for name in by_run - timed_by_bench if name.split(".")[0] in {"app", "simcore"}} <= {
        "app.inputs.to_simcore",  # imported by the run itself, when the input is handed to the model
    }
    assert not UNUSED_BY_RUN & timed_by_bench
