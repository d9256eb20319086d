"""Hostile or mistaken input and operator errors (issue: jobs under faults and hostile input): real
processes and real databases."""
from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
import sqlalchemy as sa

from jobs_fixtures import JobsHarness, assert_one_clean_line, assert_selftest_metrics, forget_engines


@pytest.mark.parametrize("module", ["jobs.status", "jobs.logs", "jobs.export", "analysis.figures", "analysis.rl"])
def test_readers_never_create_a_database(tmp_path, module):
    h = JobsHarness(f"sqlite:///{tmp_path / 'typo.db'}", tmp_path)
    args = {"jobs.logs": ["1"], "jobs.export": ["-o", str(tmp_path / "x.jsonl.gz")],
            "analysis.figures": ["--grid", "g"], "analysis.rl": ["--out", str(tmp_path / "f")]}.get(module, [])
    r = h.cli(module, *args)
    assert r.returncode == 2, r.stdout + r.stderr
    assert_one_clean_line(r.stderr, f"no database at {tmp_path / 'typo.db'}")
    assert not (tmp_path / "typo.db").exists() and not list(tmp_path.glob("typo.db*"))


def test_experiment_names_cannot_import_modules(tmp_path):
    h = JobsHarness(f"sqlite:///{tmp_path / 'r.db'}", tmp_path)
    r = h.cli("jobs.submit", h.grid("zen", experiment="this:s"))
    assert r.returncode == 2
    assert "Zen of Python" not in r.stdout + r.stderr and "Beautiful is better" not in r.stdout
    assert_one_clean_line(r.stderr, "unknown experiment 'this:s'")


def test_a_job_from_newer_code_fails_clearly_instead_of_running_without_its_settings(tmp_path):
    """A worker started before a parameter was added would run a job that sets it as if it did not
    (its code never reads the key): it fails the job with one line naming the key and the fix."""
    h = JobsHarness(f"sqlite:///{tmp_path / 'r.db'}", tmp_path)
    try:
        h.submit(h.grid("g", seeds=2, config={"steps": 3}))
        with h.eng.begin() as conn:  # as if a newer rpp, with a parameter this one lacks, had submitted it
            conn.execute(sa.text("UPDATE jobs SET config = json_set(config, '$.frobnicate', 1) WHERE id = 1"))
        out = h.run_workers()
        first, second = h.job(1), h.job(2)
        assert first["status"] == "failed" and second["status"] == "done", out
        assert "has no parameter 'frobnicate'" in first["error"] and "newer code" in first["error"]
        assert "restart the workers" in first["error"] and "\n" not in first["error"]
        assert h.metric_count(1) == 0  # it never ran
    finally:
        h.close()
        forget_engines(h.url)


def test_a_job_from_older_code_runs_with_the_later_parameters_at_their_defaults(tmp_path):
    """A job queued before a parameter was added (``Param.since``: selftest's ``checkpoint_bytes``) has no
    such key in its stored config: a newer worker runs it with the default, the behaviour it was submitted
    under, instead of failing every attempt on the missing key."""
    h = JobsHarness(f"sqlite:///{tmp_path / 'r.db'}", tmp_path)
    try:
        h.submit(h.grid("g", seeds=1, config={"steps": 6, "checkpoint_every": 2}))
        with h.eng.begin() as conn:  # as an rpp from before checkpoint_bytes submitted it
            conn.execute(sa.text("UPDATE jobs SET config = json_remove(config, '$.checkpoint_bytes')"))
        assert "checkpoint_bytes" not in h.job(1)["config"]
        out = h.run_workers()
        job = h.job(1)
        assert job["status"] == "done" and job["attempt"] == 1, (job["error"], out)
        assert "checkpoint_bytes" not in job["config"]  # the stored config (and its hash) left as submitted
        assert_selftest_metrics(h, 1, 6)
    finally:
        h.close()
        forget_engines(h.url)


