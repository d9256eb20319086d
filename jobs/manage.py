"""Cancel and re-queue: shared by ``jobs.cancel`` and ``jobs.requeue``."""
from __future__ import annotations

from . import cli, queue
from .db import engine, transaction


def main(action: str) -> int:
    doc = {
        "cancel": "Cancel queued and running jobs (running ones stop at their next heartbeat).\n\n"
                  "Examples:\n  python -m jobs.cancel --grid inertia\n  python -m jobs.cancel 12 13",
        "requeue": "Queue failed or cancelled jobs again, from attempt 0 (checkpoints are kept).\n\n"
                   "Examples:\n  python -m jobs.requeue --grid inertia\n"
                   "  python -m jobs.requeue --status done 12     # run a finished job again",
    }[action]
    ap = cli.parser(f"jobs.{action}", doc)
    ap.add_argument("ids", nargs="*", type=int, metavar="JOB_ID")
    ap.add_argument("--grid", help="every matching job of this grid")
    if action == "requeue":
        ap.add_argument("--status", action="append", choices=["failed", "cancelled", "done"],
                        help="which jobs to re-queue (default: failed and cancelled)")
    args = ap.parse_args()
    if not args.ids and not args.grid:
        ap.error("name job ids or --grid")
    statuses = ("queued", "running") if action == "cancel" else tuple(args.status or ("failed", "cancelled"))
    with transaction(engine(args.db)) as conn:
        ids = queue.select_ids(conn, args.grid, args.ids, statuses)
        n = queue.cancel_ids(conn, ids) if action == "cancel" else queue.requeue_ids(conn, ids, statuses)
    print(f"{'cancelled' if action == 'cancel' else 're-queued'} {n} job(s)")
    return 0


def run(action: str) -> None:
    cli.run(f"jobs.{action}", lambda: main(action))
