"""The ``log`` object an experiment receives, and a database-free implementation."""
from __future__ import annotations

import math
import os
import pickle
import sys
import tempfile
from pathlib import Path
from typing import Any

CHECKPOINT_FILE = "checkpoint.pkl"
PREVIOUS_FILE = "checkpoint.prev.pkl"  # the one before: the fallback when the latest is damaged


class Interrupted(Exception):
    """Raised by an experiment (or ``log.log``) to stop early; the job goes back in the queue."""


class Logger:
    """Base class of experiment loggers.

    Args:
        checkpoint_dir: a directory private to this run; created if missing.
        device: where the experiment should put its tensors.
        allow_nan: metric keys that may be NaN; any other NaN/inf raises FloatingPointError.
    """

    def __init__(self, checkpoint_dir: str | os.PathLike, device: str = "cpu", allow_nan=()):
        self.checkpoint_dir = Path(checkpoint_dir)
        self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        self.device = device
        self.allow_nan = frozenset(allow_nan)
        self.total: int | None = None
        self.step: int | None = None

    # --- metrics -----------------------------------------------------------------
    def log(self, step: int, **scalars: float) -> None:
        """Record scalar metrics at ``step`` (one value per key and step; a repeat overwrites)."""
        step = int(step)
        clean = {}
        for key, value in scalars.items():
            value = float(value)
            if not math.isfinite(value) and key not in self.allow_nan:
                raise FloatingPointError(f"metric {key!r} is {value} at step {step}")
            clean[key] = value
        self.step = step
        self._record(step, clean)

    def _record(self, step: int, scalars: dict[str, float]) -> None:
        raise NotImplementedError

    def flush(self) -> None:
        """Write buffered metrics now."""

    def set_total(self, total: int) -> None:
        """Declare how many steps the run will take (for progress bars and status)."""
        self.total = int(total)

    # --- control -------------------------------------------------------------------
    def should_stop(self) -> bool:
        """True when the run should checkpoint and return (worker stopping, lease lost)."""
        return False

    # --- checkpoints and artefacts ---------------------------------------------------
    def save_checkpoint(self, state: Any) -> None:
        """Flush metrics, then atomically replace the checkpoint with ``state``.

        Flushing first guarantees that a resumed run never lacks the metrics of
        steps before its checkpoint. The new file is written and synced beside the old one, which
        is kept as the previous checkpoint until the next save.
        """
        self.flush()
        if not self._may_write():
            return
        fd, tmp = tempfile.mkstemp(dir=self.checkpoint_dir, prefix=".ckpt-")
        try:
            with os.fdopen(fd, "wb") as f:
                _dump(state, f)
                f.flush()
                os.fsync(f.fileno())
            latest = self.checkpoint_dir / CHECKPOINT_FILE
            if latest.exists():
                os.replace(latest, self.checkpoint_dir / PREVIOUS_FILE)
            os.replace(tmp, latest)
        except BaseException as e:
            Path(tmp).unlink(missing_ok=True)
            os_error = _os_error(e)
            if os_error is not None and os_error.filename is None:
                # a failed write names no file (torch.save even wraps it in a RuntimeError): say where
                raise OSError(os_error.errno, os_error.strerror, str(self.checkpoint_dir)) from e
            raise

    def load_checkpoint(self) -> Any | None:
        """The state of the last :meth:`save_checkpoint`, or None when starting fresh.

        A damaged latest checkpoint (a truncated file, a full disk) falls back to the previous one,
        and a damaged previous one to a fresh start, each with a warning naming the file. Loading
        runs no code from the file: states hold tensors, numbers, strings, lists and dicts (numpy
        arrays are allowed too); a file that refers to anything else is refused, loudly. The temp
        files of writers that were killed are removed (the caller is the run that owns the folder).
        """
        for stale in self.checkpoint_dir.glob(".ckpt-*"):
            stale.unlink(missing_ok=True)
        return read_checkpoint(self.checkpoint_dir)

    def artefact(self, name: str, path: str | os.PathLike) -> None:
        """Register a file produced by this run under ``name`` (for grids that ``need`` it)."""

    def _may_write(self) -> bool:
        return True


