"""SQLite: a write transaction (``session_factory.begin()``) takes the write lock when it begins, so
writers take turns; a read (a session that only autobegins) waits for no writer (WAL). Commits are
synced; with background checkpoints a commit never copies the WAL into the database file."""

from __future__ import annotations

import threading
import time

import pytest
from sqlalchemy import func, select
from sqlalchemy.exc import OperationalError

from app.db.models import Organisation
from app.db.session import background_wal_checkpoints, make_engine, make_session_factory, upgrade


def test_reads_wait_for_no_writer_and_a_second_writer_waits_for_the_first(tmp_path):
    url = f"sqlite:///{tmp_path / 'co2ta.sqlite3'}"
    upgrade(url)
    session_factory = make_session_factory(make_engine(url, sqlite_busy_timeout_seconds=30))
    impatient = make_session_factory(make_engine(url, sqlite_busy_timeout_seconds=0.2))
    holding, release = threading.Event(), threading.Event()

    def writer() -> None:
        with session_factory.begin() as session:
            session.add(Organisation(name="Held", kind="manufacturer"))
            session.flush()
            holding.set()
            release.wait(60)

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        assert holding.wait(30)
        with session_factory() as session:  # would wait out the 30 s busy timeout if reads took the lock
            assert session.scalar(select(func.count()).select_from(Organisation)) == 0  # not committed yet
        with pytest.raises(OperationalError, match="database is locked"), impatient.begin() as session:
            session.execute(select(1))  # a writer asks for the lock as it begins, and is refused here
    finally:
        release.set()
        thread.join(60)
    with impatient.begin() as session:
        assert session.scalar(select(func.count()).select_from(Organisation)) == 1


def test_commits_are_synced_and_with_background_checkpoints_only_the_thread_copies_the_wal(tmp_path):
    path = tmp_path / "co2ta.sqlite3"
    upgrade(f"sqlite:///{path}")
    engine = make_engine(f"sqlite:///{path}", background_checkpoints=True)
    session_factory = make_session_factory(engine)
    with engine.connect() as connection:
        assert connection.exec_driver_sql("PRAGMA synchronous").scalar() == 2  # FULL
        assert connection.exec_driver_sql("PRAGMA wal_autocheckpoint").scalar() == 0
    size_before = path.stat().st_size
    for number in range(20):  # ~2 MB of WAL: past the 1000 pages at which a commit would checkpoint
        with session_factory.begin() as session:
            session.add(Organisation(name=f"org {number} " + "x" * 100_000, kind="manufacturer"))
    assert path.stat().st_size == size_before  # every page is still in the WAL only
    with background_wal_checkpoints(engine, interval_seconds=0.05):
        deadline = time.monotonic() + 30
        while path.stat().st_size < size_before + 2_000_000 and time.monotonic() < deadline:
            time.sleep(0.05)
    assert path.stat().st_size >= size_before + 2_000_000
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(Organisation)) == 20


def test_a_queued_writer_takes_the_lock_as_soon_as_it_is_released(tmp_path):
    """SQLite's busy handler would notice a lock released after 235 ms only at 328 ms (it sleeps 1, 2,
    5, …, 50, 100 ms between tries); the writers here try every 0.5-2 ms. Other statements keep the
    busy timeout. The first writer rolls back: a commit's sync can stall on a busy disk, and the lock
    is held until the sync is done."""
    url = f"sqlite:///{tmp_path / 'co2ta.sqlite3'}"
    upgrade(url)
    session_factory = make_session_factory(make_engine(url, sqlite_busy_timeout_seconds=30))
    holding, released_at = threading.Event(), []

    def writer() -> None:
        with session_factory() as session:
            session.begin()
            session.add(Organisation(name="First", kind="manufacturer"))
            session.flush()
            holding.set()
            time.sleep(0.235)
            released_at.append(time.monotonic())
            session.rollback()

    thread = threading.Thread(target=writer)
    thread.start()
    assert holding.wait(30)
    with session_factory.begin() as session:
        locked_at = time.monotonic()
        session.add(Organisation(name="Second", kind="manufacturer"))
        assert session.connection().exec_driver_sql("PRAGMA busy_timeout").scalar() == 30_000
    thread.join(60)
    assert locked_at - released_at[0] < 0.05
    with session_factory() as session:
        assert session.scalars(select(Organisation.name)).all() == ["Second"]
