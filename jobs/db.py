"""The results database: URL resolution, engine set-up, the tables and the schema version.

SQLite (the default, ``sqlite:///results.db``) or PostgreSQL; what differs between them (engine hooks,
locks, the clock, upserts, integrity checks) lives in :mod:`jobs.dialect`. Lease times come from the
database's clock on both.
"""
from __future__ import annotations

import os
import sqlite3
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

from . import dialect

DEFAULT_URL = "sqlite:///results.db"
STATUSES = ("queued", "running", "done", "failed", "cancelled")

metadata = sa.MetaData()

jobs = sa.Table(
    "jobs",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("grid", sa.String(200), nullable=False, index=True),
    sa.Column("experiment", sa.String(200), nullable=False),
    sa.Column("config", sa.JSON, nullable=False),
    sa.Column("config_hash", sa.String(64), nullable=False, unique=True),
    sa.Column("status", sa.String(16), nullable=False, default="queued"),
    sa.Column("priority", sa.Integer, nullable=False, default=0),
    sa.Column("attempt", sa.Integer, nullable=False, default=0),
    sa.Column("max_attempts", sa.Integer, nullable=False, default=3),
    sa.Column("worker", sa.String(200)),
    sa.Column("device", sa.String(64)),
    sa.Column("lease_until", sa.Float),  # epoch seconds, database clock
    sa.Column("created", sa.Float),
    sa.Column("started", sa.Float),
    sa.Column("finished", sa.Float),
    sa.Column("heartbeat", sa.Float),
    sa.Column("step", sa.Integer),  # progress: last logged step
    sa.Column("total_steps", sa.Integer),
    sa.Column("error", sa.Text),  # traceback of the last failure
    sa.Column("summary", sa.JSON),
    sa.Column("needs", sa.JSON),  # {param: {"grid":..., "job": id, "artefact": name}} resolved at submit
    sa.Column("provenance", sa.JSON),  # what reproduces the last attempt: versions, commit, threads, device, CPU
    sa.Column("restart", sa.Boolean, default=False),  # re-queued after it finished: ignore its checkpoint
)
# Claims scan queued jobs in (priority desc, id) order straight off this index.
sa.Index("ix_jobs_claim", jobs.c.status, jobs.c.priority.desc(), jobs.c.id)

metrics = sa.Table(
    "metrics",
    metadata,
    sa.Column("job_id", sa.Integer, sa.ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True),
    sa.Column("key", sa.String(200), primary_key=True),
    sa.Column("step", sa.Integer, primary_key=True),
    sa.Column("value", sa.Float),
    sa.Column("wall", sa.Float),
)

# one row per worker slot (a process of jobs.worker that claims and runs jobs; ``id`` = host:pid, the
# value a running job's ``worker`` column holds); called "workers" before schema version 3
slots = sa.Table(
    "slots",
    metadata,
    sa.Column("id", sa.String(200), primary_key=True),
    sa.Column("host", sa.String(200)),
    sa.Column("pid", sa.Integer),
    sa.Column("device", sa.String(64)),
    sa.Column("started", sa.Float),
    sa.Column("last_seen", sa.Float),
)

job_deps = sa.Table(
    "job_deps",
    metadata,
    sa.Column("job_id", sa.Integer, sa.ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True),
    sa.Column("name", sa.String(200), primary_key=True),
    sa.Column("dep_id", sa.Integer, sa.ForeignKey("jobs.id"), nullable=False, index=True),
)

artefacts = sa.Table(
    "artefacts",
    metadata,
    sa.Column("job_id", sa.Integer, sa.ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True),
    sa.Column("name", sa.String(200), primary_key=True),
    sa.Column("path", sa.Text, nullable=False),
)

# one row, ("db_id", a random hex id): names this database's run directories, so that two databases
# used from one directory (results.db, paper.db) never share job 1's checkpoints
meta = sa.Table(
    "meta",
    metadata,
    sa.Column("key", sa.String(50), primary_key=True),
    sa.Column("value", sa.Text, nullable=False),
)

job_logs = sa.Table(
    "job_logs",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("job_id", sa.Integer, sa.ForeignKey("jobs.id", ondelete="CASCADE"), nullable=False, index=True),
    sa.Column("attempt", sa.Integer, nullable=False),
    sa.Column("text", sa.Text, nullable=False),
    sa.Column("wall", sa.Float),
)


class DatabaseError(RuntimeError):
    """The database cannot be opened, reached or written; the message says which and why."""


