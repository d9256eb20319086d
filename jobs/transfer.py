"""Move finished runs between databases: an export file, read back whole before anything is written.

An export is gzip-compressed JSON Lines: a header, one line per job (its row, every metric row, its
log, its artefact manifest) and an end line with the counts, so that a truncated or damaged file is
detected before an import writes anything. An SQLite database file can be imported directly too.

Jobs are identified across databases by their canonical config hash, never by id. Importing:
- a job not in the target is added;
- a job the target has queued, cancelled or failed is replaced by a finished one from the file;
- a job both have finished with the same summary is left as it is (importing twice changes nothing);
- a job both have finished with different summaries is a conflict: reported, and nothing is written
  unless ``keep="ours"`` (leave the target's) or ``keep="theirs"`` (take the file's).
"""
from __future__ import annotations

import gzip
import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np
import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

from . import queue
from . import dialect
from .db import artefacts, database_id, job_deps, job_logs, jobs, metrics, read, transaction

FORMAT = "rpp-jobs-export"
VERSION = 1
FINISHED = ("done", "failed")
# job columns carried by an export (id is local; needs is rewritten in terms of hashes)
JOB_FIELDS = ("grid", "experiment", "config", "config_hash", "status", "priority", "attempt", "max_attempts",
              "worker", "device", "created", "started", "finished", "step", "total_steps", "error", "summary",
              "provenance")
_RANK = {"queued": 0, "cancelled": 0, "running": 1, "failed": 2, "done": 3}


class TransferError(ValueError):
    """An export file or database cannot be read, or an import cannot be applied; nothing was written."""


# --- reading a database ---------------------------------------------------------------------------
def has_jobs(eng: Engine, grids: Iterable[str] | None = None, statuses: Iterable[str] = FINISHED) -> bool:
    """Whether :func:`records` would yield anything."""
    with read(eng) as conn:
        q = sa.select(jobs.c.id).where(jobs.c.status.in_(list(statuses))).limit(1)
        if grids:
            q = q.where(jobs.c.grid.in_(list(grids)))
        return conn.execute(q).first() is not None


def records(eng: Engine, grids: Iterable[str] | None = None, statuses: Iterable[str] = FINISHED,
            thin: int | None = None) -> Iterator[dict]:
    """One record per matching job of ``eng``, in id order (see the module docstring for the fields).

    ``thin``: keep at most this many rows per (job, metric key), evenly spaced, first and last included.
    """
    grids = list(grids) if grids else None
    with read(eng) as conn:
        q = sa.select(jobs).where(jobs.c.status.in_(list(statuses))).order_by(jobs.c.id)
        if grids:
            q = q.where(jobs.c.grid.in_(grids))
        rows = [dict(r._mapping) for r in conn.execute(q)]
        hash_of = dict(conn.execute(sa.select(jobs.c.id, jobs.c.config_hash)).all())
        for row in rows:
            jid = row["id"]
            m = conn.execute(sa.select(metrics.c.key, metrics.c.step, metrics.c.value, metrics.c.wall)
                             .where(metrics.c.job_id == jid).order_by(metrics.c.key, metrics.c.step)).all()
            logs = conn.execute(sa.select(job_logs.c.attempt, job_logs.c.text, job_logs.c.wall)
                                .where(job_logs.c.job_id == jid).order_by(job_logs.c.id)).all()
            arts = conn.execute(sa.select(artefacts.c.name, artefacts.c.path)
                                .where(artefacts.c.job_id == jid).order_by(artefacts.c.name)).all()
            rec = {"type": "job", **{k: row[k] for k in JOB_FIELDS}}
            rec["needs"] = {name: {"grid": d.get("grid"), "artefact": d.get("artefact", name),
                                   "job_hash": hash_of.get(d.get("job"))}
                            for name, d in (row["needs"] or {}).items()} or None
            rec["metrics"] = _thin([list(r) for r in m], thin)
            rec["logs"] = [list(r) for r in logs]
            rec["artefacts"] = [list(r) for r in arts]
            yield rec


def _thin(rows: list[list], keep: int | None) -> list[list]:
    if not keep or not rows:
        return rows
    out, start = [], 0
    while start < len(rows):
        end = start
        while end < len(rows) and rows[end][0] == rows[start][0]:
            end += 1
        n = end - start
        if n <= keep:
            out += rows[start:end]
        else:
            idx = np.unique(np.round(np.linspace(0, n - 1, keep)).astype(int))
            out += [rows[start + i] for i in idx]
        start = end
    return out


