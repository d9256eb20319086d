"""Checkpoints are loaded as data: a planted checkpoint.pkl (a shared runs directory) cannot run code."""
from __future__ import annotations

import os
import pickle

import pytest
import torch

from rpp.experiments import PrintLogger


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_planted_pickle_does_not_run(tmp_path):
    log = PrintLogger(tmp_path / "ckpt")
    marker = tmp_path / "pwned"
    (tmp_path / "ckpt" / "checkpoint.pkl").write_bytes(pickle.dumps({"x": _Payload(marker)}))
    with pytest.raises(pickle.UnpicklingError, match="only plain data"):
        log.load_checkpoint()
    assert not marker.exists()


def test_planted_torch_file_does_not_run(tmp_path):
    log = PrintLogger(tmp_path / "ckpt")
    marker = tmp_path / "pwned"
    torch.save({"x": _Payload(marker)}, tmp_path / "ckpt" / "checkpoint.pkl")
    assert not marker.exists()
    with pytest.raises(pickle.UnpicklingError):
        log.load_checkpoint()
    assert not marker.exists()


def test_real_states_round_trip(tmp_path):
    log = PrintLogger(tmp_path / "ckpt")
    model = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(model.parameters())
    model(torch.randn(4, 3)).sum().backward()
    opt.step()
    state = {"model": model.state_dict(), "opt": opt.state_dict(), "rng": torch.get_rng_state(), "epoch": 3,
             "loop": {"best": float("-inf"), "name": "x", "big": 2**100}, "obs": torch.zeros(5, dtype=torch.float64)}
    log.save_checkpoint(state)
    back = log.load_checkpoint()
    assert back["epoch"] == 3 and back["loop"] == state["loop"]
    assert torch.equal(back["model"]["weight"], model.weight.detach())
    plain = PrintLogger(tmp_path / "plain")
    with open(tmp_path / "plain" / "checkpoint.pkl", "wb") as f:
        pickle.dump({"next_step": 4, "resumed": 1}, f)  # what selftest writes without torch
    assert plain.load_checkpoint() == {"next_step": 4, "resumed": 1}


def test_damaged_latest_checkpoint_falls_back_to_the_previous(tmp_path, capsys):
    log = PrintLogger(tmp_path / "ckpt")
    for step in (1, 2):
        log.save_checkpoint({"step": step, "w": torch.randn(1000)})
    latest = tmp_path / "ckpt" / "checkpoint.pkl"
    data = latest.read_bytes()
    for cut in (len(data) // 2, 100, 0):
        latest.write_bytes(data[:cut])
        (tmp_path / "ckpt" / ".ckpt-abandoned").write_bytes(b"x" * 1000)  # a killed writer's temp file
        assert log.load_checkpoint()["step"] == 1
        err = capsys.readouterr().err
        assert f"checkpoint {latest} is damaged" in err
        assert not list((tmp_path / "ckpt").glob(".ckpt-*"))
    (tmp_path / "ckpt" / "checkpoint.prev.pkl").write_bytes(b"PK\x03\x04garbage")
    assert log.load_checkpoint() is None  # both damaged: start over, said twice
    assert capsys.readouterr().err.count("is damaged") == 2


def test_read_checkpoint_reads_another_run_s_state_and_changes_nothing_there(tmp_path, capsys):
    """read_checkpoint: the state load_checkpoint would resume from (the previous one where the latest
    is damaged), leaving the folder as it was, a live writer's temp file included; None where empty."""
    from rpp.experiments import read_checkpoint

    log = PrintLogger(tmp_path / "ckpt")
    assert read_checkpoint(tmp_path / "ckpt") is None
    for step in (1, 2):
        log.save_checkpoint({"step": step, "w": torch.randn(10)})
    writing = tmp_path / "ckpt" / ".ckpt-live"
    writing.write_bytes(b"x" * 100)  # the running job's write in progress

    def listing():
        return sorted((p.name, p.stat().st_size) for p in (tmp_path / "ckpt").iterdir())

    before = listing()
    assert read_checkpoint(tmp_path / "ckpt")["step"] == 2
    assert listing() == before
    latest = tmp_path / "ckpt" / "checkpoint.pkl"
    latest.write_bytes(latest.read_bytes()[:50])
    before = listing()
    assert read_checkpoint(str(tmp_path / "ckpt"))["step"] == 1
    assert "is damaged" in capsys.readouterr().err
    assert listing() == before and writing.exists()