class NoDatabase(DatabaseError):
    """A reader was pointed at a database that does not exist (readers never create one)."""


class BadDatabaseURL(DatabaseError):
    """The URL cannot name a database: malformed, or a backend without an installed driver."""


class NewerDatabase(DatabaseError):
    """The database was written by a newer rpp (its schema version is above this one's)."""


SCHEMA_VERSION = 3
"""The schema this code writes, stored in ``meta`` as ``schema_version``. 1: before it was stored (the
columns added since are added by :func:`_add_missing_columns`); 3: the slots' table is ``slots`` (it was
``workers``). A writer upgrades an older database on open (:func:`_migrate`); every command refuses a
newer one with one line, before writing anything."""


def _check_version(conn: Connection, where: str) -> int | None:
    """The stored schema version (None: not stored yet); NewerDatabase if this code is too old for it."""
    if not sa.inspect(conn).has_table("meta"):
        return None
    value = conn.execute(sa.select(meta.c.value).where(meta.c.key == "schema_version")).scalar()
    if value is not None and int(value) > SCHEMA_VERSION:
        raise NewerDatabase(f"the database {where} has schema version {value}, newer than this rpp's "
                            f"{SCHEMA_VERSION}: upgrade rpp to use it (nothing was changed)")
    return None if value is None else int(value)


class DamagedDatabase(DatabaseError):
    """The database's own files are damaged (SQLite "malformed", PostgreSQL "data corrupted"): no
    count or result read from it can be trusted, and writing on would bury the damage."""


def is_damaged(e: BaseException) -> bool:
    """Whether ``e`` (a DB-API or SQLAlchemy error) says the database files are damaged."""
    orig = getattr(e, "orig", None) or e
    return any(d.is_damaged(orig) for d in dialect.DIALECTS.values())


def damaged_message(where: str, e: BaseException | str) -> str:
    detail = e if isinstance(e, str) else _first_line(e)
    hint = (f"; recover what is readable with: sqlite3 {where} .recover | sqlite3 recovered.db"
            if where.endswith(".db") or "/" in where else "")
    return f"the database {where} is damaged ({detail[:160]}){hint}"


def check_integrity(eng: Engine) -> None:
    """:class:`DamagedDatabase` unless SQLite's ``PRAGMA quick_check`` passes (a scan of every page,
    about 10 ms per MB; nothing to do on PostgreSQL, which checks its pages as it reads them)."""
    where = _where(eng)
    try:
        with eng.connect() as conn:
            problems = dialect.of(eng).integrity_problems(conn)
    except sa.exc.DBAPIError as e:
        if is_damaged(e):
            raise DamagedDatabase(damaged_message(where, e)) from None
        raise
    if problems:
        raise DamagedDatabase(damaged_message(where, problems[0]))


def _parse(url: str) -> sa.engine.URL:
    try:
        u = sa.engine.make_url(url)
        u.port  # noqa: B018 - parsing is lazy for some parts: a bad port fails here
    except (sa.exc.ArgumentError, ValueError) as e:
        raise BadDatabaseURL(f"invalid database URL {_redact(url)!r}: {str(e).splitlines()[0][:120]}") from None
    if u.get_backend_name() == "postgresql" and u.drivername == "postgresql":
        u = u.set(drivername="postgresql+psycopg")
    return u


def sqlite_file(url: str | None) -> Path | None:
    """The file an SQLite ``url`` (resolved as :func:`resolve_url` does) names; None for other backends and
    in-memory databases. BadDatabaseURL if ``url`` does not parse."""
    u = _parse(resolve_url(url))
    if u.get_backend_name() != "sqlite" or not u.database or u.database == ":memory:":
        return None
    return Path(u.database)


def _create_engine(url: str | sa.engine.URL, **kw) -> Engine:
    try:
        return sa.create_engine(url, **kw)
    except (ImportError, sa.exc.NoSuchModuleError, sa.exc.ArgumentError, ValueError) as e:
        raise BadDatabaseURL(f"cannot use database URL {_redact(str(url))!r}: "
                             f"{str(e).splitlines()[0][:160]} (SQLite and PostgreSQL are supported)") from None


def _redact(url: str) -> str:
    try:
        return sa.engine.make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001 - unparsable: hide anything between :// and @
        head, sep, tail = url.partition("://")
        return head + sep + ("***@" + tail.rsplit("@", 1)[1] if "@" in tail else tail)