# --- export files -----------------------------------------------------------------------------------
def write_file(path: str | Path, recs: Iterable[dict], source: str | None = None) -> tuple[int, int]:
    """Write an export file atomically (a temporary file renamed into place); returns (jobs, metric rows)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    n_jobs = n_rows = 0
    try:
        with gzip.open(tmp, "wt", encoding="utf-8") as f:
            f.write(json.dumps({"type": "header", "format": FORMAT, "version": VERSION, "source": source}) + "\n")
            for rec in recs:
                f.write(json.dumps(rec, allow_nan=True) + "\n")
                n_jobs += 1
                n_rows += len(rec["metrics"])
            f.write(json.dumps({"type": "end", "jobs": n_jobs, "metrics": n_rows}) + "\n")
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return n_jobs, n_rows


def read_source(path: str | Path) -> list[dict]:
    """Every job record of an export file or an SQLite database file, checked whole; TransferError if not."""
    path = Path(path)
    if not path.is_file():
        raise TransferError(f"{path}: no such file")
    with open(path, "rb") as f:
        head = f.read(16)
    if head.startswith(b"SQLite format 3"):
        from .db import engine

        try:
            eng = engine(f"sqlite:///{path.resolve()}", readers_ok=True)
            return list(records(eng))
        except (sa.exc.SQLAlchemyError, RuntimeError) as e:
            raise TransferError(f"{path}: cannot read the database: {str(e).splitlines()[0]}") from None
    if not head.startswith(b"\x1f\x8b"):
        raise TransferError(f"{path}: not an export file (gzip JSON Lines) or an SQLite database")
    out: list[dict] = []
    header = end = None
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            for lineno, line in enumerate(f, 1):
                if end is not None:
                    raise TransferError(f"{path}: line {lineno}: data after the end record")
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError as e:
                    raise TransferError(f"{path}: line {lineno}: damaged ({e.msg})") from None
                kind = rec.get("type") if isinstance(rec, dict) else None
                if lineno == 1:
                    if kind != "header" or rec.get("format") != FORMAT:
                        raise TransferError(f"{path}: not an rpp jobs export (no header)")
                    if rec.get("version") != VERSION:
                        raise TransferError(f"{path}: export format version {rec.get('version')}, "
                                            f"this rpp reads version {VERSION}")
                    header = rec
                elif kind == "job":
                    _check_record(path, lineno, rec)
                    out.append(rec)
                elif kind == "end":
                    end = rec
                else:
                    raise TransferError(f"{path}: line {lineno}: unknown record")
    except (EOFError, gzip.BadGzipFile, zlib.error, OSError, UnicodeDecodeError) as e:
        raise TransferError(f"{path}: truncated or damaged ({type(e).__name__}: {e})") from None
    if header is None:
        raise TransferError(f"{path}: empty file")
    if end is None:
        raise TransferError(f"{path}: truncated (no end record after {len(out)} jobs)")
    rows = sum(len(r["metrics"]) for r in out)
    if end.get("jobs") != len(out) or end.get("metrics") != rows:
        raise TransferError(f"{path}: damaged: the end record counts {end.get('jobs')} jobs and "
                            f"{end.get('metrics')} metric rows, the file holds {len(out)} and {rows}")
    return out


def _check_record(path, lineno, rec) -> None:
    missing = [k for k in (*JOB_FIELDS, "metrics", "logs", "artefacts") if k not in rec]
    if missing:
        raise TransferError(f"{path}: line {lineno}: job record lacks {', '.join(missing)}")
    if rec["status"] not in _RANK:
        raise TransferError(f"{path}: line {lineno}: unknown status {rec['status']!r}")
    if not isinstance(rec["config"], dict) or not isinstance(rec["config_hash"], str):
        raise TransferError(f"{path}: line {lineno}: bad config or config_hash")


# --- importing -----------------------------------------------------------------------------------------
@dataclass
class ImportReport:
    added: int = 0
    replaced: int = 0
    unchanged: int = 0
    kept: int = 0  # the target's job was as far or further along (or a conflict resolved as ours)
    metric_rows: int = 0
    conflicts: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        text = (f"{self.added} jobs added, {self.replaced} replaced, {self.unchanged} unchanged, "
                f"{self.kept} kept as they were; {self.metric_rows} metric rows written")
        return text


def _canon(value: Any) -> str:
    return json.dumps(value, sort_keys=True, allow_nan=True)


def _describe(rec: dict) -> str:
    cfg = rec["config"]
    keys = [k for k in ("env", "dataset", "model", "variant", "seed") if k in cfg]
    what = ", ".join(f"{k}={cfg[k]}" for k in keys)
    return f"job {rec['config_hash'][:12]} (grid {rec['grid']}{', ' + what if what else ''})"


def _summary_diff(ours: dict | None, theirs: dict | None) -> str:
    ours, theirs = ours or {}, theirs or {}
    for k in sorted(set(ours) | set(theirs)):
        if _canon(ours.get(k)) != _canon(theirs.get(k)):
            return f"summary.{k} is {ours.get(k)!r} here and {theirs.get(k)!r} in the file"
    return "summaries differ"


def import_records(eng: Engine, recs: list[dict], keep: str | None = None, source: str = "the file") -> ImportReport:
    """Merge ``recs`` into ``eng`` in one transaction (see the module docstring); ``keep`` in None, ours, theirs.

    Raises TransferError, writing nothing, when there are conflicts and ``keep`` is None.
    """
    if keep not in (None, "ours", "theirs"):
        raise ValueError(f"keep must be None, 'ours' or 'theirs', not {keep!r}")
    report = ImportReport()
    seen: set[str] = set()
    for rec in recs:
        if rec["config_hash"] in seen:
            raise TransferError(f"{source}: {_describe(rec)} appears twice")
        seen.add(rec["config_hash"])
    with transaction(eng) as conn:
        dialect.of(conn).serialise(conn, "submit")  # as jobs.submit: imports and submits must not race
        local = {h: (jid, st, summ) for h, jid, st, summ in _local(conn, list(seen))}
        plan: list[tuple[str, dict, int | None]] = []  # ("add" | "replace", record, local id)
        for rec in recs:
            h = rec["config_hash"]
            if h not in local:
                plan.append(("add", rec, None))
                continue
            jid, status, summary = local[h]
            if status == "running":
                report.kept += 1
                report.notes.append(f"{_describe(rec)} is running here (job {jid}): left alone")
            elif status == rec["status"] == "done":
                if _canon(summary) == _canon(rec["summary"]):
                    report.unchanged += 1
                elif keep == "theirs":
                    plan.append(("replace", rec, jid))
                elif keep == "ours":
                    report.kept += 1
                else:
                    report.conflicts.append(f"conflict: {_describe(rec)}, job {jid} here: "
                                            f"{_summary_diff(summary, rec['summary'])}")
            elif _RANK[rec["status"]] > _RANK[status] or (keep == "theirs" and rec["status"] != status):
                plan.append(("replace", rec, jid))
            elif status == rec["status"]:
                report.unchanged += 1
            else:
                report.kept += 1
        if report.conflicts:
            raise _Conflicts(report)
        for action, rec, jid in plan:
            if action == "add":
                jid = conn.execute(jobs.insert().values(**{k: rec[k] for k in JOB_FIELDS}, lease_until=None)
                                   .returning(jobs.c.id)).scalar_one()
                report.added += 1
            else:
                conn.execute(jobs.update().where(jobs.c.id == jid)
                             .values(**{k: rec[k] for k in JOB_FIELDS if k not in ("config", "config_hash")},
                                     lease_until=None))
                for t in (metrics, job_logs, artefacts):
                    conn.execute(t.delete().where(t.c.job_id == jid))
                report.replaced += 1
            rows = [(k, s, v, w) for k, s, v, w in rec["metrics"]]
            for i in range(0, len(rows), 5000):
                queue.write_metrics(conn, jid, rows[i:i + 5000])
            report.metric_rows += len(rows)
            if rec["logs"]:
                conn.execute(job_logs.insert(), [{"job_id": jid, "attempt": a, "text": t, "wall": w}
                                                 for a, t, w in rec["logs"]])
            if rec["artefacts"]:
                conn.execute(artefacts.insert(), [{"job_id": jid, "name": n, "path": p} for n, p in rec["artefacts"]])
            rec["_local_id"] = jid
        _link_needs(conn, [r for _, r, _ in plan])
    dialect.of(eng).settle(eng)  # leave an SQLite file whole (no pending log): it may be committed or copied
    return report


class _Conflicts(TransferError):
    def __init__(self, report: ImportReport):
        super().__init__(f"{len(report.conflicts)} conflicting job(s); nothing was written")
        self.report = report


def _local(conn: Connection, hashes: list[str]):
    out = []
    for i in range(0, len(hashes), 500):
        out += conn.execute(sa.select(jobs.c.config_hash, jobs.c.id, jobs.c.status, jobs.c.summary)
                            .where(jobs.c.config_hash.in_(hashes[i:i + 500]))).all()
    return out


def _link_needs(conn: Connection, recs: list[dict]) -> None:
    """Point imported jobs' ``needs`` at the target's copies of their producers (by hash)."""
    with_needs = [r for r in recs if r.get("needs")]
    if not with_needs:
        return
    hashes = {d["job_hash"] for r in with_needs for d in r["needs"].values() if d.get("job_hash")}
    ids = {h: jid for h, jid, _, _ in _local(conn, list(hashes))}
    for r in with_needs:
        jid = r["_local_id"]
        needs, deps = {}, []
        for name, d in r["needs"].items():
            dep = ids.get(d.get("job_hash"))
            needs[name] = {"grid": d.get("grid"), "job": dep, "artefact": d.get("artefact", name)}
            if dep is not None:
                deps.append({"job_id": jid, "name": name, "dep_id": dep})
        conn.execute(jobs.update().where(jobs.c.id == jid).values(needs=needs))
        conn.execute(job_deps.delete().where(job_deps.c.job_id == jid))
        if deps:
            conn.execute(job_deps.insert(), deps)


def source_name(eng: Engine) -> str:
    try:
        return database_id(eng)
    except Exception:  # noqa: BLE001
        return "unknown"
