"""Bad input at the edge: a generated corpus of malformed JSON and xlsx inputs is refused with clear 4xx
errors and never a 5xx; oversized and zip-bomb uploads are refused early."""

from __future__ import annotations

import re
import select as io_select
import socket
import time
from collections import Counter

import pytest
from fastapi.testclient import TestClient
from malformed_corpus import MalformedInput, corpus
from reliability_helpers import manufacturer_headers, service_environment, start_api
from sqlalchemy import func, select

from app.config import Settings
from app.db.models import Submission
from app.db.session import make_engine, make_session_factory, upgrade
from app.main import create_app

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    data_dir = tmp_path_factory.mktemp("malformed")
    url = f"sqlite:///{data_dir / 'co2ta.sqlite3'}"
    upgrade(url)
    app = create_app(Settings(data_dir=data_dir, database_url=url, submission_burst=100_000))
    headers = manufacturer_headers(app.state.context.session_factory)
    with TestClient(app) as client:
        yield client, headers, app.state.context.session_factory


def send(client: TestClient, headers: dict, entry: MalformedInput):
    if entry.filename is None:
        return client.post(
            "/api/v1/submissions?mode=ta",
            content=entry.data,
            headers={**headers, "content-type": entry.content_type},
        )
    return client.post(
        "/api/v1/submissions",
        data={"mode": "ta"},
        files={"file": (entry.filename, entry.data, entry.content_type)},
        headers=headers,
    )


def clarity_problems(answer: dict) -> list[str]:
    """What is missing for a person to fix the input: every error names the field, value and rule."""
    if not isinstance(answer.get("detail"), str) or not answer["detail"]:
        return ["no detail"]
    errors = answer.get("errors")
    if errors is None:
        return []
    if not errors:
        return ["an empty error list"]
    problems = []
    for error in errors:
        if set(error) != {"loc", "value", "rule", "message"}:
            problems.append(f"error keys {sorted(error)}")
        elif not (error["loc"] and error["rule"] and error["message"]):
            problems.append(f"empty loc, rule or message in {error}")
    return problems


def test_every_malformed_input_gets_a_clear_4xx_and_nothing_is_stored(service):
    client, headers, session_factory = service
    entries = corpus()
    assert len(entries) >= 200 and len({entry.name for entry in entries}) == len(entries)
    statuses: Counter[int] = Counter()
    wrong: list[str] = []
    for entry in entries:
        response = send(client, headers, entry)
        statuses[response.status_code] += 1
        if not 400 <= response.status_code < 500:
            wrong.append(f"{entry.name}: HTTP {response.status_code} {response.text[:300]}")
        elif problems := clarity_problems(response.json()):
            wrong.append(f"{entry.name}: {problems} in {response.text[:300]}")
    print(f"{len(entries)} malformed inputs: {dict(statuses)}")
    assert not wrong, "\n".join(wrong)
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(Submission)) == 0


def test_a_zip_bomb_is_refused_from_its_directory_without_decompressing(service):
    client, headers, _ = service
    bomb = next(entry for entry in corpus() if entry.name.startswith("xlsx: zip bomb: 300 MiB"))
    started = time.perf_counter()
    response = send(client, headers, bomb)
    elapsed = time.perf_counter() - started
    assert response.status_code == 422
    assert any("zip bomb" in error["message"] for error in response.json()["errors"])
    assert elapsed < 2.0, f"{elapsed:.1f} s: the bomb was decompressed"


def read_answer(connection: socket.socket) -> bytes:
    """Status line, headers and the body (as long as its Content-Length says)."""
    answer = b""
    while b"\r\n\r\n" not in answer:
        answer += connection.recv(65536)
    head, body = answer.split(b"\r\n\r\n", 1)
    length = int(re.search(rb"content-length: (\d+)", head, re.I).group(1))
    while len(body) < length:
        body += connection.recv(65536)
    return head + b"\r\n\r\n" + body


def test_an_oversized_upload_is_refused_before_its_body_is_sent(tmp_path):
    url = f"sqlite:///{tmp_path / 'co2ta.sqlite3'}"
    upgrade(url)
    engine = make_engine(url)
    authorization = manufacturer_headers(make_session_factory(engine))["Authorization"].encode()
    engine.dispose()
    service, base_url = start_api(service_environment(url, tmp_path), tmp_path / "serve.log", concurrency=0)
    try:
        port = int(base_url.rsplit(":", 1)[1])
        with socket.create_connection(("127.0.0.1", port), timeout=10) as connection:
            connection.sendall(
                b"POST /api/v1/submissions HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: "
                + authorization
                + b"\r\n"
                b"Content-Type: application/json\r\nContent-Length: 1073741824\r\n\r\n"
            )
            answer = read_answer(connection)  # no byte of the announced 1 GiB was sent
        assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
        assert b"CO2TA_MAX_BODY_BYTES" in answer
        with socket.create_connection(("127.0.0.1", port), timeout=10) as connection:
            connection.sendall(
                b"POST /api/v1/submissions HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: "
                + authorization
                + b"\r\n"
                b"Content-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n"
            )
            sent, chunk = 0, b"x" * 65536
            connection.settimeout(5)
            while sent < 200 * 1024 * 1024:  # a streamed body without a declared size
                try:
                    connection.sendall(b"%x\r\n%s\r\n" % (len(chunk), chunk))
                except (TimeoutError, BrokenPipeError, ConnectionResetError):
                    break  # the server stopped reading
                sent += len(chunk)
                if io_select.select([connection], [], [], 0)[0]:
                    break  # the server answered
            answer = read_answer(connection)
        assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
        limit = Settings().max_body_bytes
        print(f"streamed body refused after {sent / 2**20:.1f} MiB (limit {limit / 2**20:.0f} MiB)")
        assert sent < limit + 8 * 1024 * 1024, f"the server read {sent} bytes of a body limited to {limit}"
    finally:
        service.stop()
