"""Disk cache of generated datasets that are expensive to make and shared by many jobs.

A dataset is one numpy array named by a ``key`` (every input of the generator, the versions of what
computes it and :func:`source_digest` of the generator, so a cached array is what a fresh run would make
here). Files live in
``<rpp cache dir>/data/NAME-<hash>.npz`` (``$RPP_CACHE_DIR`` or ``~/.cache/rpp``, as the basis cache), are
written atomically (temporary file + ``os.replace``) and are trusted only if their key, shape, dtype and
SHA-256 checksum match; otherwise the array is made again and the file rewritten. Loading never executes
code (``allow_pickle=False``).
"""
from __future__ import annotations

import hashlib
import inspect
import json
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from rpp.reps.cache import get_cache_dir, save_npz_atomic

__all__ = ["cached_array", "data_cache_path", "source_digest"]

_VERSION = 1


def data_cache_path(name: str, key: dict) -> Path:
    """The cache file of dataset ``name`` with ``key``."""
    h = hashlib.sha256(_key_text(key).encode()).hexdigest()[:32]
    return get_cache_dir() / "data" / f"{name}-{h}.npz"


def cached_array(name: str, key: dict, make: Callable[[], np.ndarray]) -> np.ndarray:
    """``make()``, from the disk cache when a valid copy of it is there (stored there otherwise)."""
    path = data_cache_path(name, key)
    a = _load(path, _key_text(key))
    if a is None:
        a = np.ascontiguousarray(make())
        _save(path, _key_text(key), a)
    return a


def source_digest(fn: Callable) -> str:
    """A digest of ``fn``'s source code, for keys: editing a generator must not read its old data."""
    return hashlib.sha256(inspect.getsource(fn).encode()).hexdigest()[:16]


def _key_text(key: dict) -> str:
    return json.dumps({"version": _VERSION, **key}, sort_keys=True)


def _checksum(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def _load(path: Path, key: str) -> np.ndarray | None:
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            a = np.array(z["data"])
        if (meta.get("key") == key and meta.get("shape") == list(a.shape) and meta.get("dtype") == a.dtype.str
                and meta.get("sha256") == _checksum(a)):
            return a
    except Exception:  # unreadable, truncated, or not ours: make it again
        pass
    return None


def _save(path: Path, key: str, a: np.ndarray) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = json.dumps({"key": key, "shape": list(a.shape), "dtype": a.dtype.str, "sha256": _checksum(a)})
        save_npz_atomic(path, data=a, meta=np.array(meta))
    except OSError as e:  # a read-only or full cache costs time, not the run
        warnings.warn(f"rpp: could not write the data cache in {path.parent}: {e}")