def resolve_url(url: str | None = None) -> str:
    """``--db`` if given, else ``$JOBS_DB``, else ``sqlite:///results.db``; bare paths become SQLite URLs."""
    url = url or os.environ.get("JOBS_DB") or DEFAULT_URL
    if "://" not in url:
        url = f"sqlite:///{url}"
    return url


_ENGINES: dict[str, Engine] = {}


def engine(url: str | None = None, *, create: bool = True, readers_ok: bool = False,
           must_exist: bool = False) -> Engine:
    """A cached engine for ``url`` with the schema created (``create``) and checked reachable.

    ``must_exist``: NoDatabase unless ``url`` names an existing results database (for commands that act
    on jobs already there: a mistyped path must not leave a new empty database behind).

    ``readers_ok``: for commands that only read (status, logs, results). An SQLite file that cannot
    be opened for writing (a read-only or immutable directory, a copied results.db) is then opened
    read-only; when SQLite cannot keep its WAL index there either, and no write-ahead log is left
    beside the file (so the file alone is the whole database), as an immutable file.
    """
    url = resolve_url(url)
    key = f"{os.getpid()}:{url}"
    if key in _ENGINES:
        return _ENGINES[key]
    if readers_ok or must_exist:
        _exists_or_raise(url)
    try:
        eng = _engine(url, key, create, stamp=not readers_ok)
        if readers_ok:
            _checked(eng, key)
        return eng
    except (DamagedDatabase, NewerDatabase):
        raise
    except DatabaseError:
        if not readers_ok:
            raise
        sa_url = sa.engine.make_url(url)
        db = sa_url.database if sa_url.get_backend_name() == "sqlite" else None
        if not db or db == ":memory:" or not Path(db).is_file():
            raise
        for flags in ("mode=ro", "immutable=1"):
            if flags == "immutable=1" and Path(f"{db}-wal").exists() and Path(f"{db}-wal").stat().st_size:
                break  # the log holds part of the database: the file alone would be out of date
            eng = sa.create_engine(f"sqlite:///file:{Path(db).resolve()}?{flags}&uri=true",
                                   **dialect.SQLite().engine_options())
            dialect.of(eng).configure(eng, read_only=True)
            try:
                with read(eng) as conn:
                    conn.execute(sa.text("SELECT count(*) FROM jobs"))
            except (sa.exc.SQLAlchemyError, sqlite3.Error):  # raw errors can come out of the BEGIN hook
                eng.dispose()
                continue
            _ENGINES[key] = eng
            _checked(eng, key)
            return eng
        raise


def _checked(eng: Engine, key: str) -> None:
    """A reader's engine is only handed out over a database whose pages are sound and whose schema
    this code knows."""
    try:
        check_integrity(eng)
        with read(eng) as conn:
            _check_version(conn, _where(eng))
    except (DamagedDatabase, NewerDatabase):
        _ENGINES.pop(key, None)
        eng.dispose()
        raise


def _exists_or_raise(url: str) -> None:
    """NoDatabase unless ``url`` names an existing results database (a typo must not look like "no jobs")."""
    sa_url = _parse(url)
    if sa_url.get_backend_name() == "sqlite":
        db = sa_url.database
        if db and db != ":memory:" and not Path(db).is_file():
            raise NoDatabase(f"no database at {Path(db).resolve()}")
        return
    eng = _create_engine(sa_url, poolclass=sa.pool.NullPool)
    try:
        with eng.connect() as conn:
            has = sa.inspect(conn).has_table("jobs")
    except sa.exc.SQLAlchemyError as e:
        raise DatabaseError(f"cannot use database {_safe(url)}: {_first_line(e)}") from None
    finally:
        eng.dispose()
    if not has:
        raise NoDatabase(f"no results database at {_safe(url)} (it has no jobs table; jobs.submit creates one)")


