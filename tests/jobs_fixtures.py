"""Fixtures and helpers for the orchestrator tests (tests/test_jobs_*.py).

``db_url`` runs a test once on SQLite (a file in tmp_path) and once on PostgreSQL
(an isolated schema per test, created and dropped here; skipped only when
$JOBS_TEST_PG_URL is unset). ``jq`` is a harness around it: it writes grid files,
runs the command-line tools and real worker processes against the database, and
reads the database back. Every process it starts is killed at teardown.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any, Callable

import pytest
import sqlalchemy as sa
import yaml

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from jobs import db as jobs_db  # noqa: E402

PG_URL = os.environ.get("JOBS_TEST_PG_URL")


def pg_driver_url(url: str) -> sa.engine.URL:
    u = sa.engine.make_url(url)
    return u.set(drivername="postgresql+psycopg") if u.drivername == "postgresql" else u


def forget_engines(url: str) -> None:
    """Dispose this process's cached jobs.db engines for ``url`` (PostgreSQL connections are shared)."""
    for key in [k for k in jobs_db._ENGINES if k.split(":", 1)[1] == url]:
        jobs_db._ENGINES.pop(key).dispose()


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def db_url(request, tmp_path):
    """A fresh, empty results database: SQLite file, or a PostgreSQL schema of its own."""
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'results.db'}"
        yield url
        forget_engines(url)
        return
    if not PG_URL:
        pytest.skip("JOBS_TEST_PG_URL is not set")
    schema = f"t_{uuid.uuid4().hex[:16]}"
    admin = sa.create_engine(pg_driver_url(PG_URL), poolclass=sa.pool.NullPool)
    with admin.begin() as conn:
        conn.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    url = (sa.engine.make_url(PG_URL).update_query_dict({"options": f"-csearch_path={schema}"})
           .render_as_string(hide_password=False))
    try:
        yield url
    finally:
        forget_engines(url)
        with admin.begin() as conn:
            conn.execute(sa.text("SET LOCAL lock_timeout = '20s'"))
            conn.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


