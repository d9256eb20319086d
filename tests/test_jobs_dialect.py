"""The storage boundary: every backend difference lives in jobs.dialect, and each backend answers the
same questions (the queue's own tests run over both through the db_url fixture)."""
import ast
from pathlib import Path

import pytest
import sqlalchemy as sa

from jobs import dialect
from jobs.db import BadDatabaseURL, engine, now, read, transaction
from jobs_fixtures import forget_engines

ROOT = Path(__file__).resolve().parents[1]
BACKEND_WORDS = ("PRAGMA", "julianday", "clock_timestamp", "pg_advisory", "sqlite_errorcode", "sqlstate",
                 "BEGIN IMMEDIATE", "wal_checkpoint", "ON CONFLICT")


def _code_strings(path: Path) -> list[str]:
    """String constants and attribute names in a module's code (not its docstrings or comments)."""
    tree = ast.parse(path.read_text())
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef))
            and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    out = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs:
            out.append(n.value)
        elif isinstance(n, ast.Attribute):
            out.append(n.attr)
    return out


def test_backend_specific_sql_lives_in_the_dialect_module():
    for path in sorted((ROOT / "jobs").glob("*.py")):
        if path.name == "dialect.py":
            continue
        found = [w for s in _code_strings(path) for w in BACKEND_WORDS if w in s]
        assert not found, f"{path.name} has backend-specific code {found}: move it into jobs/dialect.py"
        assert "pg_advisory_xact_lock" not in path.read_text()


@pytest.mark.parametrize("d", list(dialect.DIALECTS.values()), ids=list(dialect.DIALECTS))
def test_every_dialect_implements_the_interface(d):
    assert d.name in dialect.DIALECTS and dialect.of(d.name) is d
    assert isinstance(d.now_sql(), sa.ColumnElement)
    sql = d.upsert_metrics_sql()
    assert sql.startswith("INSERT INTO metrics") and "job_id, key, step" in sql
    assert isinstance(d.engine_options(), dict)
    assert d.is_damaged(ValueError("not a driver error")) is False


def test_each_backend_clock_and_serialise(db_url):
    eng = engine(db_url)
    d = dialect.of(eng)
    with transaction(eng) as conn:
        d.serialise(conn, "submit")
        d.serialise(conn, "schema")
        t = now(conn)
    with read(eng) as conn:
        assert abs(now(conn) - t) < 60
        assert d.integrity_problems(conn) == []
    assert d.where(eng) and (d.file(eng) is not None) == (d.name == "sqlite")
    forget_engines(db_url)


def test_unsupported_backend_is_one_line():
    with pytest.raises(ValueError, match="unsupported database backend 'mysql'"):
        dialect.of("mysql")
    with pytest.raises(BadDatabaseURL, match="not supported|cannot use"):
        engine("mysql://user@localhost/x")
