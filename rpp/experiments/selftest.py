"""A no-op experiment for checking a cluster and exercising the queue's failure paths.

It logs ``x = step`` and ``y = step ** 2`` each step, sleeps ``sleep_s``, checkpoints
every ``checkpoint_every`` steps (padded to ``checkpoint_bytes``) and resumes from its checkpoint, and can be told to
raise (``fail_at_step``), log NaN (``nan_at_step``) or kill its process (``crash_at_step``).
"""
from __future__ import annotations

import os
import signal
import time

from .experiment import Experiment, Param


def run(cfg: dict, log) -> dict:
    steps = cfg["steps"]
    log.set_total(steps)
    state = log.load_checkpoint() or {"next_step": 0, "resumed": 0}
    if cfg["checkpoint_bytes"]:  # ballast, for filling a disk in tests
        state["ballast"] = b"\0" * cfg["checkpoint_bytes"]
    if state["next_step"]:
        state["resumed"] += 1
        print(f"resuming from step {state['next_step']}")
    for step in range(state["next_step"], steps):
        if log.should_stop():
            log.save_checkpoint(state)
            return {"stopped_at": step}
        if cfg["fail_at_step"] is not None and step == cfg["fail_at_step"]:
            raise RuntimeError(f"selftest failure requested at step {step}")
        if cfg["crash_at_step"] is not None and step == cfg["crash_at_step"]:
            os.kill(os.getpid(), signal.SIGKILL)  # like a segfault: the process dies mid-job
        y = float("nan") if step == cfg["nan_at_step"] else float(step * step)
        log.log(step, x=float(step), y=y)
        if cfg["sleep_s"]:
            time.sleep(cfg["sleep_s"])
        state["next_step"] = step + 1
        if cfg["checkpoint_every"] and state["next_step"] % cfg["checkpoint_every"] == 0:
            log.save_checkpoint(state)
    if cfg["artefact"]:
        path = log.checkpoint_dir / "selftest.txt"
        path.write_text(f"selftest seed {cfg['seed']} steps {steps}\n")
        log.artefact("selftest_output", path)
    return {"steps": steps, "final_y": float((steps - 1) ** 2), "resumed": state["resumed"],
            "pid": os.getpid(), "needed": cfg["input"]}


EXPERIMENT = Experiment(
    name="selftest",
    doc="logs x=step, y=step^2; can sleep, fail, log NaN, checkpoint",
    run=run,
    params={
        "steps": Param("int", 10, "number of steps", min=0),
        "sleep_s": Param("float", 0.0, "seconds to sleep per step", min=0),
        "fail_at_step": Param("int", None, "raise RuntimeError at this step"),
        "nan_at_step": Param("int", None, "log y=NaN at this step"),
        "crash_at_step": Param("int", None, "kill the worker process (SIGKILL) at this step"),
        "checkpoint_every": Param("int", 0, "checkpoint every k steps (0: never)", min=0),
        "checkpoint_bytes": Param("int", 0, "pad each checkpoint with this many bytes", min=0, since="0.2"),
        "artefact": Param("bool", False, "write a file and register it as artefact 'selftest_output'"),
        "input": Param("path", None, "an artefact path received through a grid's needs"),
    },
)
