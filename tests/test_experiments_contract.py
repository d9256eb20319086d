"""The contract between jobs/ and rpp.experiments: schema validation, loggers, checkpoints, the CLI."""
from __future__ import annotations

import io
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rpp.experiments import REGISTRY, Experiment, Interrupted, Logger, Param, PrintLogger, ValidationError, get, register

REPO = Path(__file__).resolve().parents[1]


def _exp(**params):
    return Experiment("t", params, run=lambda cfg, log: {})


def _bad(exp, cfg) -> ValidationError:
    with pytest.raises(ValidationError) as e:
        exp.validate(cfg)
    return e.value


def test_param_validation():
    exp = _exp(n=Param("int", 3, min=1), lr=Param("float", 0.1), model=Param("str", "mlp", choices=("mlp", "rpp")),
               flag=Param("bool", False), sizes=Param("list", (1, 2)), opt=Param("int", None),
               need=Param("path", Param.REQUIRED))
    cfg = exp.validate({"need": "/x", "lr": 1, "sizes": (4, 5)})
    assert cfg == {"flag": False, "lr": 1.0, "model": "mlp", "n": 3, "need": "/x", "opt": None, "seed": 0,
                   "sizes": [4, 5]}
    assert list(cfg) == sorted(cfg) and isinstance(cfg["lr"], float)
    assert exp.validate({"need": "/x", "opt": None, "seed": 7})["seed"] == 7
    cases = {
        "n": ("ten", "expected int, got str 'ten'"),
        "lr": (float("nan"), "must be finite"),
        "model": ("cnn", "'cnn' is not one of ['mlp', 'rpp']"),
        "flag": (1, "expected bool"),
        "seed": (True, "expected int, got bool"),
    }
    for key, (value, msg) in cases.items():
        e = _bad(exp, {"need": "/x", key: value})
        assert e.key == key and msg in e.message and str(e).startswith(f"{key}: ")
    assert _bad(exp, {"need": "/x", "n": 0}).message == "must be >= 1, got 0"
    assert _bad(exp, {"need": "/x", "n": True}).key == "n"  # bools are not ints
    e = _bad(exp, {"need": "/x", "modle": "mlp"})
    assert e.key == "modle" and "unknown parameter of experiment 't'" in e.message and "did you mean 'model'" in e.message
    e = _bad(exp, {})
    assert e.key == "need" and "required parameter" in e.message
    with pytest.raises(TypeError):
        Param("complex")


def test_registry_is_lazy_and_named():
    assert "selftest" in REGISTRY and "selftest" in list(REGISTRY)
    exp = get("selftest")
    assert exp.name == "selftest" and set(exp.params) >= {"steps", "sleep_s", "checkpoint_every", "input"}
    with pytest.raises(KeyError, match="unknown experiment 'nope'; known: .*selftest"):
        get("nope")
    mine = register(Experiment("contract_test_exp", {}, run=lambda cfg, log: {"ok": 1}))
    assert get("contract_test_exp") is mine



