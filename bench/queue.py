"""Queue throughput: no-op jobs claimed and completed per second, metric rows ingested per second.

Runs real worker processes (``python -m jobs.worker``) against SQLite and, when
JOBS_TEST_PG_URL (or --pg) is set, PostgreSQL, with 1, 4 and 16 slots. Throughput
is measured from the database's own timestamps (first claim to last finish), so
process start-up is not counted; per-job overhead = slots / throughput.

  python bench/queue.py                     # SQLite, and PostgreSQL if JOBS_TEST_PG_URL is set
  python bench/queue.py --jobs 4000 --workers 1 4 16
"""
from __future__ import annotations

import sys
from pathlib import Path

# This file is named queue.py: keep its folder off sys.path so that "import queue" finds the stdlib.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse
import os
import subprocess
import tempfile
import time
import uuid

import sqlalchemy as sa

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from jobs.db import engine, jobs  # noqa: E402
from jobs.grid import JobSpec  # noqa: E402
from jobs.queue import submit  # noqa: E402
from rpp.experiments import get  # noqa: E402


def fresh_db(kind: str, tmp: Path, pg: str | None) -> tuple[str, callable]:
    if kind == "sqlite":
        path = tmp / f"{uuid.uuid4().hex}.db"
        return f"sqlite:///{path}", lambda: None
    schema = f"bench_{uuid.uuid4().hex[:10]}"
    base = sa.create_engine(pg.replace("postgresql://", "postgresql+psycopg://", 1))
    with base.begin() as c:
        c.exec_driver_sql(f"CREATE SCHEMA {schema}")
    url = f"{pg}?options=-csearch_path%3D{schema}"

    def drop():
        with base.begin() as c:
            c.exec_driver_sql(f"DROP SCHEMA {schema} CASCADE")
        base.dispose()
    return url, drop


def run_grid(url: str, n_jobs: int, workers: int, steps: int, runs_dir: Path) -> tuple[float, float, int]:
    exp = get("selftest")
    specs = [JobSpec("bench", "selftest", exp.validate({"steps": steps, "seed": i})) for i in range(n_jobs)]
    submit(engine(url), specs)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "jobs.worker", "--db", url, "--workers", str(workers),
                          "--until-empty", "--poll", "0.05", "--runs-dir", str(runs_dir), "--progress", "off"],
                         env=env, capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    locked = out.stderr.count("database is locked")
    with engine(url).connect() as c:
        first, last, done = c.execute(sa.select(sa.func.min(jobs.c.started), sa.func.max(jobs.c.finished),
                                                sa.func.count()).where(jobs.c.status == "done")).one()
    if done != n_jobs:
        raise RuntimeError(f"only {done}/{n_jobs} jobs done")
    return last - first, wall, locked


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=2000, help="no-op jobs per run")
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 4, 16])
    ap.add_argument("--rows", type=int, default=200_000, help="metric rows per ingest job (2 per step)")
    ap.add_argument("--pg", default=os.environ.get("JOBS_TEST_PG_URL"))
    args = ap.parse_args()
    if any(w < 1 for w in args.workers):
        ap.error("--workers must be >= 1")
    kinds = ["sqlite"] + (["postgresql"] if args.pg else [])
    print(f"{'db':10s} {'slots':>5s} {'jobs/s':>8s} {'ms/job/slot':>11s} {'rows/s/slot':>12s} {'locked':>6s}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for kind in kinds:
            for w in args.workers:
                url, drop = fresh_db(kind, tmp, args.pg)
                try:
                    span, _, locked = run_grid(url, args.jobs, w, 0, tmp / "runs")
                finally:
                    drop()
                rate = args.jobs / span
                url, drop = fresh_db(kind, tmp, args.pg)
                try:
                    # one ingest job per slot, all at once: rows/s per slot while all slots write
                    span2, _, locked2 = run_grid(url, w, w, args.rows // 2, tmp / "runs2")
                finally:
                    drop()
                rows_rate = args.rows / span2  # each job logs args.rows rows; span covers all w in parallel
                print(f"{kind:10s} {w:5d} {rate:8.0f} {1000 * w / rate:11.2f} {rows_rate:12.0f} {locked + locked2:6d}",
                      flush=True)


if __name__ == "__main__":
    main()
