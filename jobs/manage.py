"""Cancel, re-queue and re-prioritise: shared by ``jobs.cancel``, ``jobs.requeue`` and ``jobs.prioritize``."""
from __future__ import annotations

import sys

import sqlalchemy as sa

from . import cli, queue
from .db import STATUSES, engine, jobs, transaction


def main(action: str) -> int:
    doc = {
        "cancel": "Cancel queued and running jobs (running ones stop at their next heartbeat).\n\n"
                  "Examples:\n  python -m jobs.cancel --grid inertia\n  python -m jobs.cancel 12 13",
        "requeue": "Queue failed or cancelled jobs again, from attempt 0 (they resume from their checkpoints).\n"
                   "A finished job (--status done) runs again from scratch: its checkpoint is not used, and\n"
                   "the new run's metrics replace the old ones.\n\n"
                   "Examples:\n  python -m jobs.requeue --grid inertia\n"
                   "  python -m jobs.requeue --status done 12     # run a finished job again, from scratch",
        "prioritize": "Set the priority of jobs not yet finished (higher runs first, ties by job id; a running\n"
                      "job keeps running, and the priority decides its place if it is queued again).\n\n"
                      "Examples:\n  python -m jobs.prioritize --priority 5 --grid mujoco_sac_cpu\n"
                      "  python -m jobs.prioritize --priority -1 12 13",
    }[action]
    ap = cli.parser(f"jobs.{action}", doc)
    ap.add_argument("ids", nargs="*", type=int, metavar="JOB_ID")
    ap.add_argument("--grid", help="every matching job of this grid")
    if action == "requeue":
        ap.add_argument("--status", action="append", choices=["failed", "cancelled", "done"],
                        help="which jobs to re-queue (default: failed and cancelled)")
    if action == "prioritize":
        ap.add_argument("--priority", type=cli.int32, required=True, help="the new priority (default of a grid: 0)")
    args = ap.parse_intermixed_args()  # options may come between the positional arguments
    if not args.ids and not args.grid:
        ap.error("name job ids or --grid")
    statuses = {"cancel": ("queued", "running"), "prioritize": ("queued", "running", "failed", "cancelled")
                }.get(action) or tuple(args.status or ("failed", "cancelled"))
    with transaction(engine(args.db, must_exist=True)) as conn:
        ids = queue.select_ids(conn, args.grid, args.ids, statuses)
        if action == "cancel":
            n = queue.cancel_ids(conn, ids)
        elif action == "prioritize":
            n = queue.prioritize_ids(conn, ids, args.priority)
        else:
            n = queue.requeue_ids(conn, ids, statuses)
        others = queue.select_ids(conn, args.grid, args.ids, [s for s in STATUSES if s not in statuses]) \
            if n == 0 else []
        found = {i: st for i, st in conn.execute(sa.select(jobs.c.id, jobs.c.status).where(jobs.c.id.in_(others)))}
    verb = {"cancel": "cancelled", "requeue": "re-queued", "prioritize": "re-prioritised"}[action]
    print(f"{verb} {n} job(s)" + (f" to priority {args.priority}" if action == "prioritize" else ""))
    if n == 0:
        what = ", ".join(f"job {i} is {st}" for i, st in sorted(found.items())[:10]) or "no such job"
        print(f"jobs.{action}: nothing {verb} among {' and '.join(statuses)} jobs ({what})", file=sys.stderr)
        return 1
    return 0


def run(action: str) -> None:
    cli.run(f"jobs.{action}", lambda: main(action))
