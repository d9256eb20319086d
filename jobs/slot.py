"""One worker slot: a process that claims jobs one at a time and runs them.

Started by ``python -m jobs.worker`` (one per CPU share or GPU). It can be run
by hand too: ``python -m jobs.slot --db URL --device cpu``.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import sys
import threading
import time
import traceback
from contextlib import contextmanager
from pathlib import Path

import sqlalchemy as sa

from rpp.experiments import Interrupted, get

from . import provenance, queue
from . import dialect
from .db import DamagedDatabase, DatabaseError, damaged_message, database_id, engine, is_damaged, transaction
from .joblogger import JobLogger, StorageUnavailable, storage_error

MAX_LOG_BYTES = 8 << 20  # per attempt kept in the database
PROGRESS_S = float(os.environ.get("JOBS_PROGRESS_S", 30))  # seconds between progress lines in a job's log
FAULT_PAUSE_S = float(os.environ.get("JOBS_FAULT_PAUSE_S", 30))  # after a machine fault (disk full, ...)
EXIT_DATABASE_LOST = 3  # the slot's database was deleted, replaced or damaged: jobs.worker must not restart it


def _damage(e: BaseException | None) -> BaseException | None:
    """The error in ``e``'s chain that says the database files are damaged, if any."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if is_damaged(e):
            return e
        e = e.__cause__ or e.__context__
    return None


def _machine_fault(e: BaseException, eng) -> str | None:
    """A one-line description when ``e`` is the machine's fault (a full disk, a database that cannot be
    written), not the job's; None otherwise."""
    import errno

    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT):
            return f"disk full: {e.filename or e.strerror}"
        if isinstance(e, (sa.exc.OperationalError, sa.exc.InterfaceError)):
            return storage_error(e, eng)
        e = e.__cause__ or e.__context__
    return None