def test_cuda_devices_missing_are_refused_at_start(tmp_path):
    h = JobsHarness(f"sqlite:///{tmp_path / 'r.db'}", tmp_path)
    h.submit(h.grid("g", seeds=1))
    r = h.cli("jobs.worker", "--devices", "cuda:7", "--until-empty", env={"CUDA_VISIBLE_DEVICES": "0"})
    assert r.returncode == 2
    assert "no cuda:7 on this machine" in r.stderr and "Traceback" not in r.stderr
    assert h.jobs()[0]["attempt"] == 0  # no job burned an attempt


@pytest.mark.postgres
def test_database_password_is_not_in_any_process_list(db_url, tmp_path):
    if db_url.startswith("sqlite"):
        pytest.skip("a password needs a server database")
    import sys
    import uuid

    from jobs_fixtures import Proc

    secret = "s3cret-" + uuid.uuid4().hex[:8]  # trust auth accepts any password
    url = sa.engine.make_url(db_url).set(password=secret).render_as_string(hide_password=False)
    h = JobsHarness(url, tmp_path)
    try:
        h.submit(h.grid("g", seeds=1, config={"steps": 40, "sleep_s": 0.05}))
        # the user gives the URL through JOBS_DB (h.env); nothing may put it on a command line
        p = Proc([sys.executable, "-m", "jobs.worker", "--devices", "cpu", "--lease", "2", "--poll", "0.1",
                  "--runs-dir", str(h.runs)], h.env, tmp_path, tmp_path / "w.out")
        h.procs.append(p)
        h.wait_status(1, "running", timeout=60)
        time.sleep(0.5)
        seen = []
        for pid in os.listdir("/proc"):
            if pid.isdigit():
                try:
                    seen.append(Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace"))
                except OSError:
                    pass
        assert not [c for c in seen if secret in c], "the password is in a process's argv"
        assert any("jobs.slot" in c for c in seen)  # the slots were running when we looked
        h.wait_status(1, "done", timeout=60)
    finally:
        h.close()
        forget_engines(url)


BOMB = ("name: bomb\nexperiment: selftest\nconfig:\n  input: &a [x,x,x,x,x,x,x,x,x]\n"
        + "".join(f"  l{i}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 9)}]\n" for i in range(7)))


@pytest.mark.parametrize("case", ["alias_bomb", "huge_grid", "huge_seeds", "huge_int", "huge_priority",
                                  "huge_attempts", "long_value"])
def test_bounded_input_is_one_line_fast(tmp_path, case):
    h = JobsHarness(f"sqlite:///{tmp_path / 'r.db'}", tmp_path)
    if case == "alias_bomb":
        path = tmp_path / "bomb.yaml"
        path.write_text(BOMB)
        want = "expands to more than 100000 values"
    elif case == "huge_grid":
        path = h.grid("big", grid={"steps": list(range(1000)), "sleep_s": [0.0] * 1000}, seeds=1000)
        want = "1000000000 points"
    elif case == "huge_seeds":
        path = h.grid("s", seeds=100000000000)
        want = "more than 100000 jobs"
    elif case == "huge_int":
        path = h.grid("i", config={"steps": 10**23})
        want = "does not fit a 64-bit integer"
    elif case == "huge_priority":
        path = h.grid("p", priority=10**12)
        want = "priority: must fit a 32-bit integer"
    elif case == "huge_attempts":
        path = h.grid("m", max_attempts=10**12)
        want = "max_attempts: must be between 1 and 1000"
    else:
        path = h.grid("v", config={"steps": "x" * 10**6})
        want = "expected int"
    t0 = time.monotonic()
    r = h.cli("jobs.submit", path, timeout=60)
    assert time.monotonic() - t0 < 30
    assert r.returncode == 2, r.stdout + r.stderr[:2000]
    assert_one_clean_line(r.stderr, want)
    assert len(r.stderr) < 1000
    assert not (tmp_path / "r.db").exists()  # nothing written


@pytest.mark.parametrize("url", ["postgresql://u:pw@127.0.0.1:notaport/x", "postgresql://u@[::1:5432/x",
                                 "mysql://u@localhost/x", "nosuch://x"])
@pytest.mark.parametrize("module", ["jobs.status", "jobs.submit"])
def test_bad_database_urls_are_one_line(tmp_path, url, module):
    h = JobsHarness(url, tmp_path)
    args = [h.grid("g")] if module == "jobs.submit" else []
    r = h.cli(module, *args)
    assert r.returncode == 2
    assert_one_clean_line(r.stderr, "database URL")
    assert "pw" not in r.stderr


def test_figures_stay_inside_out(tmp_path):
    from analysis.figures import safe_name

    for name in ("../../../x", "/etc/passwd", "..", "a/b", "ok-name_1.0"):
        p = (tmp_path / "out" / safe_name(name)).resolve()
        assert p.parent == (tmp_path / "out").resolve() and p.name not in ("", ".", "..")
    assert safe_name("ok-name_1.0") == "ok-name_1.0"


def test_deleted_sqlite_file_stops_the_workers_and_says_where_results_are(tmp_path):
    """Deleting results.db under running workers: they used to finish every job into the unlinked
    file and exit 0. Now they stop claiming, say so (and where the running jobs' output and
    checkpoints are), exit non-zero, and recreate nothing at the path."""
    db = tmp_path / "results.db"
    h = JobsHarness(f"sqlite:///{db}", tmp_path)
    try:
        h.submit(h.grid("g", seeds=4, config={"steps": 200, "sleep_s": 0.02, "checkpoint_every": 5}))
        w = h.start("--workers", "2")
        h.wait_step(1, 20, timeout=60)
        for f in tmp_path.glob("results.db*"):
            f.unlink()
        rc = w.wait(60)
        out = w.output()
        assert rc != 0, out
        assert "was deleted or replaced under this worker" in out
        assert "not recorded" in out and "checkpoint in" in out
        assert "; restarting it" not in out and "not restarting it" in out
        assert not db.exists()  # nothing recreated a fresh, empty database at the path
    finally:
        h.close()
        forget_engines(h.url)


@pytest.fixture
def small_disk(tmp_path):
    """A 3 MiB tmpfs (root only; skipped where mounting is not allowed), grown on request."""
    import subprocess

    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield mnt, lambda size: subprocess.run(["mount", "-o", f"remount,size={size}", str(mnt)], check=True)
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_full_disk_under_the_database_loses_nothing_and_costs_no_attempt(tmp_path, small_disk):
    """The database's disk fills up mid-job: the job's metric rows wait in memory, its result waits
    for the disk (one line says so), and once there is space again everything is written, on the
    first attempt, with every metric row."""
    mnt, grow = small_disk
    h = JobsHarness(f"sqlite:///{mnt / 'results.db'}", tmp_path)
    try:
        h.submit(h.grid("big", seeds=1, config={"steps": 200000}, max_attempts=1))
        w = h.start("--lease", "600", "--until-empty")
        log = None
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            out = w.output()
            if "retrying" in out:
                break
            time.sleep(0.2)
        assert "database or disk is full" in w.output(), w.output()
        assert w.alive()  # the slot did not crash
        grow("256m")
        rc = w.wait(120)
        assert rc == 0, w.output()
        (job,) = h.jobs("big")
        assert (job["status"], job["attempt"]) == ("done", 1), job["error"]
        assert h.metric_count(job["id"]) == 400000
        log = "".join(r["text"] for r in h.logs(job["id"]))
        assert "kept in memory" in log or "retrying" in w.output()
    finally:
        h.close()
        forget_engines(h.url)


def _damage_pages(db: Path, first: int, step: int = 1) -> None:
    """Overwrite most of every ``step``-th page from page ``first`` on (page 1, the header, is kept)."""
    n = db.stat().st_size // 4096
    with open(db, "r+b") as f:
        for page in range(max(first, 1), n, step):
            f.seek(page * 4096 + 8)
            f.write(os.urandom(3000))


def _finished_db(tmp_path: Path) -> tuple[JobsHarness, Path]:
    import sqlite3

    db = tmp_path / "results.db"
    h = JobsHarness(f"sqlite:///{db}", tmp_path)
    h.submit(h.grid("g", seeds=2, config={"steps": 3000}))
    h.run_workers()
    h.submit(h.grid("more", seeds=1, config={"steps": 10}))  # something left for a worker to claim
    forget_engines(h.url)
    with sqlite3.connect(db) as c:  # everything in the file itself, nothing in the write-ahead log
        c.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    return h, db


@pytest.mark.parametrize("module", ["jobs.status", "jobs.logs", "jobs.export", "analysis.figures", "jobs.worker"])
def test_damaged_database_is_one_line_and_exit_2(tmp_path, module):
    """Damaged metric pages: status used to print normal-looking counts (it reads only the jobs
    table) and a worker claimed and wrote on. Now every reader and the worker say, in one line,
    that the file is damaged and how to recover it, and change nothing."""
    import hashlib

    h, db = _finished_db(tmp_path)
    n = db.stat().st_size // 4096
    _damage_pages(db, n // 2, 3)  # the second half of the file: metric rows, not the jobs table
    digest = hashlib.sha256(db.read_bytes()).hexdigest()
    args = {"jobs.logs": ["1"], "jobs.export": ["-o", str(tmp_path / "x.jsonl.gz")],
            "analysis.figures": ["--grid", "g", "--out", str(tmp_path / "fig")],
            "jobs.worker": ["--devices", "cpu", "--until-empty", "--runs-dir", str(tmp_path / "runs")]}.get(module, [])
    r = h.cli(module, *args)
    assert r.returncode == 2, r.stdout + r.stderr
    assert_one_clean_line(r.stderr, f"the database {db} is damaged", ".recover")
    assert "done" not in r.stdout  # no counts
    assert hashlib.sha256(db.read_bytes()).hexdigest() == digest
    assert not (tmp_path / "x.jsonl.gz").exists() and not (tmp_path / "fig").exists()


def test_database_damaged_under_a_running_worker_stops_it_with_one_line(tmp_path):
    """The file is damaged while a job runs: the slot stops claiming, says where the job's output
    and checkpoint are, exits 3, and the worker does not restart it (no retry mends a damaged
    file); no traceback reaches the worker's terminal."""
    import signal
    import sqlite3

    db = tmp_path / "results.db"
    h = JobsHarness(f"sqlite:///{db}", tmp_path)
    try:
        h.submit(h.grid("g", seeds=3, config={"steps": 4000, "sleep_s": 0.005, "checkpoint_every": 50}))
        w = h.start("--workers", "1", "--until-empty")
        h.wait_step(1, 300, timeout=60)
        forget_engines(h.url)
        w.signal_group(signal.SIGSTOP)
        try:
            with sqlite3.connect(db, timeout=10) as c:
                c.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            _damage_pages(db, 2)
        finally:
            w.signal_group(signal.SIGCONT)
        rc = w.wait(60)
        out = w.output()
        assert rc != 0, out
        assert f"the database {db} is damaged" in out and "not restarting it" in out, out
        assert "; restarting it" not in out
        assert "Traceback" not in out
        assert "not recorded" in out and "checkpoint in" in out
    finally:
        h.close()
        forget_engines(h.url)


def test_full_runs_directory_costs_no_attempt_and_names_the_directory(tmp_path, small_disk):
    """The runs directory's disk fills up at a checkpoint: the job goes back to the queue without
    using an attempt, one line names the checkpoint directory, no partial checkpoint is left, and
    once there is space the job finishes on its first attempt with every metric row."""
    mnt, grow = small_disk
    h = JobsHarness(f"sqlite:///{tmp_path / 'results.db'}", tmp_path)
    h.runs = mnt / "runs"
    h.env["JOBS_FAULT_PAUSE_S"] = "1"
    try:
        # 1.2 MB per checkpoint: the latest and the previous fit in 3 MiB, a third does not
        h.submit(h.grid("g", seeds=1, max_attempts=1,
                        config={"steps": 60, "sleep_s": 0.02, "checkpoint_every": 10, "checkpoint_bytes": 1200000}))
        w = h.start("--until-empty", "--lease", "600")
        deadline = time.monotonic() + 60
        while "disk full" not in w.output() and time.monotonic() < deadline:
            time.sleep(0.1)
        out = w.output()
        (job,) = h.jobs("g")
        ckpt = h.runs / jobs_db_id(h) / str(job["id"]) / "checkpoint"
        assert f"disk full: {ckpt}" in out and "re-queued without using an attempt" in out, out
        assert w.alive() and "Traceback" not in out
        assert not list(ckpt.glob(".ckpt-*"))  # the failed write's temp file is gone
        grow("64m")
        assert w.wait(60) == 0, w.output()
        (job,) = h.jobs("g")
        assert (job["status"], job["attempt"]) == ("done", 1), job["error"]
        from jobs_fixtures import assert_selftest_metrics

        assert_selftest_metrics(h, job["id"], 60)
    finally:
        h.close()
        forget_engines(h.url)


def jobs_db_id(h: JobsHarness) -> str:
    from jobs.db import database_id

    return database_id(h.eng)[:12]


def test_schema_version_is_stamped_and_a_newer_database_refused(tmp_path):
    """A writer stamps the schema version in meta; a database stamped by a newer rpp is refused by
    every command with one line, before anything is written."""
    import hashlib
    import sqlite3

    from jobs.db import SCHEMA_VERSION

    db = tmp_path / "results.db"
    h = JobsHarness(f"sqlite:///{db}", tmp_path)
    h.submit(h.grid("g", seeds=1))
    forget_engines(h.url)
    c = sqlite3.connect(db, isolation_level=None)
    try:
        assert c.execute("SELECT value FROM meta WHERE key='schema_version'").fetchall() == [(str(SCHEMA_VERSION),)]
        c.execute("UPDATE meta SET value=? WHERE key='schema_version'", (str(SCHEMA_VERSION + 1),))
        c.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
    finally:
        c.close()
    digest = hashlib.sha256(db.read_bytes()).hexdigest()
    for module, args in (("jobs.status", []), ("jobs.submit", [h.grid("g2", seeds=1)]),
                         ("jobs.worker", ["--until-empty", "--devices", "cpu"]), ("jobs.logs", ["1"])):
        r = h.cli(module, *args)
        assert r.returncode == 2, (module, r.stdout, r.stderr)
        assert_one_clean_line(r.stderr, f"schema version {SCHEMA_VERSION + 1}, newer than this rpp's")
    assert hashlib.sha256(db.read_bytes()).hexdigest() == digest


def test_a_version_2_database_is_upgraded_by_a_writer_and_read_as_is_by_readers(tmp_path):
    """Schema 2 kept the slots in a table called ``workers``: readers use such a database as it is,
    the first writer renames the table (rows kept) and stamps version 3, and a worker then registers in it."""
    import sqlite3

    db = tmp_path / "results.db"
    h = JobsHarness(f"sqlite:///{db}", tmp_path)
    h.submit(h.grid("g", seeds=1))
    forget_engines(h.url)
    c = sqlite3.connect(db, isolation_level=None)
    try:  # make it what schema 2 wrote
        c.execute("ALTER TABLE slots RENAME TO workers")
        c.execute("INSERT INTO workers (id, host, pid, device, started, last_seen) VALUES ('h:1', 'h', 1, 'cpu', 0, 0)")
        c.execute("UPDATE meta SET value='2' WHERE key='schema_version'")
        c.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
    finally:
        c.close()
    r = h.cli("jobs.status")
    assert r.returncode == 0 and "g" in r.stdout, r.stderr
    c = sqlite3.connect(db)
    try:
        assert c.execute("SELECT value FROM meta WHERE key='schema_version'").fetchall() == [("2",)]
    finally:
        c.close()
    r = h.cli("jobs.worker", "--until-empty", "--devices", "cpu")
    assert r.returncode == 0, r.stderr
    c = sqlite3.connect(db)
    try:
        tables = {t for (t,) in c.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        assert "slots" in tables and "workers" not in tables
        assert c.execute("SELECT value FROM meta WHERE key='schema_version'").fetchall() == [("3",)]
        ids = [i for (i,) in c.execute("SELECT id FROM slots")]
        assert "h:1" in ids and len(ids) == 2  # the old row kept, the new slot registered
        assert c.execute("SELECT status FROM jobs").fetchall() == [("done",)]
    finally:
        c.close()
