"""Where things stand: per-grid counts, running jobs (with their rate and time left), failed jobs.

A running job's rate is measured over its last logged steps (the metrics' own wall times), so it
needs two logged steps of the current run; until then, and for jobs that declared no total, the
columns show "-".

Examples:
  python -m jobs.status
  python -m jobs.status --grid inertia
"""
from __future__ import annotations

import sys

import sqlalchemy as sa

from . import cli
from .db import engine, jobs, metrics, now, read
from .queue import _unmet_needs

COLUMNS = ("queued", "waiting", "running", "done", "failed", "cancelled")


def report(eng, grid: str | None = None) -> str:
    with read(eng) as conn:
        t = now(conn)
        where = [jobs.c.grid == grid] if grid else []
        counts: dict[str, dict[str, int]] = {}
        q = sa.select(jobs.c.grid, jobs.c.status, sa.func.count()).where(*where).group_by(jobs.c.grid, jobs.c.status)
        for g, st, n in conn.execute(q):
            counts.setdefault(g, dict.fromkeys(COLUMNS, 0))[st] = n
        q = (sa.select(jobs.c.grid, sa.func.count())
             .where(jobs.c.status == "queued", _unmet_needs(), *where).group_by(jobs.c.grid))
        for g, n in conn.execute(q):
            counts[g]["waiting"] = n
            counts[g]["queued"] -= n
        running = conn.execute(
            sa.select(jobs.c.id, jobs.c.grid, jobs.c.worker, jobs.c.device, jobs.c.attempt, jobs.c.step,
                      jobs.c.total_steps, jobs.c.heartbeat, jobs.c.lease_until)
            .where(jobs.c.status == "running", *where).order_by(jobs.c.id)).all()
        rates = [_rate(conn, r.id) for r in running]
        failed = conn.execute(
            sa.select(jobs.c.id, jobs.c.grid, jobs.c.attempt, jobs.c.error)
            .where(jobs.c.status == "failed", *where).order_by(jobs.c.id)).all()
    if not counts:
        return f"no jobs{' in grid ' + grid if grid else ''}"
    lines = [_table(["grid", *COLUMNS, "total"],
                    [[g, *(c[k] for k in COLUMNS), sum(c.values())] for g, c in sorted(counts.items())])]
    if running:
        rows = []
        for r, rate in zip(running, rates):
            progress = f"{(r.step or 0) + 1 if r.step is not None else 0}/{r.total_steps or '?'}"
            state = "" if (r.lease_until or 0) >= t else "  lease expired"
            left = (r.total_steps - (r.step or 0) - 1) / rate if rate and r.total_steps else None
            rows.append([r.id, r.grid, r.worker, r.device, r.attempt, progress,
                         "-" if rate is None else f"{rate:.3g}/s", "-" if left is None else _duration(left),
                         f"{max(0.0, t - r.heartbeat):.0f}s ago{state}" if r.heartbeat else "-"])
        lines += ["", "running:", _table(["job", "grid", "worker", "device", "attempt", "step", "rate", "left",
                                          "heartbeat"], rows)]
    if failed:
        rows = [[r.id, r.grid, r.attempt, _last_line(r.error)] for r in failed]
        lines += ["", "failed:", _table(["job", "grid", "attempts", "error"], rows)]
    return "\n".join(lines)


def _rate(conn, job_id: int, last: int = 10) -> float | None:
    """Steps per second between the job's ``last`` most recently logged steps (None if under two)."""
    rows = conn.execute(
        sa.select(metrics.c.step, sa.func.max(metrics.c.wall)).where(metrics.c.job_id == job_id)
        .group_by(metrics.c.step).order_by(metrics.c.step.desc()).limit(last)).all()
    if len(rows) < 2 or rows[0][1] is None or rows[-1][1] is None:
        return None
    (s1, w1), (s0, w0) = rows[0], rows[-1]
    return (s1 - s0) / (w1 - w0) if w1 > w0 and s1 > s0 else None


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f}s"
    if seconds < 5400:
        return f"{seconds / 60:.0f}m"
    return f"{seconds / 3600:.1f}h"


def _last_line(text: str | None) -> str:
    lines = [ln for ln in (text or "").strip().splitlines() if ln.strip()]
    return lines[-1][:200] if lines else ""


def _table(header: list[str], rows: list[list]) -> str:
    cells = [[str(c) for c in header]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in cells)


def main() -> int:
    ap = cli.parser("jobs.status", __doc__)
    ap.add_argument("--grid", help="only this grid")
    args = ap.parse_args()
    eng = engine(args.db, readers_ok=True)
    if args.grid:
        with read(eng) as conn:
            grids = conn.execute(sa.select(jobs.c.grid).distinct().order_by(jobs.c.grid)).scalars().all()
        if args.grid not in grids:  # a misspelt name is an error, not an empty report
            known = f" (it has {', '.join(grids)})" if grids else " (it has none)"
            print(f"jobs.status: error: no grid {args.grid!r} in the database{known}", file=sys.stderr)
            return 1
    print(report(eng, args.grid))
    return 0


if __name__ == "__main__":
    cli.run("jobs.status", main)