def _append(path: Path, text: str) -> None:
    """Append to a job's log file through a descriptor of our own (fds 1 and 2 point there too)."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, text.encode())
    finally:
        os.close(fd)


def _sqlite_file(eng) -> Path | None:
    return dialect.of(eng).file(eng)


def _identity(path: Path | None):
    if path is None:
        return None
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino)


class Slot:
    """Claims and runs jobs until stopped, out of work (``until_empty``) or at ``max_jobs``."""

    def __init__(self, url: str | None, device: str = "cpu", lease_s: float = 60.0, runs_dir: str = "runs",
                 until_empty: bool = False, max_jobs: int | None = None, poll_s: float = 1.0,
                 progress: bool | None = None, index: int = 0, flush_s: float = 2.0,
                 threads: int | None = None):
        self.eng = engine(url)
        self.db_file = _sqlite_file(self.eng)  # what this slot holds open, taken at once after opening it
        self.db_identity = _identity(self.db_file)
        # Results depend on the intra-op thread count: pin it, and record it with every job.
        self.threads = provenance.pin_threads(threads or provenance.default_threads())
        self.record = provenance.record(_local_device(device), self.threads)
        self.db_id = database_id(self.eng)[:12]  # run dirs are per database: RUNS_DIR/DB_ID/JOB_ID
        self.device = device
        self.lease_s = lease_s
        self.runs_dir = Path(runs_dir)
        self.until_empty = until_empty
        self.max_jobs = max_jobs
        self.poll_s = poll_s
        self.flush_s = flush_s
        self.index = index
        self.host = socket.gethostname()
        self.worker = f"{self.host}:{os.getpid()}"
        self.stop = threading.Event()
        # Our own terminal output goes to a copy of stderr: fds 1 and 2 are
        # pointed at each job's log file while the job runs.
        self.term = os.fdopen(os.dup(2), "w", buffering=1)
        self.progress = self.term.isatty() if progress is None else progress
        self.jobs_done = 0
        self.next_claim: queue.Claim | None = None  # claimed together with the last job's finish
        self.db_lost: str | None = None
        self.backoff = 0.0
        self.beat = _Heartbeat(self)

    def database_gone(self) -> bool:
        """True (and said once) when the SQLite file this slot holds open is no longer the file at its
        path: deleted, or replaced. Writing on would put every result into an unlinked file."""
        if self.db_file is None or self.db_lost:
            return bool(self.db_lost)
        # (an identity of None: the file was already gone when this slot looked, just after opening it)
        if self.db_identity is None or _identity(self.db_file) != self.db_identity:
            self.db_lost = (f"the database file {self.db_file} was deleted or replaced under this worker; "
                            "it stops claiming jobs")
            self.say(f"error: {self.db_lost}")
            self.stop.set()
            return True
        return False

    def database_damaged(self, e: BaseException) -> bool:
        """True (and said once) when ``e`` says the database is damaged: writing on would bury the
        damage under new rows, and no retry mends it, so the slot stops claiming."""
        hit = _damage(e)
        if hit is None:
            return False
        if not self.db_lost:
            where = str(self.db_file) if self.db_file else self.eng.url.render_as_string(hide_password=True)
            self.db_lost = f"{damaged_message(where, hit)}; it stops claiming jobs"
            self.say(f"error: {self.db_lost}")
            self.stop.set()
        return True

    def say(self, text: str) -> None:
        print(f"[{time.strftime('%H:%M:%S')} {self.worker} {self.device}] {text}", file=self.term, flush=True)

    def run(self) -> int:
        queue.register_slot(self.eng, self.worker, self.host, os.getpid(), self.device)
        last_sweep = 0.0
        while not self.stop.is_set():
            if self.max_jobs is not None and self.jobs_done >= self.max_jobs:
                break
            if self.database_gone():
                break
            try:
                claim, self.next_claim = self.next_claim or queue.claim(self.eng, self.worker, self.device,
                                                                        self.lease_s), None
                if claim is None:
                    if time.monotonic() - last_sweep > 5:
                        queue.expire_lost(self.eng)
                        last_sweep = time.monotonic()
                    if self.until_empty and queue.pending(self.eng) == 0:
                        break
            except sa.exc.DBAPIError as e:
                if self.database_damaged(e):
                    break
                if not isinstance(e, sa.exc.OperationalError):
                    raise
                # database restarting or unreachable: retry
                self.say(f"database error, retrying in 5 s: {str(e.orig or e).strip().splitlines()[0]}")
                self.stop.wait(5)
                continue
            if claim is None:
                self.stop.wait(self.poll_s)
                continue
            self.run_job(claim)
            self.jobs_done += 1
            if self.backoff:  # a storage fault just interrupted a job: give the machine a moment
                self.stop.wait(self.backoff)
                self.backoff = 0.0
        if self.next_claim is not None and not self.db_lost:  # claimed with the last finish, but we are stopping
            queue.release(self.eng, self.next_claim.fence)
        return EXIT_DATABASE_LOST if self.db_lost else 0

    def _storage_retry(self, label: str, write, limit_s: float = 600.0):
        """``write()``, retried with backoff while the database cannot be written (full disk, down),
        one line when that starts; None if it never could within ``limit_s``."""
        delay, start, said = 2.0, time.monotonic(), False
        while True:
            try:
                return write()
            except (sa.exc.DBAPIError, StorageUnavailable) as e:
                if self.database_damaged(e):
                    return None
                if not isinstance(e, (sa.exc.OperationalError, sa.exc.InterfaceError, StorageUnavailable)):
                    raise
                if time.monotonic() - start > limit_s:
                    self.say(f"{label}: giving up writing after {limit_s:.0f} s: {storage_error(e, self.eng)}")
                    return None
                if not said:
                    self.say(f"{label}: {storage_error(e, self.eng)}; retrying")
                    said = True
                time.sleep(delay)
                delay = min(delay * 2, 30.0)

    def _refuse(self, claim: queue.Claim, error: str) -> None:
        """Fail a job this slot cannot run, without running it."""
        queue.fail(self.eng, claim.fence, error)
        self.say(f"job {claim.id} failed: {error}")

    def run_job(self, claim: queue.Claim) -> None:
        try:
            exp = get(claim.experiment)
        except KeyError as e:
            return self._refuse(claim, e.args[0])
        unknown = sorted(set(claim.config) - set(exp.params) - {"seed"})
        if unknown:  # submitted by newer code: this worker would run the job without those settings
            return self._refuse(claim, f"this worker's experiment {claim.experiment!r} has no parameter "
                                       f"{', '.join(map(repr, unknown))}: the job was submitted by newer code; "
                                       "restart the workers on it, then jobs.requeue the job")
        if claim.missing:
            return self._refuse(claim, "; ".join(claim.missing))
        run_dir = self.runs_dir / self.db_id / str(claim.id)
        run_dir.mkdir(parents=True, exist_ok=True)
        if claim.restart:  # a finished job run again: from scratch, not from its final checkpoint
            import shutil

            shutil.rmtree(run_dir / "checkpoint", ignore_errors=True)
            queue.clear_restart(self.eng, claim.fence)
        log = JobLogger(self.eng, claim, run_dir, device=_local_device(self.device),
                        allow_nan=exp.allow_nan, stop=self.stop, flush_s=self.flush_s)
        log_path = run_dir / f"attempt-{claim.attempt}.log"
        label = f"job {claim.id} ({claim.grid}, attempt {claim.attempt}/{claim.max_attempts})"
        if not self.progress:
            self.say(f"{label} started")
        t0 = time.monotonic()
        outcome, detail, machine_fault = "done", None, None
        with _capture(log_path):
            self.beat.attach(claim, log, log_path)
            try:
                # a job queued before a parameter existed runs with its default (the old behaviour)
                summary = exp.run(exp.complete(claim.config), log)
                _append(log_path, f"[{time.strftime('%H:%M:%S')}] step {(log.step or 0) + 1}/{log.total or '?'}: "
                                  f"returned {json.dumps(_jsonable(summary))[:400]}\n")
                if self._storage_retry(label, log.drain) is None:  # every metric row in before the result
                    outcome = "unwritten"
                elif log.lost.is_set():
                    outcome = "lost"
                elif self.stop.is_set():
                    outcome = "interrupted"
            except Interrupted:
                outcome = "interrupted"
            except BaseException as e:  # noqa: BLE001 - a job's failure must not kill the worker
                if isinstance(e, KeyboardInterrupt):
                    self.stop.set()
                    outcome = "interrupted"
                else:
                    outcome, detail = "failed", traceback.format_exc()
                    machine_fault = _machine_fault(e, self.eng)
                    traceback.print_exc()
                    self.database_damaged(e)
                try:
                    log.flush()
                except Exception:  # noqa: BLE001
                    traceback.print_exc()
            finally:
                self.beat.detach()
        dt = time.monotonic() - t0
        if self.database_gone():
            where = run_dir / "checkpoint"
            self.say(f"{label}: not recorded: {self.db_lost}. Its output is in {log_path}"
                     + (f" and its checkpoint in {where}" if any(where.glob("checkpoint*")) else "")
                     + (f"; its summary was {json.dumps(_jsonable(summary))[:500]}" if outcome == "done" else ""))
            return
        if outcome == "failed" and machine_fault is not None:
            # the machine's fault, not the job's: back to the queue without using up an attempt
            outcome, detail = "interrupted", None
            self.say(f"{label}: {machine_fault}; re-queued without using an attempt, pausing {FAULT_PAUSE_S:.0f} s")
            self.backoff = FAULT_PAUSE_S
        if outcome == "unwritten":
            self.say(f"{label}: its metrics could not be written; its output is in {log_path}; it stays "
                     "running and is retried once its lease expires")
            return
        if outcome == "done":
            more = not self.stop.is_set() and (self.max_jobs is None or self.jobs_done + 1 < self.max_jobs)
            res = self._storage_retry(label, lambda: queue.finish(
                self.eng, claim.fence, _jsonable(summary), log.artefacts,
                (self.device, self.lease_s) if more else None, self.record))
            if res is None:
                self.say(f"{label}: its result could not be written; its output is in {log_path}, its summary "
                         f"was {json.dumps(_jsonable(summary))[:500]}")
                return
            ok, self.next_claim = res
            if not ok:
                outcome = "lost"
        elif outcome == "failed":
            status = self._storage_retry(label, lambda: queue.fail(self.eng, claim.fence, detail, self.record))
            outcome = "lost" if status is None else ("failed, will retry" if status == "queued" else "failed")
        elif outcome == "interrupted":
            released = self._storage_retry(label, lambda: queue.release(self.eng, claim.fence, machine_fault))
            outcome = "interrupted, re-queued" if released else "lost"
        if outcome == "lost":
            outcome = "lost its lease (taken over or cancelled); nothing more written"
        last = f": {detail.strip().splitlines()[-1]}" if detail else ""
        if outcome != "done" or not self.progress:
            self.say(f"{label} {outcome} in {dt:.1f}s{last}")


class _Heartbeat:
    """One thread per slot: renews the current job's lease, reports progress, uploads its output."""

    def __init__(self, slot: Slot):
        self.slot = slot
        self.period = max(0.2, min(slot.lease_s / 4, 10.0))
        self.lock = threading.Lock()  # held while working on the current job
        self.wake = threading.Event()
        self.job: tuple[queue.Claim, JobLogger, Path] | None = None
        self.offset = 0
        self.bar = None
        self.last_line = 0.0
        self.last_progress = 0.0
        threading.Thread(target=self._loop, daemon=True, name="heartbeat").start()

    def attach(self, claim: queue.Claim, log: JobLogger, log_path: Path) -> None:
        with self.lock:
            self.job, self.offset, self.last_line = (claim, log, log_path), 0, time.monotonic()
            self.last_progress = time.monotonic() - PROGRESS_S + self.period  # a first line soon

    def detach(self) -> None:
        """Stop working on the current job; after this returns nothing more is written for it."""
        sys.stdout.flush()
        sys.stderr.flush()
        with self.lock:
            try:
                if not self.slot.db_lost:
                    self.upload()
            except sa.exc.DBAPIError as e:  # the log file stays; the next attempt's upload is separate
                if not self.slot.database_damaged(e):
                    print(f"uploading the job's log failed: {storage_error(e, self.slot.eng)}", file=sys.stderr)
            self.job = None
            if self.bar is not None:
                self.bar.close()
                self.bar = None

    def _loop(self) -> None:
        while True:
            time.sleep(self.period)
            with self.lock:
                if self.job is None:
                    continue
                claim, log, _ = self.job
                if self.slot.database_gone():  # the job checkpoints at its next step and stops
                    continue
                try:
                    if not queue.heartbeat(self.slot.eng, claim.fence, self.slot.lease_s, log.step, log.total):
                        log.lost.set()
                        continue
                    self._progress_line(log, self.job[2])
                    self.upload()
                except Exception as e:  # noqa: BLE001 - a flaky database must not kill the job; the lease decides
                    if self.slot.database_damaged(e):
                        continue  # the job checkpoints at its next step and stops
                    print(f"heartbeat failed: {e}", file=sys.stderr)
                self._show(claim, log)

    def _progress_line(self, log, log_path: Path) -> None:
        """Every PROGRESS_S, a line in the job's own log (so ``jobs.logs`` and ``--follow`` show it)."""
        if time.monotonic() - self.last_progress < PROGRESS_S or log.step is None:
            return
        self.last_progress = time.monotonic()
        metrics = " ".join(f"{k}={v:.4g}" for k, v in list(log.latest.items())[:8])
        line = f"[{time.strftime('%H:%M:%S')}] step {log.step + 1}/{log.total or '?'} {metrics}\n"
        _append(log_path, line)

    def _show(self, claim, log) -> None:
        if not self.slot.progress:
            if time.monotonic() - self.last_line > 60:
                self.last_line = time.monotonic()
                self.slot.say(f"job {claim.id} at step {log.step}/{log.total or '?'}")
            return
        if log.step is None:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=log.total, desc=f"job {claim.id}", position=self.slot.index,
                            file=self.slot.term, leave=False, dynamic_ncols=True)
        self.bar.total = log.total
        self.bar.n = log.step + 1
        self.bar.refresh()

    def upload(self) -> None:
        """Copy new output of the job's log file into the database (fenced). Call with the lock held."""
        if self.job is None:
            return
        claim, _, log_path = self.job
        try:
            size = log_path.stat().st_size
        except OSError:
            return
        if size <= self.offset or self.offset >= MAX_LOG_BYTES:
            return
        with open(log_path, "rb") as f:
            f.seek(self.offset)
            chunk = f.read(min(size, MAX_LOG_BYTES) - self.offset)
        text = chunk.decode("utf-8", "replace")
        if self.offset + len(chunk) >= MAX_LOG_BYTES:
            text += f"\n[log truncated at {MAX_LOG_BYTES} bytes; the full file is {log_path}]\n"
        with transaction(self.slot.eng) as conn:
            if queue.holds(conn, claim.fence):
                queue.write_log(conn, claim.id, claim.attempt, text)
                self.offset += len(chunk)


