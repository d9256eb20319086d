"""What differs between the database backends, in one place.

Everything in jobs/ that depends on the backend asks :func:`of` (an engine or connection) for its
:class:`Dialect`: engine set-up, how a transaction serialises against others of its kind, row locks, the
database clock, upserts, integrity checks and damage codes, where the data lives. A third backend is one
more subclass here (registered in :data:`DIALECTS`) and one more parameter of the database fixture in
tests/jobs_fixtures.py.
"""
from __future__ import annotations

import random
import sqlite3
import time
from pathlib import Path

import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.engine import Connection, Engine

__all__ = ["Dialect", "SQLite", "PostgreSQL", "DIALECTS", "of"]


class Dialect:
    """The backend-specific parts of the results database (one instance per backend)."""

    name: str = ""
    #: row locks for claims (``SELECT ... FOR UPDATE SKIP LOCKED``); False where a writer locks the database
    row_locks: bool = False

    def configure(self, eng: Engine, read_only: bool = False) -> None:
        """Set up a new engine (connection hooks)."""

    def engine_options(self) -> dict:
        """Keyword arguments for ``sqlalchemy.create_engine``."""
        return {}

    def serialise(self, conn: Connection, what: str) -> None:
        """Make this write transaction exclusive among those of kind ``what`` ("schema", "submit")."""

    def now_sql(self) -> sa.ColumnElement:
        """SQL expression for the database clock in epoch seconds."""
        raise NotImplementedError

    def now(self, conn: Connection) -> float:
        """The database clock, in epoch seconds (leases never compare two machines' clocks)."""
        return float(conn.execute(sa.select(self.now_sql())).scalar_one())

    def upsert_metrics_sql(self) -> str:
        """The driver-level statement inserting (job_id, key, step, value, wall) rows, the latest winning."""
        raise NotImplementedError

    def integrity_problems(self, conn: Connection) -> list[str]:
        """What a full check of the database's pages finds ([] when sound or when the backend checks as it reads)."""
        return []

    def is_damaged(self, orig: BaseException) -> bool:
        """Whether a driver error says the database's files are damaged."""
        return False

    def file(self, eng: Engine) -> Path | None:
        """The database file, for a backend that is one (None otherwise)."""
        return None

    def where(self, eng: Engine) -> str:
        """Where the data is, for messages: the file's path or the server URL without its password."""
        return eng.url.render_as_string(hide_password=True)

    def settle(self, eng: Engine) -> None:
        """Leave the stored data whole after a bulk write (e.g. no pending write-ahead log)."""


class SQLite(Dialect):
    """SQLite in WAL mode; every write transaction starts with ``BEGIN IMMEDIATE``, so concurrent writers
    queue on the database lock instead of failing half-way with "database is locked"."""

    name = "sqlite"
    _DAMAGED = {11, 26}  # SQLITE_CORRUPT, SQLITE_NOTADB

    def engine_options(self) -> dict:
        return {"connect_args": {"timeout": 60}}

    def configure(self, eng: Engine, read_only: bool = False) -> None:
        @event.listens_for(eng, "connect")
        def _on_connect(dbapi_conn, _record):
            dbapi_conn.isolation_level = None  # we issue BEGIN ourselves
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA busy_timeout = 60000")
            if not read_only:  # setting the journal mode writes
                cur.execute("PRAGMA journal_mode = WAL")
                cur.execute("PRAGMA synchronous = NORMAL")
            cur.execute("PRAGMA foreign_keys = ON")
            cur.close()

        @event.listens_for(eng, "begin")
        def _on_begin(conn):
            # Writers take the lock up front: a deferred BEGIN that later upgrades to a
            # write fails with "database is locked" instead of waiting for busy_timeout.
            if conn.get_execution_options().get("readonly", False):
                conn.exec_driver_sql("BEGIN")
                return
            begin_immediate(conn.connection.dbapi_connection)

    def serialise(self, conn: Connection, what: str) -> None:
        pass  # BEGIN IMMEDIATE already made every write transaction exclusive

    def now_sql(self) -> sa.ColumnElement:
        return sa.literal_column("((julianday('now') - 2440587.5) * 86400.0)")

    def now(self, conn: Connection) -> float:
        return conn.execute(sa.text("SELECT (julianday('now') - 2440587.5) * 86400.0")).scalar_one()

    def upsert_metrics_sql(self) -> str:
        return ("INSERT INTO metrics (job_id, key, step, value, wall) VALUES (?, ?, ?, ?, ?) "
                "ON CONFLICT (job_id, key, step) DO UPDATE SET value = excluded.value, wall = excluded.wall")

    def integrity_problems(self, conn: Connection) -> list[str]:
        rows = [r[0] for r in conn.exec_driver_sql("PRAGMA quick_check(1)")]  # every page, ~10 ms per MB
        if rows == ["ok"]:
            return []
        first = (rows[0] if rows else "no answer").replace("*** in database main ***", "").strip()
        return [first.splitlines()[0] if first else "quick_check failed"]

    def is_damaged(self, orig: BaseException) -> bool:
        code = getattr(orig, "sqlite_errorcode", None)
        return code is not None and (code & 0xFF) in self._DAMAGED

    def file(self, eng: Engine) -> Path | None:
        db = eng.url.database
        if not db or db == ":memory:" or db.startswith("file:"):
            return None
        return Path(db).resolve()

    def where(self, eng: Engine) -> str:
        return str(Path(eng.url.database).resolve()) if eng.url.database else ":memory:"

    def settle(self, eng: Engine) -> None:
        raw = eng.raw_connection()
        try:
            raw.driver_connection.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        finally:
            raw.close()


