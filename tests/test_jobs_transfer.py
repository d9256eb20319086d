"""jobs.export / jobs.import: runs move between real databases (SQLite and PostgreSQL) without loss."""
from __future__ import annotations

import gzip
import json
import os
import subprocess
import sys

import pandas as pd
import pytest

from jobs import results
from jobs_fixtures import REPO, JobsHarness, assert_one_clean_line, forget_engines


def _frames(url):
    j = results.jobs(url).drop(columns=["job_id"]).sort_values(["grid", "seed", "steps"])
    m = results.metrics(url).drop(columns=["job_id"]).sort_values(["grid", "seed", "steps", "key", "step"])
    return j.reset_index(drop=True), m.reset_index(drop=True)


@pytest.fixture
def source(tmp_path):
    """An SQLite database with a finished grid (one job failed, one with an artefact and a needer)."""
    h = JobsHarness(f"sqlite:///{tmp_path / 'src.db'}", tmp_path)
    try:
        h.submit(h.grid("prod", seeds=2, grid={"steps": [3, 5]}, config={"artefact": True},
                        overrides=[{"match": {"steps": 5, "seed": 1}, "set": {"fail_at_step": 2}}], max_attempts=1))
        h.submit(h.grid("cons", seeds=[0], config={"steps": 2},
                        needs={"input": {"grid": "prod", "artefact": "selftest_output", "match": ["seed"],
                                         "where": {"steps": 3}}}))
        h.run_workers()
        yield h
    finally:
        h.close()
        forget_engines(h.url)


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", *args], env={**os.environ, "PYTHONPATH": str(REPO)}, cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_round_trip_sqlite_postgres_sqlite(source, db_url, tmp_path):
    """SQLite -> (SQLite or PostgreSQL) -> SQLite: identical job and metric frames, needs relinked."""
    f1, f2 = tmp_path / "a.jsonl.gz", tmp_path / "b.jsonl.gz"
    back = f"sqlite:///{tmp_path / 'back.db'}"
    for args in (("jobs.export", "--db", source.url, "-o", f1), ("jobs.import", f1, "--db", db_url),
                 ("jobs.export", "--db", db_url, "-o", f2), ("jobs.import", f2, "--db", back)):
        r = _cli(*map(str, args), cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    for url in (db_url, back):
        forget_engines(url)
    j0, m0 = _frames(source.url)
    for url in (db_url, back):
        j, m = _frames(url)
        pd.testing.assert_frame_equal(j, j0)
        pd.testing.assert_frame_equal(m, m0)
    assert (j0.status == "failed").sum() == 1 and j0.provenance.map(lambda p: p["threads"] >= 1).all()
    # the consumer's needs point at the target's own copy of its producer
    h = JobsHarness(back, tmp_path)
    (cons,) = h.jobs("cons")
    producer = h.job(cons["needs"]["input"]["job"])
    assert producer["grid"] == "prod" and producer["config"]["seed"] == 0 and producer["config"]["steps"] == 3
    assert h.rows("SELECT dep_id FROM job_deps WHERE job_id = :j", j=cons["id"]) == [{"dep_id": producer["id"]}]
    assert h.rows("SELECT count(*) AS n FROM artefacts")[0]["n"] == 3  # manifests of the 3 finished producers
    assert len(h.logs(cons["id"])) == len(source.logs(source.jobs("cons")[0]["id"]))


def test_import_twice_changes_nothing(source, tmp_path):
    target = f"sqlite:///{tmp_path / 't.db'}"
    r1 = _cli("jobs.import", str(tmp_path / "src.db"), "--db", target, cwd=tmp_path)
    assert r1.returncode == 0 and "5 jobs added" in r1.stdout, r1.stdout + r1.stderr
    j1, m1 = _frames(target)
    r2 = _cli("jobs.import", str(tmp_path / "src.db"), "--db", target, cwd=tmp_path)
    assert r2.returncode == 0 and "0 jobs added, 0 replaced, 5 unchanged" in r2.stdout
    forget_engines(target)
    j2, m2 = _frames(target)
    pd.testing.assert_frame_equal(j1, j2)
    pd.testing.assert_frame_equal(m1, m2)


def test_conflict_is_reported_and_writes_nothing(source, tmp_path):
    """The same job finished elsewhere with another result: one line, exit 2, nothing written."""
    other = JobsHarness(f"sqlite:///{tmp_path / 'other.db'}", tmp_path / "o")
    (tmp_path / "o").mkdir()
    try:
        other.submit(other.grid("prod", seeds=2, grid={"steps": [3, 5]}, config={"artefact": True},
                                overrides=[{"match": {"steps": 5, "seed": 1}, "set": {"fail_at_step": 2}}],
                                max_attempts=1))
        other.run_workers()
    finally:
        other.close()
    # selftest's summary holds the worker's pid: every finished job of the other run differs
    before = _frames(source.url)
    r = _cli("jobs.import", str(tmp_path / "other.db"), "--db", source.url, cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert sum(ln.startswith("conflict: job ") for ln in lines) == 3 and "summary.pid" in lines[0]
    assert "nothing was written" in lines[-1]
    forget_engines(source.url)
    after = _frames(source.url)
    pd.testing.assert_frame_equal(before[0], after[0])
    r = _cli("jobs.import", str(tmp_path / "other.db"), "--db", source.url, "--keep", "theirs", cwd=tmp_path)
    assert r.returncode == 0 and "3 replaced" in r.stdout, r.stdout + r.stderr
    forget_engines(source.url)
    assert set(results.jobs(source.url, "prod")["summary.pid"].dropna()) == \
        set(results.jobs(other.url, "prod")["summary.pid"].dropna())


@pytest.mark.parametrize("damage", ["truncated", "flipped", "counts", "garbage", "empty"])
def test_damaged_export_is_one_line_and_changes_nothing(source, tmp_path, damage):
    f = tmp_path / "x.jsonl.gz"
    assert _cli("jobs.export", "--db", source.url, "-o", str(f), cwd=tmp_path).returncode == 0
    data = f.read_bytes()
    if damage == "truncated":
        f.write_bytes(data[: len(data) // 2])
    elif damage == "flipped":
        f.write_bytes(data[:40] + bytes([data[40] ^ 0xFF]) + data[41:])
    elif damage == "counts":  # a valid gzip whose last job line was dropped
        lines = gzip.decompress(data).decode().splitlines(keepends=True)
        f.write_bytes(gzip.compress("".join(lines[:-2] + lines[-1:]).encode()))
    elif damage == "garbage":
        f.write_bytes(b"not an export\n")
    else:
        f.write_bytes(b"")
    target = tmp_path / "t.db"
    r = _cli("jobs.import", str(f), "--db", f"sqlite:///{target}", cwd=tmp_path)
    assert r.returncode == 2
    assert_one_clean_line(r.stderr, str(f))
    assert not target.exists()  # checked whole before the database was even opened


def test_thinned_export_keeps_first_and_last(tmp_path):
    h = JobsHarness(f"sqlite:///{tmp_path / 's.db'}", tmp_path)
    try:
        h.submit(h.grid("long", seeds=1, config={"steps": 50}))
        h.run_workers()
    finally:
        h.close()
    f = tmp_path / "thin.jsonl.gz"
    r = _cli("jobs.export", "--db", h.url, "--thin", "10", "-o", str(f), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (job,) = [json.loads(ln) for ln in gzip.decompress(f.read_bytes()).decode().splitlines()[1:-1]]
    steps = sorted({s for k, s, _, _ in job["metrics"] if k == "y"})
    assert len(steps) == 10 and steps[0] == 0 and steps[-1] == 49
    assert all(v == s * s for k, s, v, _ in job["metrics"] if k == "y")


def test_export_refuses_what_it_cannot_write_and_writes_nothing_for_no_jobs(source, tmp_path):
    """No matching jobs is an error (not an empty file that looks like a result); an -o that is a
    directory or lies in a missing one is a usage error; nothing is written in any case."""
    out = tmp_path / "out"
    out.mkdir()
    for args, code, needle in ((["--grid", "nosuch", "-o", str(out / "x.jsonl.gz")], 1, "no done or failed jobs"),
                               (["-o", str(out / "nodir" / "x.jsonl.gz")], 2, "does not exist"),
                               (["-o", str(out)], 2, "is a directory")):
        r = _cli("jobs.export", "--db", source.url, *args, cwd=tmp_path)
        assert r.returncode == code, r.stderr
        assert needle in r.stderr.strip().splitlines()[-1] and "Traceback" not in r.stderr
        assert list(out.iterdir()) == []