@contextmanager
def _capture(path: Path):
    """Point fds 1 and 2 (Python and C output alike) at ``path`` for the duration."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    try:
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for f in (fd, *saved):
            os.close(f)


def _local_device(device: str) -> str:
    # CUDA_VISIBLE_DEVICES holds the one physical GPU: inside this process it is cuda:0
    return "cuda:0" if device.startswith("cuda") else device


def _jsonable(summary):
    import json

    if summary is None:
        return None
    return json.loads(json.dumps(summary, default=float))


def _stop_with_parent() -> None:
    """Ask Linux for a SIGTERM when our parent (jobs.worker) dies, so a killed supervisor's slots
    checkpoint and re-queue their jobs instead of running on unsupervised."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the parent died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jobs.slot", description=__doc__)
    ap.add_argument("--db")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--lease", type=float, default=60.0)
    ap.add_argument("--runs-dir", default=os.environ.get("JOBS_RUNS_DIR", "runs"))
    ap.add_argument("--until-empty", action="store_true")
    ap.add_argument("--max-jobs", type=int)
    ap.add_argument("--poll", type=float, default=1.0)
    ap.add_argument("--flush", type=float, default=2.0)
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--threads", type=int, help="torch CPU threads (default: $RPP_THREADS, $OMP_NUM_THREADS, torch's)")
    ap.add_argument("--progress", choices=["auto", "on", "off"], default="auto")
    args = ap.parse_args(argv)
    for name, value, low in (("--lease", args.lease, 0), ("--poll", args.poll, 0), ("--flush", args.flush, 0)):
        if not value > low:
            ap.error(f"{name} must be > {low}")
    for name, value in (("--max-jobs", args.max_jobs), ("--threads", args.threads)):
        if value is not None and value < 1:
            ap.error(f"{name} must be >= 1")
    progress = {"auto": None, "on": True, "off": False}[args.progress]
    try:
        slot = Slot(args.db, args.device, args.lease, args.runs_dir, args.until_empty, args.max_jobs,
                    args.poll, progress, args.index, args.flush, args.threads)
    except DatabaseError as e:
        print(f"jobs.slot: error: {e}", file=sys.stderr)
        return EXIT_DATABASE_LOST if isinstance(e, DamagedDatabase) else 1

    sigints, stopping = 0, False

    def _stop(signum, _frame):
        # A handler runs between any two bytecodes of the main thread, even inside another call
        # of itself (Ctrl-C gives us SIGINT from the terminal and SIGTERM from jobs.worker at
        # once). Event.set() holds a lock that a nested set() would wait for forever: set it once.
        nonlocal sigints, stopping
        if signum == signal.SIGINT:
            sigints += 1
            if sigints > 1:  # a second Ctrl-C: stop at once, without a checkpoint
                raise KeyboardInterrupt
        if not stopping:
            stopping = True
            slot.stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    _stop_with_parent()
    try:
        return slot.run()
    except DatabaseError as e:
        slot.say(f"error: {e}")
        return 1


if __name__ == "__main__":
    sys.exit(main())
