"""The multi-machine path for real: ``jobs/slurm/worker.sbatch`` on a one-node Slurm (Debian's
slurm-wlm: slurmctld, slurmd and munge on this machine), against PostgreSQL.

The fixture writes a private slurm.conf (its own ports, state and spool in a temporary directory),
starts the daemons and stops them afterwards; it skips, saying why, where Slurm is not installed,
not root, or does not come up (``.ci/run`` installs slurm-wlm where apt can).
"""
from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jobs_fixtures import REPO, JobsHarness, assert_selftest_metrics

DAEMONS = ("slurmctld", "slurmd", "sbatch", "scontrol", "sinfo", "munged")

CONF = """\
ClusterName=rpptest
SlurmctldHost={host}
SlurmUser=root
SlurmdUser=root
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation={dir}/state
SlurmdSpoolDir={dir}/spool
SlurmctldPidFile={dir}/slurmctld.pid
SlurmdPidFile={dir}/slurmd.pid
SlurmctldLogFile={dir}/slurmctld.log
SlurmdLogFile={dir}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
ReturnToService=2
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
KillWait=10
MinJobAge=600
NodeName={host} CPUs={cpus} State=UNKNOWN
PartitionName=rpp Nodes=ALL Default=YES MaxTime=INFINITE State=UP
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _munge_running() -> bool:
    r = subprocess.run("munge -n | unmunge", shell=True, capture_output=True, text=True)
    return r.returncode == 0


@pytest.fixture(scope="module")
def slurm(tmp_path_factory):
    """A one-node Slurm cluster: yields the environment that points its client commands at it."""
    missing = [d for d in DAEMONS if shutil.which(d) is None]
    if missing:
        pytest.skip(f"Slurm is not installed ({', '.join(missing)} not found; apt-get install slurm-wlm)")
    if os.geteuid() != 0:
        pytest.skip("a private Slurm needs root (slurmd runs jobs as their users)")
    d = tmp_path_factory.mktemp("slurm")
    (d / "state").mkdir()
    (d / "spool").mkdir()
    host = socket.gethostname().split(".")[0]
    conf = d / "slurm.conf"
    conf.write_text(CONF.format(host=host, dir=d, ctld_port=_free_port(), d_port=_free_port(),
                                cpus=os.cpu_count() or 1))
    env = {**os.environ, "SLURM_CONF": str(conf)}
    started_munge = None
    if not _munge_running():
        Path("/run/munge").mkdir(parents=True, exist_ok=True)
        started_munge = subprocess.run(["munged", "--force"], capture_output=True, text=True)
        if not _munge_running():
            pytest.skip(f"munged does not start: {started_munge.stderr.strip()[:200]}")
    subprocess.run(["slurmctld", "-f", str(conf), "-i"], env=env, check=True)
    subprocess.run(["slurmd", "-f", str(conf)], env=env, check=True)
    try:
        deadline = time.monotonic() + 60
        while True:
            r = subprocess.run(["sinfo", "-h", "-o", "%T"], env=env, capture_output=True, text=True)
            if r.returncode == 0 and r.stdout.strip() == "idle":
                break
            if time.monotonic() > deadline:
                logs = "".join(p.read_text()[-400:] for p in (d / "slurmctld.log", d / "slurmd.log") if p.exists())
                pytest.skip(f"the one-node Slurm did not come up: {r.stdout.strip()} {r.stderr.strip()} {logs}")
            time.sleep(0.5)
        yield env
    finally:
        subprocess.run(["scancel", "--full", "--user", "root"], env=env, capture_output=True)
        for name in ("slurmd", "slurmctld"):
            pid = d / f"{name}.pid"
            if pid.exists():
                try:
                    os.kill(int(pid.read_text()), 15)
                except (ProcessLookupError, ValueError):
                    pass
        if started_munge is not None:
            subprocess.run(["pkill", "-x", "munged"], capture_output=True)


def _sbatch(env: dict, *args: str) -> int:
    r = subprocess.run(["sbatch", "--parsable", *args, str(REPO / "jobs" / "slurm" / "worker.sbatch")],
                       env=env, cwd=REPO, capture_output=True, text=True, check=True)
    return int(r.stdout.strip().split(";")[0])


def _state(env: dict, job: int) -> str:
    r = subprocess.run(["scontrol", "show", "job", str(job)], env=env, capture_output=True, text=True)
    for tok in r.stdout.split():
        if tok.startswith("JobState="):
            return tok.split("=", 1)[1]
    return "UNKNOWN"


def _controller_log(env: dict) -> str:
    """The end of slurmctld's log, for a failure message."""
    log = Path(env["SLURM_CONF"]).parent / "slurmctld.log"
    return log.read_text()[-2000:] if log.exists() else ""


@pytest.mark.postgres
@pytest.mark.parametrize("db_url", ["postgresql"], indirect=True)
def test_sbatch_worker_runs_the_grid_and_resumes_across_allocations(slurm, db_url, tmp_path):
    """``sbatch worker.sbatch`` with a 2-minute limit and its warning signal 60 s before: the first
    allocation's worker checkpoints and re-queues its job at the signal, the allocation requeues
    itself, and the next one finishes the job from its checkpoint with a complete metric series,
    on its first attempt."""
    h = JobsHarness(db_url, tmp_path)
    # 65 s of work: Slurm checks time limits every 30 s, so the warning comes 30-60 s into an allocation,
    # before this job can finish in the first one; a second (rarely a third) finishes it
    steps = 650
    h.submit(h.grid("slurm", seeds=1, config={"steps": steps, "sleep_s": 0.1, "checkpoint_every": 25}))
    out = tmp_path / "slurm-%j.out"
    env = {**slurm, "JOBS_DB": db_url, "RUNS_DIR": str(tmp_path / "runs"), "RPP_VENV": sys.prefix}
    job = _sbatch(env, "--time=2", "--signal=B:TERM@60", "--gpus-per-node=0", f"--cpus-per-task={os.cpu_count()}",
                  f"--output={out}")
    log = tmp_path / f"slurm-{job}.out"
    deadline = time.monotonic() + 540
    ended_since = None  # when the allocation was first seen in a terminal state
    while time.monotonic() < deadline:
        rows = h.jobs("slurm")
        if all(r["status"] == "done" for r in rows):
            break
        state = _state(slurm, job)
        if state in ("FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY"):
            # an allocation that requeues itself can read as ended for a moment before it is pending
            # again (seen under load): only a state that stays terminal is a failure
            ended_since = ended_since or time.monotonic()
            if time.monotonic() - ended_since > 30:
                pytest.fail(f"allocation {job}: {state} for 30 s\n{log.read_text() if log.exists() else ''}\n"
                            f"{_controller_log(slurm)}")
        else:
            ended_since = None
        if state == "PENDING":  # Slurm holds a requeued job ~2 min before it is eligible: skip the wait
            subprocess.run(["scontrol", "update", f"JobId={job}", "StartTime=now"], env=slurm, capture_output=True)
        time.sleep(2)
    text = log.read_text() if log.exists() else ""
    rows = h.jobs("slurm")
    assert all(r["status"] == "done" for r in rows), f"{[(r['id'], r['status'], r['step']) for r in rows]}\n{text}"
    assert "requeueing this allocation" in text and "(restart 1)" in text, text
    for r in rows:
        assert_selftest_metrics(h, r["id"], steps)
    assert any(r["summary"]["resumed"] >= 1 for r in rows), rows  # picked up from a checkpoint
    assert all(r["attempt"] == 1 for r in rows), [(r["id"], r["attempt"]) for r in rows]  # none burned one
