"""Engines and sessions, and the migration state check the service runs before it starts.

SQLite runs in WAL mode. A write transaction starts with ``BEGIN IMMEDIATE``: the write lock is taken
up front, so writers (API and worker processes) queue for it (tried every few milliseconds, up to the
busy timeout) instead of failing halfway through a transaction; this is also what serialises job
claims on SQLite. A read takes no lock.
Commits are durable (``synchronous=FULL``: the WAL is synced at every commit, so an accepted submission
survives a power cut). The long-running processes (API, workers) copy the WAL into the database in a
background thread (``background_wal_checkpoints``) instead of at every thousandth page of a commit,
which would sync the whole database file inside whichever request happened to commit then.
"""

from __future__ import annotations

import logging
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pydantic_core
from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from psycopg import pq
from sqlalchemy import Engine, Select, create_engine, event, insert
from sqlalchemy.engine import make_url
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from app.canonical import EncodedJSON
from app.process.periodic import every

log = logging.getLogger("co2ta.db")
WRITE_LOCK_FIRST_PAUSE_SECONDS, WRITE_LOCK_LONGEST_PAUSE_SECONDS = 0.0005, 0.002
_WRITES = "co2ta_writes"  # the execution option that marks a write transaction's connection (_Session)
_BINARY = "co2ta_binary_results"
# A statement's execution options for its results in PostgreSQL's binary format (psycopg): a ``bytea``
# value comes as its bytes instead of as hex text twice its length, which the server writes and the
# client parses (a stored 450 kB input through SQLAlchemy: 6.1 ms as text, 1.9 ms in binary, on two
# cores). Not the default: SQLAlchemy reads some catalog types (reflection, migrations) as text only.
BINARY_RESULTS = {_BINARY: True}
MIGRATIONS_DIR = Path(__file__).resolve().parents[2] / "migrations"


class DatabaseNotMigrated(RuntimeError):
    """The database schema is not at the newest migration."""


def make_engine(
    url: str, sqlite_busy_timeout_seconds: float = 60.0, *, background_checkpoints: bool = False
) -> Engine:
    """``sqlite_busy_timeout_seconds``: how long a SQLite writer waits for the write lock before
    ``OperationalError: database is locked`` (the API answers 503). ``background_checkpoints``: on
    SQLite, commits never checkpoint the WAL; the caller runs ``background_wal_checkpoints``."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        engine = create_engine(
            url, pool_pre_ping=True, pool_size=10, max_overflow=20, json_serializer=_json_text
        )
        if parsed.get_driver_name() == "psycopg":
            event.listen(engine, "before_cursor_execute", _binary_results_when_asked)
        return engine
    if parsed.database and parsed.database != ":memory:":
        Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(
        url, connect_args={"timeout": sqlite_busy_timeout_seconds}, json_serializer=_json_text
    )

    @event.listens_for(engine, "connect")
    def _configure_sqlite(dbapi_connection, _record):
        dbapi_connection.isolation_level = None  # let the "begin" hook below issue BEGIN itself
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=FULL")
        if background_checkpoints:
            cursor.execute("PRAGMA wal_autocheckpoint=0")
        cursor.execute(f"PRAGMA busy_timeout={round(sqlite_busy_timeout_seconds * 1000)}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _begin(connection):
        # a writer takes the write lock at once, so it waits its turn instead of failing when another
        # writer committed after its first read; a reader (WAL) takes no lock at all
        if connection.get_execution_options().get(_WRITES, False):
            _begin_immediate(connection, sqlite_busy_timeout_seconds)
        else:
            connection.exec_driver_sql("BEGIN")

    return engine


def _binary_results_when_asked(_connection, cursor, _statement, _parameters, context, _executemany) -> None:
    if context is not None and context.execution_options.get(_BINARY):
        cursor.format = pq.Format.BINARY


def _begin_immediate(connection, timeout_seconds: float) -> None:
    """``BEGIN IMMEDIATE``, tried again every 0.5-2 ms while another connection holds the write lock, for
    up to ``timeout_seconds`` (then SQLite's "database is locked"). SQLite's own busy handler, which waits
    for every other statement, sleeps 1, 2, 5, 10, … up to 100 ms between its tries: a writer queued
    behind a 5 ms transaction would often wait 8-18 ms."""
    busy_timeout_ms = round(timeout_seconds * 1000)
    deadline = time.monotonic() + timeout_seconds
    pause_seconds = WRITE_LOCK_FIRST_PAUSE_SECONDS
    connection.exec_driver_sql("PRAGMA busy_timeout=0")
    try:
        while True:
            try:
                connection.exec_driver_sql("BEGIN IMMEDIATE")
                return
            except OperationalError as error:
                if "database is locked" not in str(error.orig) or time.monotonic() >= deadline:
                    raise
            time.sleep(pause_seconds)
            pause_seconds = min(2 * pause_seconds, WRITE_LOCK_LONGEST_PAUSE_SECONDS)
    finally:
        connection.exec_driver_sql(f"PRAGMA busy_timeout={busy_timeout_ms}")


WAL_CHECKPOINT_INTERVAL_SECONDS = 0.05
"""Checkpoints copy the WAL into the database file and sync that file, and the disk's syncs are what
the commits wait for: what counts is how much one round copies. At 15 submissions/s (900 kB each) a
round every 0.2 s instead of every 1 s halved the p99 of a submission's persistence (24 against 49 ms,
the mean of five pairs of runs) and cut its p99 through HTTP from 90 to 62 ms. One client sending back
to back (~45/s) makes 0.2 s rounds of ~9 MB: persistence p99 47-53 ms, max 107-110 ms, against 15-20 ms,
max 16-23 ms every 0.05 s (on 2026-12-18); at 15/s 0.05 s is no worse (p99 18.5 against 18.3 ms, six
runs each). An idle round only looks at the WAL's index (the idle API: 0.55 % of a core)."""