def wait_for(predicate: Callable[[], Any], timeout: float, what: str, interval: float = 0.05):
    """Poll ``predicate`` until it returns something truthy; fail the test after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout}s waiting for {what}")
        time.sleep(interval)


class Proc:
    """A real worker (or slot) process, in a session of its own; output goes to a file."""

    def __init__(self, cmd: list[str], env: dict, cwd: Path, out: Path):
        self.out = out
        self._file = open(out, "wb")
        self.popen = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=self._file, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, start_new_session=True)
        self.pid = self.popen.pid

    def output(self) -> str:
        self._file.flush()
        return self.out.read_text(errors="replace")

    def wait(self, timeout: float) -> int:
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            out = self.output()
            self.kill()
            pytest.fail(f"process {self.popen.args[2]} did not exit within {timeout}s; output:\n{out}")

    def alive(self) -> bool:
        return self.popen.poll() is None

    def signal(self, sig: int) -> None:
        """Signal the process only (a supervisor forwards to its slots itself)."""
        os.kill(self.pid, sig)

    def signal_group(self, sig: int) -> None:
        """Signal the process and its children (its own session), e.g. a machine dying."""
        try:
            os.killpg(self.pid, sig)
        except ProcessLookupError:
            pass

    def kill(self) -> None:
        # the whole session, even when the process itself has exited: its slots may outlive it
        self.signal_group(signal.SIGCONT)
        self.signal_group(signal.SIGKILL)
        try:
            self.popen.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        self._file.close()


class JobsHarness:
    def __init__(self, url: str, tmp: Path):
        self.url = url
        self.tmp = tmp
        self.runs = tmp / "runs"
        self.env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
                    "JOBS_DB": url, "JOBS_RUNS_DIR": str(self.runs), "PYTHONUNBUFFERED": "1"}
        self.procs: list[Proc] = []
        self._n = 0

    @property
    def sqlite(self) -> bool:
        return self.url.startswith("sqlite")

    # --- grid files -------------------------------------------------------------
    def grid(self, name: str = "g", **doc) -> Path:
        """Write a grid file (experiment selftest unless given) and return its path."""
        doc = {"name": name, "experiment": "selftest", **doc}
        path = self.tmp / f"{name}.yaml"
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        return path

    # --- processes --------------------------------------------------------------
    def cli(self, module: str, *args, timeout: float = 60, db: bool = True, env: dict | None = None):
        """Run ``python -m MODULE --db URL ARGS``; returns the CompletedProcess (text)."""
        cmd = [sys.executable, "-m", module, *(["--db", self.url] if db else []), *map(str, args)]
        return subprocess.run(cmd, env={**self.env, **(env or {})}, cwd=self.tmp, capture_output=True, text=True,
                              timeout=timeout, stdin=subprocess.DEVNULL)

    def ok(self, module: str, *args, timeout: float = 60) -> str:
        r = self.cli(module, *args, timeout=timeout)
        assert r.returncode == 0, f"{module} {args} exited {r.returncode}:\n{r.stdout}\n{r.stderr}"
        return r.stdout

    def submit(self, path: Path, *overrides) -> str:
        return self.ok("jobs.submit", path, *overrides)

    def start(self, *args, module: str = "jobs.worker", lease: float | None = 2.0, poll: float = 0.1) -> Proc:
        """Start a real worker: ``python -m jobs.worker`` (or jobs.slot) with short lease and poll.

        ``lease=None`` starts any other command-line tool in the background (``jobs.logs --follow``).
        """
        self._n += 1
        cmd = [sys.executable, "-m", module, "--db", self.url]
        if lease is not None:
            cmd += ["--lease", str(lease), "--poll", str(poll), "--runs-dir", str(self.runs)]
        cmd += [str(a) for a in args]
        if module == "jobs.worker" and "--devices" not in args:
            cmd += ["--devices", "cpu"]
        p = Proc(cmd, {**self.env, "CUDA_VISIBLE_DEVICES": ""}, self.tmp, self.tmp / f"worker-{self._n}.out")
        self.procs.append(p)
        return p

    def run_workers(self, *args, timeout: float = 90, module: str = "jobs.slot", **kw) -> str:
        """Run a worker ``--until-empty`` to the end and return its output.

        A lone slot (one process) by default; ``module="jobs.worker"`` for the supervisor and its slots.
        """
        p = self.start("--until-empty", *args, module=module, **kw)
        rc = p.wait(timeout)
        out = p.output()
        assert rc == 0, f"worker exited {rc}:\n{out}"
        return out

    def close(self) -> None:
        for p in self.procs:
            p.kill()

    # --- the database -----------------------------------------------------------
    @property
    def eng(self):
        return jobs_db.engine(self.url)

    def rows(self, query, **params) -> list[dict]:
        if isinstance(query, str):
            query = sa.text(query)
        with jobs_db.read(self.eng) as conn:
            return [dict(r._mapping) for r in conn.execute(query, params)]

    def jobs(self, grid: str | None = None) -> list[dict]:
        q = sa.select(jobs_db.jobs).order_by(jobs_db.jobs.c.id)
        if grid:
            q = q.where(jobs_db.jobs.c.grid == grid)
        return self.rows(q)

    def job(self, job_id: int) -> dict:
        (row,) = self.rows(sa.select(jobs_db.jobs).where(jobs_db.jobs.c.id == job_id))
        return row

    def metrics(self, job_id: int) -> list[dict]:
        m = jobs_db.metrics
        return self.rows(sa.select(m).where(m.c.job_id == job_id).order_by(m.c.key, m.c.step))

    def metric_count(self, job_id: int) -> int:
        m = jobs_db.metrics
        return self.rows(sa.select(sa.func.count().label("n")).where(m.c.job_id == job_id))[0]["n"]

    def logs(self, job_id: int) -> list[dict]:
        t = jobs_db.job_logs
        return self.rows(sa.select(t).where(t.c.job_id == job_id).order_by(t.c.id))

    def wait_status(self, job_id: int, status: str, timeout: float = 30) -> dict:
        return wait_for(lambda: (j := self.job(job_id))["status"] == status and j, timeout,
                        f"job {job_id} to be {status}")

    def wait_step(self, job_id: int, step: int, timeout: float = 30) -> dict:
        """Wait until the job's metrics reach ``step`` (by rows in the database)."""
        m = jobs_db.metrics
        q = sa.select(sa.func.max(m.c.step).label("s")).where(m.c.job_id == job_id)
        return wait_for(lambda: (self.rows(q)[0]["s"] or -1) >= step, timeout, f"job {job_id} to log step {step}")

    def run_dir(self, job_id: int):
        """Where a worker keeps the job's checkpoints and logs: RUNS/DB_ID/JOB_ID."""
        return self.runs / jobs_db.database_id(jobs_db.engine(self.url))[:12] / str(job_id)

    def checkpoint(self, job_id: int):
        """The job's last checkpoint (selftest's state dict), or None."""
        from rpp.experiments.logger import _load

        try:
            with open(self.run_dir(job_id) / "checkpoint" / "checkpoint.pkl", "rb") as f:
                return _load(f)  # written with os.replace: never half a file (torch or plain pickle)
        except FileNotFoundError:
            return None

    def wait_checkpoint(self, job_id: int, next_step: int, timeout: float = 30) -> dict:
        return wait_for(lambda: (c := self.checkpoint(job_id)) and c["next_step"] >= next_step and c, timeout,
                        f"job {job_id} to checkpoint at step {next_step}", interval=0.02)


