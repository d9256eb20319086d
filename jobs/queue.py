"""Queue operations on the jobs table: submit, claim, lease, finish, fail, requeue, cancel.

Every write made on behalf of a running job is *fenced* by (job id, worker,
attempt): it only happens while the job is still running under that worker and
attempt, so a worker whose lease was taken over can no longer change anything.
"""
from __future__ import annotations

import functools
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Iterable

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

from . import dialect
from .db import artefacts, job_deps, job_logs, jobs, metrics, now, now_sql, read, slots, transaction
from .grid import JobSpec


class SubmitError(ValueError):
    """The jobs cannot be submitted as a whole (e.g. an unmet ``needs``); nothing was written."""


@dataclass
class SubmitReport:
    grid: str
    new: int = 0
    existing: Counter = field(default_factory=Counter)  # status -> count of jobs already there
    requeued: int = 0

    def __str__(self) -> str:
        total = self.new + sum(self.existing.values())
        parts = [f"{self.new} new"]
        for status in ("queued", "running", "done", "failed", "cancelled"):
            n = self.existing.get(status, 0)
            if status in ("queued", "done", "failed") or n:
                parts.append(f"{n} already {status}")
        text = f"grid {self.grid}: {total} jobs: " + ", ".join(parts)
        if self.requeued:
            text += f"; {self.requeued} failed jobs re-queued"
        if not self.new and not self.requeued:
            text += " (nothing to add)"
        return text


def submit(eng: Engine, specs: list[JobSpec], rerun_failed: bool = False) -> SubmitReport:
    """Insert the jobs not yet in the database, all or nothing; dedupe by config hash."""
    report = SubmitReport(grid=specs[0].grid if specs else "")
    by_hash = {s.config_hash: s for s in specs}
    with transaction(eng) as conn:
        dialect.of(conn).serialise(conn, "submit")  # concurrent submits of a grid must not race
        t = now(conn)
        existing = {h: (jid, st) for h, jid, st in _by_hash(conn, list(by_hash))}
        report.existing = Counter(st for _, st in existing.values())
        new = [s for h, s in by_hash.items() if h not in existing]
        dep_ids = _resolve_needs(conn, new)
        if new:
            conn.execute(jobs.insert(), [
                {"grid": s.grid, "experiment": s.experiment, "config": s.config, "config_hash": s.config_hash,
                 "status": "queued", "priority": s.priority, "attempt": 0, "max_attempts": s.max_attempts,
                 "created": t, "needs": {n.name: {"grid": n.grid, "job": dep_ids[(i, n.name)], "artefact": n.artefact}
                                         for n in s.needs} or None}
                for i, s in enumerate(new)])
            ids = {h: jid for h, jid, _ in _by_hash(conn, [s.config_hash for s in new])}
            deps = [{"job_id": ids[s.config_hash], "name": n.name, "dep_id": dep_ids[(i, n.name)]}
                    for i, s in enumerate(new) for n in s.needs]
            if deps:
                conn.execute(job_deps.insert(), deps)
        report.new = len(new)
        if rerun_failed:
            failed = [jid for jid, st in existing.values() if st == "failed"]
            report.requeued = requeue_ids(conn, failed, statuses=("failed",))
    return report


def _by_hash(conn: Connection, hashes: list[str]) -> list[tuple[str, int, str]]:
    out = []
    for i in range(0, len(hashes), 500):
        out += conn.execute(sa.select(jobs.c.config_hash, jobs.c.id, jobs.c.status)
                            .where(jobs.c.config_hash.in_(hashes[i:i + 500]))).all()
    return out


def _resolve_needs(conn: Connection, specs: list[JobSpec]) -> dict[tuple[int, str], int]:
    """(spec index, need name) -> id of the one producer job that matches."""
    out: dict[tuple[int, str], int] = {}
    cache: dict[str, list[tuple[int, dict]]] = {}
    for i, spec in enumerate(specs):
        for need in spec.needs:
            if need.grid not in cache:
                rows = conn.execute(sa.select(jobs.c.id, jobs.c.config).where(jobs.c.grid == need.grid))
                cache[need.grid] = list(rows)
                if not cache[need.grid]:
                    raise SubmitError(f"needs.{need.name}: grid {need.grid!r} has no jobs; submit it first")
            found = [jid for jid, cfg in cache[need.grid]
                     if all(k in cfg and cfg[k] == v for k, v in need.match.items())]
            what = ", ".join(f"{k}={v}" for k, v in need.match.items())
            if not found:
                raise SubmitError(f"needs.{need.name}: no job of grid {need.grid!r} has {what}")
            if len(found) > 1:
                raise SubmitError(f"needs.{need.name}: {len(found)} jobs of grid {need.grid!r} have {what}; "
                                  "add keys to match or where so that exactly one does")
            out[(i, need.name)] = found[0]
    return out


