"""The paths a correlation takes give the same result to the bit: ``co2ta run --json`` in a fresh
interpreter (which imports no scikit-learn, scipy.signal or scipy.ndimage, and runs BLAS on every core),
a worker process forked by the service's fork server (everything preloaded, one BLAS thread), this
process, and ``co2ta validate`` on processes forked from it, on the demo and every shared dev case. A speed
change that moved a result by one ulp on any path fails here."""

from __future__ import annotations

import subprocess
import sys
from multiprocessing.connection import Connection
from pathlib import Path

import orjson
import pytest
from helpers.shared_data import SHARED_DATA

from app.canonical import large_canonical_json
from app.correlation import run_correlation
from app.inputs import demo_path, load_input_path
from app.process.forkserver import fork_server_context
from app.validation import validate

DEV_CASES = SHARED_DATA / "dev-cases"
CASES = [demo_path(), *sorted(DEV_CASES.glob("case-*/case.xlsx"))]


def _documents(paths: list[Path]) -> list[bytes]:
    return [large_canonical_json(run_correlation(load_input_path(path))) for path in paths]


def _send_documents(paths: list[Path], connection: Connection) -> None:
    connection.send(_documents(paths))
    connection.close()


def _in_a_forked_worker(paths: list[Path]) -> list[bytes]:
    context = fork_server_context()
    receiving, sending = context.Pipe(duplex=False)
    child = context.Process(target=_send_documents, args=(paths, sending))
    child.start()
    sending.close()
    try:
        assert receiving.poll(300), "the forked worker did not answer"
        return receiving.recv()
    finally:
        child.join(30)


def _fresh_interpreter(path: Path) -> bytes:
    completed = subprocess.run(
        [sys.executable, "-m", "app.cli", "run", str(path), "--json"], capture_output=True, timeout=300, check=True
    )
    return completed.stdout.rstrip(b"\n")


@pytest.fixture(scope="module")
def documents() -> list[bytes]:
    assert len(CASES) > 1, "the demo and the shared dev cases"
    return _documents(CASES)


@pytest.mark.slow
def test_a_fresh_co2ta_run_and_a_forked_worker_give_the_documents_of_this_process(documents):
    assert _in_a_forked_worker(CASES) == documents
    for path, document in zip(CASES, documents, strict=True):
        assert _fresh_interpreter(path) == document, path


@pytest.mark.slow
def test_validate_on_forked_processes_predicts_what_the_documents_hold(documents):
    predicted = {
        path.parent.name: {cycle: document[cycle]["co2_g_km"] for cycle in ("nedc_h", "nedc_l")}
        for path, document in zip(CASES[1:], map(orjson.loads, documents[1:]), strict=True)
    }
    parallel = validate(DEV_CASES, workers=2)
    assert [outcome.case for outcome in parallel] == sorted(predicted)
    assert {outcome.case: outcome.predicted_g_km for outcome in parallel} == predicted
    assert parallel == validate(DEV_CASES, workers=1)
