"""Memory and disk cache of solved atom bases.

Disk files live in :func:`get_cache_dir` (``set_cache_dir`` > ``$RPP_CACHE_DIR`` > ``~/.cache/rpp``),
one ``.npz`` per atom, named by a hash of the atom's key (group name, parameters, generator digest,
primitives). A file is trusted only if its format version, key, shape and SHA-256 checksum match and
random combinations of its columns satisfy the constraints; otherwise it is re-solved and rewritten.
Writes are atomic (temporary file + ``os.replace``).
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
import threading
import warnings
from pathlib import Path

import numpy as np
import torch

from .representation import Atom

__all__ = ["get_cache_dir", "set_cache_dir", "set_disk_cache", "clear_memory_cache", "cache_path", "stats",
           "CACHE_VERSION"]

CACHE_VERSION = 1
_override: str | None = None
_disk_enabled = True
_mem: dict[Atom, torch.Tensor] = {}
_lock = threading.Lock()
stats = {"memory_hits": 0, "disk_hits": 0, "solved": 0, "rejected": 0}
"""Counters for tests and benchmarks."""


def get_cache_dir() -> Path:
    """Directory of the disk cache."""
    if _override is not None:
        return Path(_override)
    env = os.environ.get("RPP_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "rpp"


def set_cache_dir(path: str | os.PathLike | None) -> None:
    """Override the disk cache directory (None: back to $RPP_CACHE_DIR / ~/.cache/rpp)."""
    global _override
    _override = None if path is None else str(path)


def set_disk_cache(enabled: bool) -> None:
    """Enable or disable the disk cache (the memory cache is always on)."""
    global _disk_enabled
    _disk_enabled = bool(enabled)


def clear_memory_cache() -> None:
    """Forget all bases solved or loaded in this process."""
    with _lock:
        _mem.clear()


def cache_path(atom: Atom) -> Path:
    """Disk cache file of an atom."""
    h = hashlib.sha256(f"v{CACHE_VERSION}|{atom.key}".encode()).hexdigest()[:40]
    return get_cache_dir() / f"{h}.npz"


def _checksum(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a, dtype=np.float64).tobytes()).hexdigest()


def _load(atom: Atom) -> torch.Tensor | None:
    from .solver import constraint_residual
    p = cache_path(atom)
    if not p.exists():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            Q = np.array(z["basis"], dtype=np.float64)
        ok = (meta.get("version") == CACHE_VERSION and meta.get("key") == atom.key
              and tuple(meta.get("shape", ())) == Q.shape and Q.ndim == 2 and Q.shape[0] == atom.size()
              and meta.get("sha256") == _checksum(Q))
        if ok and Q.shape[1]:
            Qt = torch.from_numpy(Q)
            probe = Qt @ torch.randn(Q.shape[1], 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
            gram_ok = abs(float((Qt[:, :1].T @ Qt[:, :1]).item()) - 1.0) < 1e-9
            ok = gram_ok and constraint_residual(atom, probe) < 1e-8 * (1 + float(probe.abs().max()))
        if ok:
            return torch.from_numpy(Q)
    except Exception:  # unreadable / truncated / wrong format
        pass
    stats["rejected"] += 1
    return None


def _save(atom: Atom, Q: torch.Tensor) -> None:
    d = get_cache_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
        a = Q.numpy()
        meta = json.dumps({"version": CACHE_VERSION, "key": atom.key, "shape": list(a.shape),
                           "sha256": _checksum(a), "atom": repr(atom)})
        save_npz_atomic(cache_path(atom), basis=a, meta=np.array(meta))
    except OSError as e:
        warnings.warn(f"rpp: could not write basis cache in {d}: {e}")


def save_npz_atomic(path: Path, **arrays: np.ndarray) -> None:
    """Write ``arrays`` to ``path`` as ``.npz`` through a temporary file in its directory and ``os.replace``:
    a reader (or a process killed mid-write) never sees half a file."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def cached_basis(atom: Atom, method: str = "auto") -> torch.Tensor:
    """Invariant basis of ``atom`` from memory, disk, or solved (then stored in both)."""
    from .solver import solve_atom
    if not isinstance(atom, Atom):
        raise TypeError(f"expected an Atom, got {type(atom).__name__}")
    atom._require_bound()
    if atom.is_scalar:
        return torch.ones(1, 1, dtype=torch.float64)
    with _lock:
        Q = _mem.get(atom)
    if Q is not None and method == "auto":
        stats["memory_hits"] += 1
        return Q
    use_disk = _disk_enabled and method == "auto"
    if use_disk:
        Q = _load(atom)
        if Q is not None:
            stats["disk_hits"] += 1
    if Q is None:
        Q, _ = solve_atom(atom, method)
        stats["solved"] += 1
        if use_disk:
            _save(atom, Q)
    if method == "auto":
        with _lock:
            _mem[atom] = Q
    return Q