@dataclass
class Claim:
    """A job a worker now holds: write only through the fence (id, worker, attempt)."""

    id: int
    grid: str
    experiment: str
    config: dict[str, Any]
    attempt: int
    max_attempts: int
    worker: str
    missing: list[str] = field(default_factory=list)  # needed artefacts their producers did not register
    restart: bool = False  # re-queued after it finished: run from scratch, not from the checkpoint

    @property
    def fence(self) -> tuple[int, str, int]:
        return (self.id, self.worker, self.attempt)


def _unmet_needs() -> sa.ColumnElement:
    dep = jobs.alias("dep")
    return sa.exists(sa.select(1).select_from(job_deps.join(dep, dep.c.id == job_deps.c.dep_id))
                     .where(job_deps.c.job_id == jobs.c.id, dep.c.status != "done"))


@functools.cache
def _statements(dialect_name: str) -> dict[str, sa.Executable]:
    """The hot-path statements, built once per dialect (building them costs more than running them)."""
    d = dialect.of(dialect_name)
    t = d.now_sql()
    lease = sa.bindparam("lease", type_=sa.Float)
    order = (jobs.c.priority.desc(), jobs.c.id)
    # Two candidates, tried in this order: a job whose worker vanished (lease expired, attempts
    # left), then the best queued job. Separate statements keep each one an index range scan.
    expired = (sa.select(jobs.c.id).where(jobs.c.status == "running", jobs.c.lease_until < t,
                                          jobs.c.attempt < jobs.c.max_attempts).order_by(*order).limit(1))
    queued = sa.select(jobs.c.id).where(jobs.c.status == "queued", ~_unmet_needs()).order_by(*order).limit(1)
    if d.row_locks:
        expired = expired.with_for_update(skip_locked=True, of=jobs)
        queued = queued.with_for_update(skip_locked=True, of=jobs)

    def take(pick):
        return (jobs.update().where(jobs.c.id == pick.scalar_subquery())
                .values(status="running", worker=sa.bindparam("worker"), device=sa.bindparam("device"),
                        attempt=jobs.c.attempt + 1, lease_until=t + lease, started=t, heartbeat=t, finished=None)
                .returning(jobs.c.id, jobs.c.grid, jobs.c.experiment, jobs.c.config, jobs.c.attempt,
                           jobs.c.max_attempts, jobs.c.needs, jobs.c.restart))

    fence = _fenced_params()
    holds = sa.select(jobs.c.id).where(fence)
    if d.row_locks:
        holds = holds.with_for_update()
    return {
        "take_expired": take(expired),
        "take_queued": take(queued),
        "holds": holds,
        "finish": jobs.update().where(fence).values(status="done", summary=sa.bindparam("summary", type_=sa.JSON),
                                                    provenance=sa.bindparam("provenance", type_=sa.JSON),
                                                    finished=t, lease_until=None, error=None),
        "beat": jobs.update().where(fence).values(lease_until=t + lease, heartbeat=t,
                                                  step=sa.bindparam("step", type_=sa.Integer),
                                                  total_steps=sa.bindparam("total", type_=sa.Integer)),
        "seen": slots.update().where(slots.c.id == sa.bindparam("f_worker")).values(last_seen=t),
    }


def _fenced_params() -> sa.ColumnElement:
    """The fence: the job is still running under this worker and attempt (bind with :func:`_fence_args`)."""
    return sa.and_(jobs.c.id == sa.bindparam("f_id"), jobs.c.worker == sa.bindparam("f_worker"),
                   jobs.c.attempt == sa.bindparam("f_attempt"), jobs.c.status == "running")


def _fence_args(fence: tuple[int, str, int]) -> dict[str, Any]:
    return {"f_id": fence[0], "f_worker": fence[1], "f_attempt": fence[2]}


def claim(eng: Engine, worker: str, device: str, lease_s: float) -> Claim | None:
    """Atomically take the best claimable job (queued, or running with an expired lease), or None."""
    with transaction(eng) as conn:
        return _claim(conn, worker, device, lease_s)


