"""``BINARY_RESULTS``: on PostgreSQL a statement's results in the binary format, the same values as
without it (on SQLite the option changes nothing)."""

from __future__ import annotations

import os

from sqlalchemy import select

from app.db.models import Submission
from app.db.session import BINARY_RESULTS
from app.jobs import queue


def test_a_stored_input_reads_back_the_same_in_binary(session_factory):
    stored_bytes = bytes(range(256)) * 2000 + os.urandom(1000)  # every byte value, ~0.5 MB: TOASTed
    with session_factory.begin() as session:
        submission = Submission(
            mode="ta",
            source_format="json",
            raw_input=stored_bytes,
            canonical_sha256="0" * 64,
            canonical_json=stored_bytes[::-1],
            input_sha256="1" * 64,
            warnings=[{"rule": "a_rule", "value": 1.5, "message": "é ✓"}],
        )
        session.add(submission)
        session.flush()
        queue.enqueue(session, submission.id, 3)
    statement = select(
        Submission.raw_input,
        Submission.canonical_json,
        Submission.warnings,
        Submission.created_at,
        Submission.mode,
    ).where(Submission.id == submission.id)
    with session_factory() as session:
        as_text = session.execute(statement).one()
        result = session.connection().execute(statement.execution_options(**BINARY_RESULTS))
        if session.bind.dialect.name == "postgresql":
            binary = 1  # libpq's format code of a binary column
            formats = {
                result.cursor.pgresult.fformat(column) for column in range(len(statement.selected_columns))
            }
            assert formats == {binary}
        in_binary = result.one()
    assert in_binary == as_text
    assert in_binary.raw_input == stored_bytes and in_binary.canonical_json == stored_bytes[::-1]
