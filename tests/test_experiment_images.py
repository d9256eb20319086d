"""The image experiment (registered cifar10): CIFAR-10's loader on files in its exact format (MD5-checked,
read without running code), a missing data set refused at submit, and short digits runs per model."""
from __future__ import annotations

import hashlib
import pickle

import numpy as np
import pytest

pytest.importorskip("sklearn")

from rpp.experiments import PrintLogger, ValidationError, get  # noqa: E402
from rpp.experiments.images import CIFAR_DIR, BadData, load_cifar, load_digits  # noqa: E402


def _write_batches(root, n=4):
    folder = root / CIFAR_DIR
    folder.mkdir(parents=True)
    md5s = {}
    for k, name in enumerate(["data_batch_1", "data_batch_2", "data_batch_3", "data_batch_4", "data_batch_5",
                              "test_batch"]):
        batch = {b"batch_label": name.encode(), b"labels": [(k + i) % 10 for i in range(n)],
                 b"data": np.full((n, 3072), k, dtype=np.uint8), b"filenames": [b"x.png"] * n}
        (folder / name).write_bytes(pickle.dumps(batch, protocol=2))
        md5s[name] = hashlib.md5((folder / name).read_bytes()).hexdigest()
    return md5s


def test_cifar_batches_load_checked_and_as_data(tmp_path):
    md5s = _write_batches(tmp_path)
    xtr, ytr, xte, yte = load_cifar(tmp_path, md5s)
    assert xtr.shape == (20, 3, 32, 32) and xte.shape == (4, 3, 32, 32) and xtr.dtype == np.uint8
    assert xtr[4, 0, 0, 0] == 1 and list(yte) == [5, 6, 7, 8]
    with pytest.raises(BadData, match="not the published"):
        load_cifar(tmp_path)  # the real MD5s: these files are not CIFAR-10
    (tmp_path / CIFAR_DIR / "test_batch").write_bytes(pickle.dumps({b"data": __import__("os").system}))
    md5s["test_batch"] = hashlib.md5((tmp_path / CIFAR_DIR / "test_batch").read_bytes()).hexdigest()
    with pytest.raises(pickle.UnpicklingError, match="posix.system|os.system|nt.system"):
        load_cifar(tmp_path, md5s)  # a planted file runs nothing


def test_missing_cifar_fails_at_submit(tmp_path):
    with pytest.raises(ValidationError, match=f"dataset: CIFAR-10 not found: {tmp_path}"):
        get("cifar10").validate({"dataset": "cifar10", "data_dir": str(tmp_path)})


def test_digits_are_padded_and_split_by_seed():
    a, ya, b, yb = load_digits(0)
    assert a.shape == (1437, 1, 16, 16) and b.shape == (360, 1, 16, 16)
    assert a[:, :, :4].max() == 0 and a.max() <= 1.0
    assert not np.array_equal(ya, load_digits(1)[1])


@pytest.mark.parametrize("model", ["conv", "mlp", "rpp"])
def test_short_digits_runs_learn(model, tmp_path):
    exp = get("cifar10")
    cfg = exp.validate({"dataset": "digits", "model": model, "alpha": 1, "epochs": 3, "eval_every": 3,
                        "checkpoint_every": 0, "optimizer": "adam", "lr": 3e-3})
    out = exp.run(cfg, PrintLogger(tmp_path, every=10**9))
    assert out["test_accuracy"] > 0.3 and np.isfinite(out["test_nll"])  # chance is 0.1


def test_digits_smoke_grid_and_table(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    from jobs_fixtures import run_grids

    root = Path(__file__).resolve().parents[1]
    url = f"sqlite:///{tmp_path / 'r.db'}"
    run_grids(url, tmp_path / "runs", root / "grids/smoke/digits.yaml")
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-m", "analysis.images_uci", "--db", url, "--out", str(tmp_path / "f")],
                         env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    table = (tmp_path / "f" / "images_table.md").read_text().splitlines()
    assert table[0] == "| dataset | model | test accuracy | test NLL | epochs | seeds |"
    assert [r.split(" | ")[1] for r in table[2:]] == ["conv", "MLP", "RPP (conv + FC)"]
    assert not (tmp_path / "f" / "uci_table.md").exists()