def _claim(conn: Connection, worker: str, device: str, lease_s: float) -> Claim | None:
    st, args = _statements(conn.dialect.name), {"worker": worker, "device": device, "lease": lease_s}
    row = conn.execute(st["take_expired"], args).first() or conn.execute(st["take_queued"], args).first()
    if row is None:
        return None
    cfg = dict(row.config)
    missing = []
    for name, dep in (row.needs or {}).items():  # parameter -> the producer job and its artefact's name
        art = dep.get("artefact", name)
        path = conn.execute(sa.select(artefacts.c.path)
                            .where(artefacts.c.job_id == dep["job"], artefacts.c.name == art)).scalar_one_or_none()
        if path is None:
            missing.append(f"needs.{name}: job {dep['job']} of grid {dep['grid']!r} registered no artefact {art!r}")
        cfg[name] = path
    return Claim(row.id, row.grid, row.experiment, cfg, row.attempt, row.max_attempts, worker, missing,
                 bool(row.restart))


def expire_lost(eng: Engine) -> int:
    """Fail running jobs whose lease expired on their last allowed attempt; returns how many."""
    with transaction(eng) as conn:
        t = now_sql(conn.dialect.name)
        res = conn.execute(jobs.update()
                           .where(jobs.c.status == "running", jobs.c.lease_until < t,
                                  jobs.c.attempt >= jobs.c.max_attempts)
                           .values(status="failed", finished=t,
                                   error="worker lost (lease expired) on the last allowed attempt"))
        return res.rowcount


def pending(eng: Engine) -> int:
    """Jobs that may still become claimable: running ones (a lease can expire) and claimable queued ones."""
    with read(eng) as conn:
        running = conn.execute(sa.select(sa.func.count()).where(jobs.c.status == "running")).scalar_one()
        queued = conn.execute(sa.select(sa.func.count())
                              .where(jobs.c.status == "queued", ~_unmet_needs())).scalar_one()
    return running + queued


def holds(conn: Connection, fence: tuple[int, str, int]) -> bool:
    """True while the fence still owns the job; on PostgreSQL it also locks the row for this transaction."""
    return conn.execute(_statements(conn.dialect.name)["holds"], _fence_args(fence)).first() is not None


def heartbeat(eng: Engine, fence, lease_s: float, step: int | None = None, total: int | None = None) -> bool:
    """Extend the lease and record progress; False when the job is no longer ours (taken over, cancelled)."""
    with transaction(eng) as conn:
        st = _statements(conn.dialect.name)
        # progress columns are 32-bit on PostgreSQL: a run of more steps still heartbeats
        step, total = (None if v is None else max(-(2**31), min(int(v), 2**31 - 1)) for v in (step, total))
        ok = conn.execute(st["beat"], {**_fence_args(fence), "lease": lease_s, "step": step,
                                       "total": total}).rowcount == 1
        conn.execute(st["seen"], {"f_worker": fence[1]})
        return ok


def write_metrics(conn: Connection, job_id: int, rows: list[tuple[str, int, float, float]]) -> None:
    """Upsert (key, step, value, wall) rows of one job: one row per (job, key, step), the latest wins."""
    conn.exec_driver_sql(dialect.of(conn).upsert_metrics_sql(), [(job_id, k, s, v, w) for k, s, v, w in rows])


def write_log(conn: Connection, job_id: int, attempt: int, text: str) -> None:
    conn.execute(job_logs.insert().values(job_id=job_id, attempt=attempt, text=text, wall=time.time()))


def finish(eng: Engine, fence, summary: dict | None, artefact_paths: dict[str, str] | None = None,
           claim_next: tuple[str, float] | None = None,
           provenance: dict | None = None) -> tuple[bool, Claim | None]:
    """Mark the job done with its summary (nothing is written if it is no longer ours).

    With ``claim_next=(device, lease_s)`` the same transaction also claims the
    worker's next job, halving the lock round-trips of short jobs. Returns
    (whether the job was still ours, the next claim or None).
    """
    with transaction(eng) as conn:
        ok = conn.execute(_statements(conn.dialect.name)["finish"],
                          {**_fence_args(fence), "summary": summary, "provenance": provenance}).rowcount == 1
        if ok:
            for name, path in (artefact_paths or {}).items():
                conn.execute(artefacts.delete().where(artefacts.c.job_id == fence[0], artefacts.c.name == name))
                conn.execute(artefacts.insert().values(job_id=fence[0], name=name, path=path))
        nxt = _claim(conn, fence[1], *claim_next) if claim_next else None
        return ok, nxt


