"""A worker's job is reproduced bit for bit by ``python -m rpp.experiments NAME --cfg ... --threads N``
from the config and the thread count recorded in its provenance."""
from __future__ import annotations

import json
import os
import subprocess
import sys

from jobs import results
from jobs_fixtures import REPO, JobsHarness, forget_engines

TIMINGS = ("build_s",)  # wall-clock seconds in the summary, never reproducible


def test_worker_job_reproduced_by_the_cli(tmp_path):
    h = JobsHarness(f"sqlite:///{tmp_path / 'r.db'}", tmp_path)
    tiny = {"dataset": "modified_inertia", "n_train": 64, "n_test": 64, "epochs": 3, "batch_size": 32, "ch": 16,
            "eval_every": 1, "checkpoint_every": 0}
    try:
        h.submit(h.grid("repro", experiment="inertia", seeds=[3], grid={"model": ["rpp"]}, config=tiny))
        h.run_workers("--threads", "2", module="jobs.worker", timeout=240)
    finally:
        h.close()
    (job,) = results.jobs(h.url, "repro").to_dict("records")
    forget_engines(h.url)
    prov = job["provenance"]
    assert prov["threads"] == 2 and prov["device"] == "cpu" and prov["torch"] and prov["cpu"]
    assert len(prov["git_commit"] or "") in (0, 40)
    cfg = h.jobs("repro")[0]["config"]
    args = [f"{k}={json.dumps(v)}" for k, v in cfg.items()]
    out = subprocess.run([sys.executable, "-m", "rpp.experiments", "inertia", "--threads", str(prov["threads"]),
                          "--every", "1000000", "--cfg", *args], env={**os.environ, "PYTHONPATH": str(REPO)},
                         capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    again = json.loads(out.stdout.strip().splitlines()[-1])
    ours = {k: v for k, v in job["summary"].items() if k not in TIMINGS}
    assert ours == {k: v for k, v in again.items() if k not in TIMINGS}  # exact floats
    assert set(ours) >= {"test_mse", "equivariance_error"}


def test_shipped_jobs_keep_their_identity():
    """Every job of the reference database validates back to a config whose hash is the one stored:
    a parameter added since (``Param.since``) must not rename old jobs, or a resubmitted grid would run
    them again instead of finding them done."""
    from pathlib import Path

    import sqlalchemy as sa

    from jobs.db import engine, jobs, read
    from jobs.grid import JobSpec
    from rpp.experiments import get

    ref = Path(__file__).resolve().parents[1] / "results" / "reference.db"
    with read(engine(f"sqlite:///{ref}", readers_ok=True)) as conn:
        rows = conn.execute(sa.select(jobs.c.id, jobs.c.grid, jobs.c.experiment, jobs.c.config,
                                      jobs.c.config_hash, jobs.c.needs)).all()
    assert len(rows) > 50
    for r in rows:  # as jobs.submit validates: parameters filled from needs are pending
        cfg = get(r.experiment).validate(r.config, pending=list(r.needs or {}))
        assert JobSpec(r.grid, r.experiment, cfg).config_hash == r.config_hash, (r.grid, r.id)