def _engine(url: str, key: str, create: bool, stamp: bool = True) -> Engine:
    sa_url = _parse(url)
    if sa_url.get_backend_name() == "sqlite":
        db = sa_url.database
        if db and db != ":memory:" and not Path(db).parent.exists():
            raise DatabaseError(f"cannot open database {url!r}: directory {str(Path(db).parent)!r} does not exist")
    backend = dialect.DIALECTS.get(sa_url.get_backend_name())
    if backend is None:
        raise BadDatabaseURL(f"cannot use database URL {_redact(url)!r}: backend {sa_url.get_backend_name()!r} "
                             f"is not supported (supported: {', '.join(dialect.DIALECTS)})")
    eng = _create_engine(sa_url, **backend.engine_options())
    dialect.of(eng).configure(eng)
    try:
        if create:
            with transaction(eng) as conn:
                dialect.of(conn).serialise(conn, "schema")  # concurrent workers must not race on CREATE TABLE
                version = _check_version(conn, _where(eng))
                if stamp:
                    _migrate(conn)
                metadata.create_all(conn)
                _add_missing_columns(conn)
                if conn.execute(sa.select(meta.c.value).where(meta.c.key == "db_id")).scalar() is None:
                    conn.execute(meta.insert().values(key="db_id", value=uuid.uuid4().hex))
                if version is None and stamp:  # readers leave the file as it is
                    conn.execute(meta.insert().values(key="schema_version", value=str(SCHEMA_VERSION)))
                elif version is not None and version < SCHEMA_VERSION and stamp:
                    conn.execute(meta.update().where(meta.c.key == "schema_version")
                                 .values(value=str(SCHEMA_VERSION)))
        else:
            with eng.connect() as conn:
                conn.execute(sa.text("SELECT 1"))
                _check_version(conn, _where(eng))
    except NewerDatabase:
        eng.dispose()
        raise
    except sa.exc.SQLAlchemyError as e:
        if is_damaged(e):
            raise DamagedDatabase(damaged_message(_where(eng), e)) from None
        raise DatabaseError(f"cannot use database {_safe(url)}: {_first_line(e)}") from None
    _ENGINES[key] = eng
    return eng


def _migrate(conn: Connection) -> None:
    """Bring an older schema up to this one, inside the opening writer's transaction (all or nothing)."""
    insp = sa.inspect(conn)
    if insp.has_table("workers"):  # 2 -> 3: the slots' table was "workers"
        if not insp.has_table("slots"):
            conn.execute(sa.text("ALTER TABLE workers RENAME TO slots"))
        else:  # a reader of this rpp already created an empty "slots" beside it
            cols = "id, host, pid, device, started, last_seen"
            conn.execute(sa.text(f"INSERT INTO slots ({cols}) SELECT {cols} FROM workers "
                                 "WHERE id NOT IN (SELECT id FROM slots)"))
            conn.execute(sa.text("DROP TABLE workers"))


def _add_missing_columns(conn: Connection) -> None:
    """Columns added to the schema after a database was created (create_all only makes missing tables)."""
    have = {c["name"] for c in sa.inspect(conn).get_columns("jobs")}
    for col in jobs.columns:
        if col.name not in have:
            kind = col.type.compile(dialect=conn.dialect)
            conn.execute(sa.text(f'ALTER TABLE jobs ADD COLUMN "{col.name}" {kind}'))


def database_id(eng: Engine) -> str:
    """This database's id (created with its schema; a random hex string, stable for its lifetime)."""
    with read(eng) as conn:
        value = conn.execute(sa.select(meta.c.value).where(meta.c.key == "db_id")).scalar()
    if value is None:
        raise DatabaseError("the database has no id: open it once with a writer (jobs.submit or jobs.worker)")
    return value


def _where(eng: Engine) -> str:
    """The SQLite file's path, or the server URL without its password."""
    return dialect.of(eng).where(eng)


def _safe(url: str) -> str:
    return repr(sa.engine.make_url(url).render_as_string(hide_password=True))


def _first_line(e: BaseException) -> str:
    orig = getattr(e, "orig", None) or e
    text = str(orig).strip().splitlines()
    return text[0] if text else type(orig).__name__


@contextmanager
def transaction(eng: Engine) -> Iterator[Connection]:
    """A write transaction (``BEGIN IMMEDIATE`` on SQLite), committed on success."""
    with eng.begin() as conn:
        yield conn


@contextmanager
def read(eng: Engine) -> Iterator[Connection]:
    """A read-only transaction (never blocks writers on SQLite's WAL)."""
    with eng.connect().execution_options(readonly=True) as conn:
        with conn.begin():
            yield conn


def now_sql(dialect_name: str) -> sa.ColumnElement:
    """SQL expression for the database clock in epoch seconds."""
    return dialect.of(dialect_name).now_sql()


def now(conn: Connection) -> float:
    """The database server's clock, in epoch seconds (leases never compare two machines' clocks)."""
    return dialect.of(conn).now(conn)