def fail(eng: Engine, fence, error: str, provenance: dict | None = None) -> str | None:
    """Record a failure: back to the queue while attempts remain, else ``failed``. Returns the new status."""
    with transaction(eng) as conn:
        args = _fence_args(fence)
        row = conn.execute(sa.select(jobs.c.attempt, jobs.c.max_attempts).where(_fenced_params()), args).first()
        if row is None:
            return None
        status = "queued" if row.attempt < row.max_attempts else "failed"
        t = now_sql(conn.dialect.name)
        res = conn.execute(jobs.update().where(_fenced_params())
                           .values(status=status, error=error, finished=t, lease_until=None,
                                   provenance=provenance), args)
        return status if res.rowcount == 1 else None


def release(eng: Engine, fence, error: str | None = None) -> bool:
    """Put an interrupted job back in the queue without using up one of its attempts (``error``: why,
    when it was the machine's fault, kept on the job)."""
    with transaction(eng) as conn:
        values = {"status": "queued", "attempt": jobs.c.attempt - 1, "lease_until": None, "worker": None}
        if error:
            values["error"] = error
        return conn.execute(jobs.update().where(_fenced_params()).values(**values),
                            _fence_args(fence)).rowcount == 1


def select_ids(conn: Connection, grid: str | None, ids: Iterable[int] | None, statuses: Iterable[str]) -> list[int]:
    q = sa.select(jobs.c.id).where(jobs.c.status.in_(list(statuses)))
    if grid is not None:
        q = q.where(jobs.c.grid == grid)
    if ids:
        q = q.where(jobs.c.id.in_(list(ids)))
    return list(conn.execute(q.order_by(jobs.c.id)).scalars())


def requeue_ids(conn: Connection, ids: list[int], statuses=("failed", "cancelled")) -> int:
    """Queue the given jobs again from attempt 0. Failed and cancelled ones resume from their
    checkpoints; a finished one runs from scratch (``restart``: its worker ignores the checkpoint)
    and its old metrics, logs and artefacts are dropped, so the new run's replace them."""
    if not ids:
        return 0
    done = [] if "done" not in statuses else list(conn.execute(
        sa.select(jobs.c.id).where(jobs.c.id.in_(ids), jobs.c.status == "done")).scalars())
    n = conn.execute(jobs.update().where(jobs.c.id.in_(ids), jobs.c.status.in_(list(statuses)))
                     .values(status="queued", attempt=0, error=None, worker=None, lease_until=None,
                             finished=None)).rowcount
    if done:
        conn.execute(jobs.update().where(jobs.c.id.in_(done)).values(restart=True, summary=None))
        for t in (metrics, job_logs, artefacts):
            conn.execute(t.delete().where(t.c.job_id.in_(done)))
    return n


def clear_restart(eng: Engine, fence) -> bool:
    """The worker has discarded the old checkpoint of a restarted job: later attempts resume normally."""
    with transaction(eng) as conn:
        return conn.execute(jobs.update().where(_fenced_params()).values(restart=False),
                            _fence_args(fence)).rowcount == 1


def prioritize_ids(conn: Connection, ids: list[int], priority: int) -> int:
    """Set the priority of the given jobs (claims take the highest first, ties by id)."""
    if not ids:
        return 0
    return conn.execute(jobs.update().where(jobs.c.id.in_(ids)).values(priority=priority)).rowcount


def cancel_ids(conn: Connection, ids: list[int]) -> int:
    """Cancel queued or running jobs; a running job's worker notices at its next heartbeat."""
    if not ids:
        return 0
    t = now_sql(conn.dialect.name)
    return conn.execute(jobs.update().where(jobs.c.id.in_(ids), jobs.c.status.in_(["queued", "running"]))
                        .values(status="cancelled", finished=t, lease_until=None)).rowcount


def register_slot(eng: Engine, slot: str, host: str, pid: int, device: str) -> None:
    """Record a worker slot (``slot`` = host:pid) as started now; heartbeats update its ``last_seen``."""
    with transaction(eng) as conn:
        t = now(conn)
        conn.execute(slots.delete().where(slots.c.id == slot))
        conn.execute(slots.insert().values(id=slot, host=host, pid=pid, device=device, started=t, last_seen=t))