def test_module_attribute_names_import_nothing():
    """A grid file cannot make the submitter import a module of its choosing (``this:s`` prints the Zen)."""
    import subprocess
    import sys

    code = ("import sys\nfrom rpp.experiments import get\ntry:\n    get('this:s')\nexcept KeyError as e:\n"
            "    print('refused', 'this' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "refused False", out.stdout + out.stderr


def test_declared_plugins_are_found(tmp_path, monkeypatch):
    """Experiments of other packages come in through the ``rpp.experiments`` entry-point group."""
    import sys

    pkg = tmp_path / "myexp_pkg.py"
    pkg.write_text("from rpp.experiments import Experiment, Param\n"
                   "EXPERIMENT = Experiment('my_plugin_exp', {'k': Param('int', 1)}, run=lambda cfg, log: {'k': cfg['k']})\n")
    dist = tmp_path / "myexp_pkg-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: myexp-pkg\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[rpp.experiments]\nmy_plugin_exp = myexp_pkg:EXPERIMENT\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "my_plugin_exp" in REGISTRY and "my_plugin_exp" in list(REGISTRY)
    exp = get("my_plugin_exp")
    assert exp.run(exp.validate({}), None) == {"k": 1}
    sys.modules.pop("myexp_pkg", None)


def test_logger_rejects_nan_unless_allowed(tmp_path):
    log = PrintLogger(tmp_path / "a", file=io.StringIO(), allow_nan={"maybe"})
    log.log(0, loss=1, maybe=float("nan"))
    with pytest.raises(FloatingPointError, match="metric 'loss' is inf at step 1"):
        log.log(1, loss=float("inf"))
    assert len(log.history) == 1 and math.isnan(log.history[0][1]["maybe"])
    assert log.step == 0
    with pytest.raises(NotImplementedError):
        Logger(tmp_path / "b").log(0, x=1.0)


def test_printlogger_checkpoint_round_trip(tmp_path):
    out = io.StringIO()
    log = PrintLogger(tmp_path / "ck", file=out, every=2)
    assert log.checkpoint_dir.is_dir() and log.load_checkpoint() is None
    state = {"next_step": 5, "weights": [1.0, 2.5], "nested": {"a": (1, 2)}}
    log.save_checkpoint(state)
    assert PrintLogger(tmp_path / "ck").load_checkpoint() == state  # a new logger on the same directory resumes
    log.save_checkpoint({"next_step": 6})
    assert log.load_checkpoint() == {"next_step": 6}
    # no temp files left; the previous checkpoint is kept as the fallback for a damaged latest one
    assert sorted(p.name for p in log.checkpoint_dir.iterdir()) == ["checkpoint.pkl", "checkpoint.prev.pkl"]
    for s in range(4):
        log.log(s, x=s)
    assert out.getvalue() == "step 0: x=0\nstep 2: x=2\n"
    log.artefact("thing", tmp_path / "f")
    assert "artefact thing:" in out.getvalue()
    assert isinstance(PrintLogger(file=io.StringIO()).checkpoint_dir, Path)  # a fresh temporary directory


def test_torch_state_round_trip(tmp_path):
    torch = pytest.importorskip("torch")
    log = PrintLogger(tmp_path, file=io.StringIO())
    log.save_checkpoint({"w": torch.arange(4.0), "step": 3})
    got = log.load_checkpoint()
    assert got["step"] == 3 and torch.equal(got["w"], torch.arange(4.0))


def test_selftest_resumes_from_its_checkpoint(tmp_path):
    exp = get("selftest")

    class Stopper(PrintLogger):
        def should_stop(self):
            return self.step is not None and self.step >= 6

    cfg = exp.validate({"steps": 10, "checkpoint_every": 4})
    first = Stopper(tmp_path, file=io.StringIO())
    assert exp.run(cfg, first) == {"stopped_at": 7}
    assert first.load_checkpoint() == {"next_step": 7, "resumed": 0}
    second = PrintLogger(tmp_path, file=io.StringIO())
    summary = exp.run(cfg, second)
    assert [s for s, _ in second.history] == [7, 8, 9]
    assert summary["resumed"] == 1 and summary["final_y"] == 81.0 and summary["steps"] == 10
    with pytest.raises(RuntimeError, match="selftest failure requested at step 2"):
        exp.run(exp.validate({"steps": 5, "fail_at_step": 2}), PrintLogger(tmp_path / "f", file=io.StringIO()))
    with pytest.raises(FloatingPointError):
        exp.run(exp.validate({"steps": 5, "nan_at_step": 1}), PrintLogger(tmp_path / "n", file=io.StringIO()))
    assert issubclass(Interrupted, Exception)


def test_cli_runs_selftest(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, "-m", "rpp.experiments", "selftest", "--cfg", "steps=3", "--dir",
                        str(tmp_path / "run")], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[:3] == ["step 0: x=0 y=0", "step 1: x=1 y=1", "step 2: x=2 y=4"]
    summary = json.loads(lines[-1])
    assert summary["steps"] == 3 and summary["final_y"] == 4.0 and summary["resumed"] == 0
    r = subprocess.run([sys.executable, "-m", "rpp.experiments"], env=env, cwd=tmp_path, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and re.search(r"^selftest +logs x=step", r.stdout, re.M), r.stdout
    r = subprocess.run([sys.executable, "-m", "rpp.experiments", "selftest", "--params", "--dir", str(tmp_path / "p")],
                       env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    from rpp.experiments import get

    listed = [line.split()[0] for line in r.stdout.splitlines()[1:]]
    assert listed == ["seed", *get("selftest").params] and not (tmp_path / "p").exists()  # listed, not run
    assert re.search(r"^  steps +int +\d+", r.stdout, re.M), r.stdout


def test_pending_parameters_may_be_required_and_are_left_unset():
    from rpp.experiments import Experiment, Param, ValidationError

    exp = Experiment("consumer", {"data": Param("path", Param.REQUIRED), "n": Param("int", 1)}, run=lambda c, l: {})
    with pytest.raises(ValidationError, match="data: required"):
        exp.validate({})
    assert exp.validate({}, pending=["data"]) == {"data": None, "n": 1, "seed": 0}
    assert exp.validate({"data": None}, pending=["data"])["data"] is None
    with pytest.raises(ValidationError, match="unknown parameter"):
        exp.validate({}, pending=["nope"])
