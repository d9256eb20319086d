"""rpp.experiments.datacache: a generated dataset is made once, read back bit for bit, and remade when its
file is damaged, belongs to another key, or cannot be written."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rpp.experiments.datacache import cached_array, data_cache_path
from rpp.reps import set_cache_dir

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def cache(tmp_path):
    set_cache_dir(tmp_path)
    try:
        yield tmp_path
    finally:
        set_cache_dir(None)


def _maker(calls: list, seed: int = 0):
    def make():
        calls.append(1)
        return np.random.default_rng(seed).standard_normal((50, 5, 12)).astype(np.float32)
    return make


def test_made_once_then_read_back_bit_for_bit(cache):
    calls = []
    a = cached_array("toy", {"n": 50}, _maker(calls))
    b = cached_array("toy", {"n": 50}, _maker(calls))
    assert len(calls) == 1 and b.dtype == np.float32 and np.array_equal(a, b)
    assert data_cache_path("toy", {"n": 50}).parent == cache / "data"
    assert not list((cache / "data").glob(".tmp-*"))


def test_another_key_is_another_file(cache):
    calls = []
    a = cached_array("toy", {"n": 50, "seed": 0}, _maker(calls, 0))
    b = cached_array("toy", {"n": 50, "seed": 1}, _maker(calls, 1))
    assert len(calls) == 2 and not np.array_equal(a, b)
    assert data_cache_path("toy", {"seed": 0, "n": 50}) == data_cache_path("toy", {"n": 50, "seed": 0})
    assert data_cache_path("toy", {"n": 50, "seed": 0}) != data_cache_path("toy", {"n": 50, "seed": 1})


@pytest.mark.parametrize("damage", ["truncated", "garbage", "other_data"])
def test_damaged_file_is_made_again_and_rewritten(cache, damage):
    calls = []
    want = cached_array("toy", {"n": 50}, _maker(calls))
    path = data_cache_path("toy", {"n": 50})
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:200])
    elif damage == "garbage":
        path.write_bytes(b"not an npz file")
    else:  # a valid npz whose data no longer matches its checksum
        with np.load(path, allow_pickle=False) as z:
            meta = z["meta"]
        np.savez(path.with_suffix(""), data=want + 1, meta=meta)
    got = cached_array("toy", {"n": 50}, _maker(calls))
    assert len(calls) == 2 and np.array_equal(got, want)
    assert np.array_equal(cached_array("toy", {"n": 50}, _maker(calls)), want) and len(calls) == 2


def test_unwritable_cache_warns_and_still_returns_the_array(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache directory should be")
    set_cache_dir(blocker)
    try:
        calls = []
        with pytest.warns(UserWarning, match="could not write the data cache"):
            a = cached_array("toy", {"n": 50}, _maker(calls))
        assert a.shape == (50, 5, 12) and len(calls) == 1
    finally:
        set_cache_dir(None)


def test_another_process_reads_what_this_one_wrote(cache):
    want = cached_array("toy", {"n": 50}, _maker([]))
    code = ("import numpy as np; from rpp.experiments.datacache import cached_array; "
            "a = cached_array('toy', {'n': 50}, lambda: (_ for _ in ()).throw(SystemExit('made again'))); "
            "print(a.dtype, float(np.abs(a).sum()))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "RPP_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["float32", repr(float(np.abs(want).sum()))]


def test_source_digest_tells_generators_apart():
    from rpp.experiments.datacache import source_digest
    from rpp.experiments.windy_pendulum import make_chunks, make_pool_original

    assert source_digest(make_pool_original) == source_digest(make_pool_original)
    assert source_digest(make_pool_original) != source_digest(make_chunks)