def _os_error(e: BaseException | None) -> OSError | None:
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError):
            return e
        e = e.__cause__ or e.__context__
    return None


def _dump(state, f) -> None:
    if "torch" in sys.modules:  # tensors pickle fine, but torch.save keeps storages compact
        import torch

        torch.save(state, f)
    else:
        pickle.dump(state, f, protocol=pickle.HIGHEST_PROTOCOL)


def _refused(e: Exception) -> bool:
    """Whether loading stopped because the file refers to code (planted), not because it is damaged."""
    text = str(e)
    return "only plain data is loaded" in text or "Weights only load failed" in text


def _warn_damaged(path: Path, e: Exception) -> None:
    first = (str(e).strip().splitlines() or [type(e).__name__])[0][:200]
    print(f"warning: checkpoint {path} is damaged ({type(e).__name__}: {first}); "
          "falling back to the one before it, else starting over", file=sys.stderr, flush=True)


def _numpy_array_globals() -> list:
    """What a pickled numpy array refers to: its constructor, class and dtype (data, not code)."""
    try:
        import numpy as np

        core = getattr(np, "_core", None) or np.core
        dtypes = [type(np.dtype(t)) for t in ("f4", "f8", "i4", "i8", "u4", "u8", "bool", "u1", "i1", "f2")]
        return [core.multiarray._reconstruct, core.multiarray.scalar, np.ndarray, np.dtype, *dtypes]
    except (ImportError, AttributeError):
        return []


class _DataUnpickler(pickle.Unpickler):
    """Unpickles plain data only (dicts, lists, numbers, strings): a planted file cannot run code."""

    def find_class(self, module, name):
        raise pickle.UnpicklingError(f"checkpoint refers to {module}.{name}: only plain data is loaded")


def read_checkpoint(checkpoint_dir: str | os.PathLike) -> Any | None:
    """The state of the last checkpoint saved in ``checkpoint_dir``, or None, read as
    :meth:`Logger.load_checkpoint` reads it (falling back to the previous one, running no code from the
    file) but changing nothing there: for looking at another run's checkpoint, even while it runs."""
    for name in (CHECKPOINT_FILE, PREVIOUS_FILE):
        path = Path(checkpoint_dir) / name
        if not path.exists():
            continue
        try:
            with open(path, "rb") as f:
                return _load(f)
        except pickle.UnpicklingError as e:
            if _refused(e):
                raise
            _warn_damaged(path, e)
        except Exception as e:  # noqa: BLE001 - any reader error of a damaged file
            _warn_damaged(path, e)
    return None


def _load(f):
    """A checkpoint's state, without executing code from the file (a runs directory may be shared):
    torch's ``weights_only`` loader for torch files, a data-only unpickler for plain pickles."""
    head = f.read(2)
    f.seek(0)
    if head == b"PK":  # torch.save zip format
        import torch

        with torch.serialization.safe_globals(_numpy_array_globals()):
            return torch.load(f, weights_only=True)
    return _DataUnpickler(f).load()


class PrintLogger(Logger):
    """Prints metrics to stdout; for running an experiment without a database.

    Examples:
        >>> from rpp.experiments import get, PrintLogger
        >>> exp = get("selftest")
        >>> summary = exp.run(exp.validate({"steps": 3}), PrintLogger("/tmp/selftest-run"))  # doctest: +SKIP
    """

    def __init__(self, checkpoint_dir=None, device: str = "cpu", allow_nan=(), every: int = 1, file=None):
        if checkpoint_dir is None:
            checkpoint_dir = tempfile.mkdtemp(prefix="rpp-run-")
        super().__init__(checkpoint_dir, device, allow_nan)
        self.every = max(1, int(every))
        self.file = file or sys.stdout
        self.history: list[tuple[int, dict[str, float]]] = []

    def _record(self, step, scalars):
        self.history.append((step, scalars))
        if step % self.every == 0:
            body = " ".join(f"{k}={v:.6g}" for k, v in scalars.items())
            print(f"step {step}: {body}", file=self.file, flush=True)

    def artefact(self, name, path):
        print(f"artefact {name}: {path}", file=self.file, flush=True)