@contextmanager
def background_wal_checkpoints(
    engine: Engine, interval_seconds: float = WAL_CHECKPOINT_INTERVAL_SECONDS
) -> Iterator[None]:
    """While in the block, a thread checkpoints a SQLite file database's WAL every ``interval_seconds``
    (passive: it waits for no reader or writer, and does what it can). Nothing on other databases."""
    database = engine.url.database
    if engine.dialect.name != "sqlite" or not database or database == ":memory:":
        yield
        return

    # One connection for every round, opened by the thread's first round (opening one reads the schema)
    # and closed by the block's end, once the thread has stopped.
    connection: sqlite3.Connection | None = None

    def checkpoint() -> None:
        nonlocal connection
        if connection is None:
            connection = sqlite3.connect(database, timeout=0, check_same_thread=False)
        try:
            connection.execute("PRAGMA wal_checkpoint(PASSIVE)")
        except sqlite3.OperationalError as error:  # busy now: the next round does it
            log.debug("WAL checkpoint skipped: %s", error)

    try:
        with every(interval_seconds, checkpoint, name="wal-checkpoints"):
            yield
    finally:
        if connection is not None:
            connection.close()


def _json_text(value) -> str:
    """JSON columns are written by pydantic's encoder: the same JSON as ``json.dumps``, about five times
    faster on a result document; an ``EncodedJSON`` as the bytes it was encoded to."""
    if isinstance(value, EncodedJSON):
        return value.canonical.decode()
    return pydantic_core.to_json(value).decode()


class _Session(Session):
    """A session of ``make_session_factory``: ``session_factory.begin()`` (an explicit ``begin``) is a
    write transaction, which on SQLite takes the write lock when it begins; a session that only
    autobegins (``with session_factory() as session``) reads, and on SQLite waits for no writer."""

    def begin(self, nested: bool = False):
        transaction = super().begin(nested)
        if not nested:
            self.connection(execution_options={_WRITES: True})
        return transaction


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, class_=_Session, expire_on_commit=False)


def claim_first(session: Session, statement: Select, parameters: dict | None = None):
    """The first row (a ``Row``) that ``statement`` selects with ``parameters``, held by this transaction
    until it ends, or None. Rows that other transactions hold are skipped on PostgreSQL (``FOR UPDATE
    SKIP LOCKED``), so claimers never wait on each other; on SQLite the transaction's ``BEGIN
    IMMEDIATE`` already serialises claimers."""
    if session.bind.dialect.name == "postgresql":
        statement = statement.with_for_update(skip_locked=True)
    return session.execute(statement.limit(1), parameters).first()


def insert_row(session: Session, row: object) -> None:
    """Writes a new ORM object as one INSERT of the columns it sets (the others take their defaults), in
    the caller's transaction and outside the unit of work: the rows of a job's result, written so, take
    a few milliseconds less than added and flushed. The object stays transient, with its values as given,
    so whatever is hashed or signed from it must be set on it before (its id, its ``created_at``)."""
    table = row.__table__
    values = {
        column.key: value for column in table.columns if (value := getattr(row, column.key)) is not None
    }
    session.execute(insert(table), values)


def alembic_config(url: str) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return config


def upgrade(url: str) -> str:
    """Upgrades the database at ``url`` to the newest migration and returns that revision."""
    engine = make_engine(url)
    try:
        config = alembic_config(url)
        with engine.begin() as connection:
            config.attributes["connection"] = connection
            command.upgrade(config, "head")
        return ScriptDirectory.from_config(config).get_current_head()
    finally:
        engine.dispose()


def ensure_migrated(engine: Engine) -> None:
    """Raises ``DatabaseNotMigrated`` unless the schema is at the newest migration."""
    head = ScriptDirectory.from_config(alembic_config(engine.url.render_as_string(False))).get_current_head()
    with engine.connect() as connection:
        current = MigrationContext.configure(connection).get_current_revision()
    if current != head:
        raise DatabaseNotMigrated(
            f"database {engine.url.render_as_string(hide_password=True)} is at migration {current or 'none'}, "
            f"the service needs {head}: run `co2ta migrate`"
        )
