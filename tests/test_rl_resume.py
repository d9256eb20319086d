"""A MuJoCo SAC job killed mid-run (SIGKILL, no warning) resumes from its checkpoint through the worker
and logs exactly the curve of an uninterrupted run: same eval returns, losses, alphas, episodes."""
from __future__ import annotations

import signal

import pytest
import sqlalchemy as sa

from jobs_fixtures import JobsHarness, forget_engines, wait_for

pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")

TIMING = {"steps_per_s"}


def _grid(h: JobsHarness, model: str, compile: bool = False):
    return h.grid("sac", experiment="mujoco_sac", seeds=[0], config={
        "env": "Hopper-v5", "model": model, "hidden": [32, 32], "batch_size": 32, "total_steps": 1050,
        "start_steps": 300, "eval_every": 350, "eval_episodes": 1, "log_every": 50, "checkpoint_every": 350,
        "publish_buffer": True, "compile": compile})


def _curve(h: JobsHarness) -> dict:
    (job,) = h.jobs("sac")
    assert job["status"] == "done", job["error"]
    return {(r["key"], r["step"]): r["value"] for r in h.metrics(job["id"]) if r["key"] not in TIMING}


@pytest.mark.parametrize("model, compile", [("mlp", False), ("rpp_policy_critic", False), ("rpp_policy_critic", True)],
                         ids=["mlp", "rpp_policy_critic", "rpp_policy_critic-compiled"])
def test_killed_sac_job_resumes_to_the_uninterrupted_curve(tmp_path, model, compile):
    """compiled: the resumed process compiles its graphs again and must still match bit for bit"""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    ref = JobsHarness(f"sqlite:///{tmp_path / 'a' / 'ref.db'}", tmp_path / "a")
    h = JobsHarness(f"sqlite:///{tmp_path / 'b' / 'killed.db'}", tmp_path / "b")
    try:
        ref.submit(_grid(ref, model, compile))
        h.submit(_grid(h, model, compile))
        # the uninterrupted run on one core while the killed one runs on the other (1 thread each)
        uninterrupted = ref.start("--until-empty", "--threads", "1")
        w = h.start("--threads", "1")
        (job,) = h.jobs("sac")
        ckpt = h.run_dir(job["id"]) / "checkpoint" / "checkpoint.pkl"
        wait_for(ckpt.exists, 300, "the first checkpoint (step 350)")
        h.wait_step(job["id"], 500, timeout=300)  # well past it: the steps after it are replayed
        w.signal_group(signal.SIGKILL)
        w.wait(30)
        assert h.job(job["id"])["status"] == "running"  # the worker died holding it
        h.run_workers("--threads", "1", module="jobs.worker", timeout=600)
        assert uninterrupted.wait(600) == 0, uninterrupted.output()
        want = _curve(ref)
        got = _curve(h)
        final = h.job(job["id"])
        assert final["attempt"] == 2
        assert {k for k, _ in got} >= {"eval_return", "critic_loss", "alpha", "episode_return"}
        assert got == want  # every value of every (key, step), bit for bit
        assert final["summary"]["final_return"] == ref.jobs("sac")[0]["summary"]["final_return"]
        arts = h.rows(sa.text("SELECT name, path FROM artefacts"))
        assert [a["name"] for a in arts] == ["replay_buffer"]
        assert not list((h.run_dir(job["id"]) / "checkpoint").glob("replay-*.npz"))  # resume state cleaned up
    finally:
        for x in (ref, h):
            x.close()
            forget_engines(x.url)