def begin_immediate(dbapi_conn, deadline_s: float = 120.0) -> None:
    """BEGIN IMMEDIATE, retried with short random sleeps while another process holds the write lock.

    SQLite's own busy handler sleeps 1, 2, 5, 10, 15... ms between tries; with
    many processes and millisecond transactions those sleeps, not the work,
    would set the throughput.
    """
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA busy_timeout = 1")
    try:
        start = time.monotonic()
        pause = 0.0001
        while True:
            try:
                cur.execute("BEGIN IMMEDIATE")
                return
            except sqlite3.OperationalError as e:
                if "locked" not in str(e) and "busy" not in str(e):
                    raise
                if time.monotonic() - start > deadline_s:
                    raise
            time.sleep(random.uniform(0, pause))
            pause = min(pause * 2, 0.005)
    finally:
        cur.execute("PRAGMA busy_timeout = 60000")
        cur.close()


class PostgreSQL(Dialect):
    """PostgreSQL through psycopg 3: row locks for claims, advisory locks for schema creation and submits."""

    name = "postgresql"
    row_locks = True
    _LOCKS = {"schema": 7170, "submit": 7171}  # pg_advisory_xact_lock keys, one per kind of transaction
    _DAMAGED = {"XX001", "XX002"}  # data_corrupted, index_corrupted

    def engine_options(self) -> dict:
        return {"pool_pre_ping": True, "pool_size": 2, "max_overflow": 2}

    def serialise(self, conn: Connection, what: str) -> None:
        conn.execute(sa.text(f"SELECT pg_advisory_xact_lock({self._LOCKS[what]})"))

    def now_sql(self) -> sa.ColumnElement:
        return sa.literal_column("extract(epoch from clock_timestamp())::float8")

    def now(self, conn: Connection) -> float:
        return float(conn.execute(sa.text("SELECT extract(epoch from clock_timestamp())")).scalar_one())

    def upsert_metrics_sql(self) -> str:
        return ("INSERT INTO metrics (job_id, key, step, value, wall) VALUES (%s, %s, %s, %s, %s) "
                "ON CONFLICT (job_id, key, step) DO UPDATE SET value = excluded.value, wall = excluded.wall")

    def is_damaged(self, orig: BaseException) -> bool:
        return getattr(orig, "sqlstate", None) in self._DAMAGED or getattr(orig, "pgcode", None) in self._DAMAGED


DIALECTS: dict[str, Dialect] = {"sqlite": SQLite(), "postgresql": PostgreSQL()}
"""The supported backends by SQLAlchemy dialect name."""


def of(engine_or_conn) -> Dialect:
    """The :class:`Dialect` of an engine or connection (or of a SQLAlchemy dialect name)."""
    name = engine_or_conn if isinstance(engine_or_conn, str) else engine_or_conn.dialect.name
    try:
        return DIALECTS[name]
    except KeyError:
        raise ValueError(f"unsupported database backend {name!r} (supported: {', '.join(DIALECTS)})") from None
