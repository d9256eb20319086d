"""Print a job's own output (log lines, warnings, tracebacks), every attempt.

Examples:
  python -m jobs.logs 12
  python -m jobs.logs 12 --follow
"""
from __future__ import annotations

import sys
import time

import sqlalchemy as sa

from . import cli
from .db import engine, job_logs, jobs, read


def main() -> int:
    ap = cli.parser("jobs.logs", __doc__)
    ap.add_argument("job", type=int, metavar="JOB_ID")
    ap.add_argument("--follow", "-f", action="store_true", help="keep printing while the job runs")
    ap.add_argument("--attempt", type=int, help="only this attempt")
    args = ap.parse_args()
    eng = engine(args.db, readers_ok=True)
    last_id, attempt = 0, None
    while True:
        with read(eng) as conn:
            status = conn.execute(sa.select(jobs.c.status).where(jobs.c.id == args.job)).scalar_one_or_none()
            if status is None:
                print(f"jobs.logs: error: no job {args.job}", file=sys.stderr)
                return 2
            q = sa.select(job_logs.c.id, job_logs.c.attempt, job_logs.c.text).where(
                job_logs.c.job_id == args.job, job_logs.c.id > last_id)
            if args.attempt is not None:
                q = q.where(job_logs.c.attempt == args.attempt)
            rows = conn.execute(q.order_by(job_logs.c.id)).all()
        for row in rows:
            if row.attempt != attempt:
                attempt = row.attempt
                print(f"--- job {args.job}, attempt {attempt} ---", flush=True)
            sys.stdout.write(row.text)
            last_id = row.id
        sys.stdout.flush()
        if not args.follow or status not in ("queued", "running"):
            return 0
        time.sleep(1.0)


if __name__ == "__main__":
    cli.run("jobs.logs", main)
