"""Expand a grid file into jobs in the results database.

Examples:
  python -m jobs.submit grids/paper/inertia.yaml
  python -m jobs.submit grids/paper/inertia.yaml seeds=1 config.epochs=5 name=inertia_smoke
  python -m jobs.submit grids/smoke/quickstart.yaml --dry-run
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from . import cli
from .db import engine, sqlite_file
from .grid import GridError, load_specs
from .queue import SubmitError, submit


def main() -> int:
    ap = cli.parser("jobs.submit", __doc__)
    ap.add_argument("grid", help="grid YAML file")
    ap.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                    help="override grid keys, e.g. seeds=1 config.epochs=5 name=x_smoke")
    ap.add_argument("--dry-run", action="store_true", help="print the jobs, write nothing")
    ap.add_argument("--rerun-failed", action="store_true", help="re-queue this grid's failed jobs")
    ap.add_argument("--allow-large", action="store_true", help="accept a grid of more than 100,000 jobs")
    args = ap.parse_intermixed_args()  # options may come between the positional arguments
    try:
        specs = load_specs(args.grid, args.overrides, args.allow_large)
    except GridError as e:
        print(f"jobs.submit: error: {e}", file=sys.stderr)
        return 2
    if args.dry_run:
        for s in specs:
            needs = f"  needs {', '.join(n.name + '<-' + n.grid for n in s.needs)}" if s.needs else ""
            print(f"{s.grid}  {s.experiment}  {json.dumps(s.config, sort_keys=True)}{needs}")
        print(f"{len(specs)} jobs (dry run, nothing written)", file=sys.stderr)
        return 0
    try:
        file = sqlite_file(args.db)
        fresh = file if file is not None and not file.exists() else None  # this command creates it
        eng = engine(args.db)
        try:
            report = submit(eng, specs, rerun_failed=args.rerun_failed)
        except SubmitError:
            if fresh is not None:  # nothing submitted: leave no empty database behind
                eng.dispose()
                for suffix in ("", "-wal", "-shm", "-journal"):
                    Path(f"{fresh}{suffix}").unlink(missing_ok=True)
            raise
    except SubmitError as e:
        print(f"jobs.submit: error: {args.grid}: {e}", file=sys.stderr)
        return 2
    print(report)
    return 0


if __name__ == "__main__":
    cli.run("jobs.submit", main)
