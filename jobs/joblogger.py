"""The ``log`` a job's experiment writes to: buffered, fenced metric writes into the database."""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import sqlalchemy as sa
from sqlalchemy.engine import Engine

from rpp.experiments import Logger

from . import queue
from . import dialect
from .db import transaction


class JobLogger(Logger):
    """Buffers metrics and writes them in batches, at most every ``flush_s`` seconds and at the end.

    Every batch is written in one transaction that first checks the fence; once
    the job is no longer ours (lease taken over, cancelled) nothing more is
    written and :meth:`should_stop` turns True.
    """

    def __init__(self, eng: Engine, claim: queue.Claim, run_dir: Path, device: str, allow_nan=(),
                 stop: threading.Event | None = None, flush_s: float = 2.0):
        super().__init__(run_dir / "checkpoint", device, allow_nan)
        self.eng = eng
        self.claim = claim
        self.run_dir = run_dir
        self.flush_s = flush_s
        self.stop_event = stop or threading.Event()
        self.lost = threading.Event()
        self.artefacts: dict[str, str] = {}
        self._buffer: list[tuple[str, int, float, float]] = []
        self.latest: dict[str, float] = {}  # the last value of every metric (for progress lines)
        self.pending_error: str | None = None  # the database could not take the last flush
        self._last_flush = time.monotonic()
        self._lock = threading.Lock()

    def _record(self, step, scalars):
        self.latest.update(scalars)
        wall = time.time()
        self._buffer.extend((k, step, v, wall) for k, v in scalars.items())
        if time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows. When the database cannot be written (a full disk, a database that
        is down) the rows stay buffered, one line says so, and the next flush tries again: the job is
        not failed for the machine's fault. Checkpoints wait until the rows are written."""
        with self._lock:
            rows, self._buffer = self._buffer, []
            self._last_flush = time.monotonic()
            if not rows or self.lost.is_set():
                return
            try:
                with transaction(self.eng) as conn:
                    if not queue.holds(conn, self.claim.fence):
                        self.lost.set()
                        return
                    for i in range(0, len(rows), 5000):
                        queue.write_metrics(conn, self.claim.id, rows[i:i + 5000])
            except (sa.exc.OperationalError, sa.exc.InterfaceError) as e:
                self._buffer = rows + self._buffer
                if not self.pending_error:
                    print(f"warning: {storage_error(e, self.eng)}; {len(self._buffer)} metric rows kept in memory, "
                          "retrying", file=sys.stderr, flush=True)
                self.pending_error = storage_error(e, self.eng)
                return
            if self.pending_error:
                print("the database can be written again; the buffered metric rows are in", file=sys.stderr,
                      flush=True)
            self.pending_error = None

    def drain(self) -> bool:
        """Flush, and raise :class:`StorageUnavailable` while rows are still waiting for the database."""
        self.flush()
        if self.pending_error:
            raise StorageUnavailable(self.pending_error)
        return True

    def should_stop(self) -> bool:
        return self.stop_event.is_set() or self.lost.is_set()

    def artefact(self, name: str, path) -> None:
        path = Path(path).resolve()
        if not path.exists():
            raise FileNotFoundError(f"artefact {name!r}: {path} does not exist")
        self.artefacts[name] = str(path)

    def _may_write(self) -> bool:
        # no checkpoint past metric rows the database does not have yet: a resumed run would lack them
        return not self.lost.is_set() and not self.pending_error


class StorageUnavailable(RuntimeError):
    """The database cannot take writes right now (the message says why and where)."""


def storage_error(e: BaseException, eng) -> str:
    """One line for a storage fault: what failed, and where."""
    if isinstance(e, StorageUnavailable):
        return str(e)
    orig = getattr(e, "orig", None) or e
    text = (str(orig).strip().splitlines() or [type(orig).__name__])[0]
    where = dialect.of(eng).where(eng)
    return f"{text}: {where}"
