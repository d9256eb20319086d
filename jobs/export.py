"""Write finished (and failed) jobs, with their metrics, logs and artefact manifests, to an export file.

The file (gzip JSON Lines) is what ``python -m jobs.import`` merges into another database, SQLite or
PostgreSQL; big artefacts (checkpoints, replay buffers) are not copied, only their names and paths.

Examples:
  python -m jobs.export --db postgresql://host/rpp --grid inertia -o inertia.jsonl.gz
  python -m jobs.export --db paper.db --thin 200 -o paper.jsonl.gz     # at most 200 points per curve
"""
from __future__ import annotations

import sys
from pathlib import Path

from . import cli
from .db import engine
from .transfer import FINISHED, has_jobs, records, source_name, write_file


def main() -> int:
    ap = cli.parser("jobs.export", __doc__)
    ap.add_argument("-o", "--out", required=True, metavar="FILE", help="export file to write (gzip JSON Lines)")
    ap.add_argument("--grid", action="append", metavar="G", help="only this grid (repeatable; default: all)")
    ap.add_argument("--status", action="append", choices=FINISHED,
                    help="which jobs (repeatable; default: done and failed)")
    ap.add_argument("--thin", type=int, metavar="N",
                    help="keep at most N evenly spaced rows of each metric of each job (first and last kept)")
    args = ap.parse_args()
    if args.thin is not None and args.thin < 2:
        ap.error("--thin must be >= 2")
    out = Path(args.out)
    if out.is_dir():
        ap.error(f"-o {args.out}: is a directory")
    if not out.parent.is_dir():
        ap.error(f"-o {args.out}: directory {str(out.parent)!r} does not exist")
    eng = engine(args.db, readers_ok=True)
    statuses = tuple(args.status or FINISHED)
    if not has_jobs(eng, args.grid, statuses):
        grids = f" of grid {', '.join(args.grid)}" if args.grid else ""
        print(f"jobs.export: error: no {' or '.join(statuses)} jobs{grids} in the database; nothing written",
              file=sys.stderr)
        return 1
    try:
        n_jobs, n_rows = write_file(out, records(eng, args.grid, statuses, args.thin), source=source_name(eng))
    except OSError as e:
        print(f"jobs.export: error: cannot write {args.out}: {e.strerror}", file=sys.stderr)
        return 1
    print(f"{n_jobs} jobs, {n_rows} metric rows -> {args.out}")
    return 0


if __name__ == "__main__":
    cli.run("jobs.export", main)