def db_unlocked(h: "JobsHarness", job_id: int) -> bool:
    """True when no transaction holds the database's write lock (SQLite) or the job's row (PostgreSQL)."""
    try:
        if h.sqlite:
            import sqlite3

            conn = sqlite3.connect(sa.engine.make_url(h.url).database, timeout=0.2, isolation_level=None)
            try:
                conn.execute("BEGIN IMMEDIATE")
                conn.execute("ROLLBACK")
            finally:
                conn.close()
        else:
            with h.eng.begin() as conn:
                conn.execute(sa.text("SELECT id FROM jobs WHERE id = :id FOR UPDATE NOWAIT"), {"id": job_id})
        return True
    except Exception:  # noqa: BLE001 - locked (sqlite3.OperationalError, psycopg LockNotAvailable)
        return False


def stop_outside_transaction(h: "JobsHarness", proc: "Proc", job_id: int) -> None:
    """SIGSTOP a worker (and its slots) at a moment when it holds no database lock.

    A process frozen inside a write transaction would block every other worker
    (that is what leases cannot help with); the tests want a worker frozen
    between transactions, as a real stalled worker mostly is.
    """
    for _ in range(50):
        proc.signal_group(signal.SIGSTOP)
        time.sleep(0.02)
        if db_unlocked(h, job_id):
            return
        proc.signal_group(signal.SIGCONT)
        time.sleep(0.03)
    pytest.fail("could not stop the worker outside a transaction")


def assert_selftest_metrics(h: JobsHarness, job_id: int, steps: int) -> None:
    """Exactly one row per (key, step) for steps 0..steps-1, with x = step and y = step^2."""
    rows = h.metrics(job_id)
    got = sorted((r["key"], r["step"], r["value"]) for r in rows)
    want = sorted([("x", s, float(s)) for s in range(steps)] + [("y", s, float(s * s)) for s in range(steps)])
    assert got == want, f"job {job_id}: {len(rows)} metric rows, expected {len(want)}"


def assert_one_clean_line(text: str, *needles: str) -> None:
    """``text`` (stderr) is one line, no traceback, and mentions every needle."""
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got:\n{text}"
    assert "Traceback" not in text
    for n in needles:
        assert n in lines[0], f"{n!r} not in {lines[0]!r}"


@pytest.fixture
def jq(db_url, tmp_path):
    """The harness on a fresh database (both SQLite and PostgreSQL, through ``db_url``)."""
    h = JobsHarness(db_url, tmp_path)
    try:
        yield h
    finally:
        h.close()


def run_grids(url: str, runs_dir: Path, *grids, workers: int = 2, timeout: float = 300) -> None:
    """Submit grid files to ``url`` (each a path, or ``(path, [overrides])``), then run them to the end with
    a real ``jobs.worker --until-empty`` process; asserts that it exits 0."""
    from jobs.db import engine
    from jobs.grid import load_specs
    from jobs.queue import submit

    for g in grids:
        path, overrides = (g, []) if isinstance(g, (str, Path)) else g
        submit(engine(url), load_specs(Path(path), list(overrides)))
    out = subprocess.run([sys.executable, "-m", "jobs.worker", "--db", url, "--workers", str(workers),
                          "--until-empty", "--poll", "0.1", "--runs-dir", str(runs_dir), "--progress", "off"],
                         env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr
