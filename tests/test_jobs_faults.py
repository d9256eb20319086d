"""Real worker processes under faults: SIGKILL, a stalled worker taken over, SIGTERM/SIGINT, failures, cancel.

Every test runs on SQLite and on PostgreSQL (``jq`` -> ``db_url``) and asserts on the database state.
"""
from __future__ import annotations

import re
import signal
import time

from jobs_fixtures import JobsHarness, assert_selftest_metrics, forget_engines, stop_outside_transaction

SLOW = {"sleep_s": 0.05, "checkpoint_every": 5}


def _slot_pid(job: dict) -> int:
    return int(job["worker"].rsplit(":", 1)[1])


def _log_text(jq, job_id: int, attempt: int) -> str:
    return "".join(r["text"] for r in jq.logs(job_id) if r["attempt"] == attempt)


def test_sigkill_mid_job_another_worker_resumes_from_checkpoint(jq):
    steps = 60
    jq.submit(jq.grid("g", config={"steps": steps, **SLOW}))
    (job,) = jq.jobs()
    a = jq.start("--until-empty", lease=2)
    ckpt = jq.wait_checkpoint(job["id"], 15)  # kill it right after a checkpoint, between time-based flushes
    a.signal_group(signal.SIGKILL)  # the machine dies: supervisor and slot alike
    a.wait(10)
    assert ckpt["next_step"] < steps
    killed = jq.job(job["id"])
    assert (killed["status"], killed["attempt"], killed["summary"]) == ("running", 1, None)
    a_pid = _slot_pid(killed)

    # B starts while the job still looks alive: --until-empty must not leave before the lease runs out
    b = jq.start("--until-empty", lease=2, module="jobs.slot")
    assert b.wait(60) == 0, b.output()
    done = jq.job(job["id"])
    assert (done["status"], done["attempt"], done["error"]) == ("done", 2, None)
    assert done["summary"]["resumed"] == 1 and done["summary"]["steps"] == steps
    assert done["summary"]["pid"] == _slot_pid(done) != a_pid
    assert done["started"] >= killed["lease_until"] - 0.01  # taken over only once the lease expired
    resumed_at = int(re.search(r"resuming from step (\d+)", _log_text(jq, job["id"], 2)).group(1))
    assert resumed_at >= 15 and resumed_at % 5 == 0
    assert "attempt 2/3" in b.output()
    assert_selftest_metrics(jq, job["id"], steps)  # nothing lost, nothing doubled


def test_taken_over_worker_cannot_write_any_more(jq):
    steps = 40
    jq.submit(jq.grid("g", config={"steps": steps, **SLOW}))
    (job,) = jq.jobs()
    a = jq.start("--until-empty", lease=2)
    jq.wait_step(job["id"], 7)
    stop_outside_transaction(jq, a, job["id"])  # A stalls past its lease
    t_stop = time.time()
    a_pid = _slot_pid(jq.job(job["id"]))

    b = jq.start("--until-empty", lease=2, module="jobs.slot")
    assert b.wait(60) == 0, b.output()
    done = jq.job(job["id"])
    assert (done["status"], done["attempt"]) == ("done", 2)
    b_pid = _slot_pid(done)
    assert b_pid != a_pid

    t_cont = time.time()
    a.signal_group(signal.SIGCONT)
    assert a.wait(30) == 0, a.output()
    out = a.output()
    assert "lost its lease" in out and "Traceback" not in out

    after = jq.job(job["id"])
    assert (after["status"], after["attempt"], after["worker"]) == ("done", 2, done["worker"])
    assert after["summary"] == done["summary"] and after["summary"]["pid"] == b_pid
    assert after["summary"]["resumed"] == 1
    assert after["finished"] == done["finished"]
    assert_selftest_metrics(jq, job["id"], steps)
    resumed_at = int(re.search(r"resuming from step (\d+)", _log_text(jq, job["id"], 2)).group(1))
    for row in jq.metrics(job["id"]):
        assert row["wall"] < t_cont  # A wrote nothing once it woke up
        if row["step"] >= resumed_at:
            assert row["wall"] >= done["started"] - 0.01  # B's rows were not overwritten by A's late buffer
    assert all(r["wall"] < t_cont for r in jq.logs(job["id"]))  # nor any log output
    assert t_stop < done["started"]


def _run_then_interrupt(jq, steps, interrupt):
    jq.submit(jq.grid("g", config={"steps": steps, **SLOW}))
    (job,) = jq.jobs()
    a = jq.start(lease=5)  # no --until-empty: only the signal stops it
    jq.wait_step(job["id"], 7)
    interrupt(a)
    assert a.wait(20) == 0, a.output()
    assert "interrupted, re-queued" in a.output()
    back = jq.job(job["id"])
    assert (back["status"], back["attempt"], back["lease_until"], back["worker"]) == ("queued", 0, None, None)
    stopped_at = jq.checkpoint(job["id"])["next_step"]
    assert 8 <= stopped_at < steps
    logged = [r["step"] for r in jq.metrics(job["id"]) if r["key"] == "x"]
    assert logged == list(range(stopped_at))  # flushed up to the stop, nothing beyond

    b = jq.run_workers(lease=5)
    done = jq.job(job["id"])
    assert (done["status"], done["attempt"]) == ("done", 1)  # the interruption did not use up an attempt
    assert done["summary"]["resumed"] == 1
    assert f"resuming from step {stopped_at}" in _log_text(jq, job["id"], 1)
    assert "Traceback" not in b
    assert_selftest_metrics(jq, job["id"], steps)


def test_sigterm_to_worker_requeues_and_resumes(jq):
    _run_then_interrupt(jq, 40, lambda p: p.signal(signal.SIGTERM))


def test_ctrl_c_requeues_and_resumes(jq):
    # a terminal's Ctrl-C: SIGINT to the supervisor and its slots at once
    _run_then_interrupt(jq, 40, lambda p: p.signal_group(signal.SIGINT))


def test_failing_and_nan_jobs_retry_then_fail_and_worker_goes_on(jq):
    jq.submit(jq.grid("boom", config={"steps": 10, "checkpoint_every": 5, "fail_at_step": 7}, max_attempts=2,
                      priority=2))
    jq.submit(jq.grid("nan", config={"steps": 10, "nan_at_step": 2}, max_attempts=3, priority=1))
    jq.submit(jq.grid("ok", config={"steps": 4}))  # lowest priority: runs after the failures
    out = jq.run_workers(lease=5)
    boom, nan, ok = jq.jobs("boom")[0], jq.jobs("nan")[0], jq.jobs("ok")[0]

    assert (ok["status"], ok["attempt"]) == ("done", 1)
    assert ok["started"] >= max(boom["finished"], nan["finished"])  # the worker went on (DB clock: 1 ms steps)
    assert (boom["status"], boom["attempt"], boom["max_attempts"]) == ("failed", 2, 2)
    assert (nan["status"], nan["attempt"], nan["max_attempts"]) == ("failed", 3, 3)
    for job, last in ((boom, "RuntimeError: selftest failure requested at step 7"),
                      (nan, "FloatingPointError: metric 'y' is nan at step 2")):
        assert job["error"].startswith("Traceback (most recent call last)")
        assert job["error"].strip().splitlines()[-1] == last
        assert job["summary"] is None
        assert last in out
    assert "failed, will retry" in out

    # attempt 2 resumed from the checkpoint of step 5 and replayed steps 5, 6: still one row per step
    assert "resuming from step 5" in _log_text(jq, boom["id"], 2)
    assert_selftest_metrics(jq, boom["id"], 7)
    assert_selftest_metrics(jq, nan["id"], 2)  # the NaN step wrote nothing; three attempts, one row each

    status = jq.ok("jobs.status")
    failed_rows = status.split("failed:", 1)[1].splitlines()
    assert any(re.match(rf"{boom['id']}\s+boom\s+2\s+RuntimeError: selftest failure requested at step 7$", r)
               for r in failed_rows), status
    assert any(re.match(rf"{nan['id']}\s+nan\s+3\s+FloatingPointError: metric 'y' is nan at step 2$", r)
               for r in failed_rows), status
    assert re.search(r"^boom\s+0\s+0\s+0\s+0\s+1\s+0\s+1$", status, re.M), status

    logs = jq.ok("jobs.logs", boom["id"])
    assert f"--- job {boom['id']}, attempt 1 ---" in logs and f"--- job {boom['id']}, attempt 2 ---" in logs
    assert logs.count("Traceback (most recent call last)") == 2
    assert logs.count("RuntimeError: selftest failure requested at step 7") == 2
    only2 = jq.ok("jobs.logs", boom["id"], "--attempt", 2)
    assert "attempt 1 ---" not in only2 and "attempt 2 ---" in only2
    r = jq.cli("jobs.logs", 9999)
    assert r.returncode == 2 and "no job 9999" in r.stderr


def test_cancel_running_job_stops_its_worker(jq):
    jq.submit(jq.grid("g", config={"steps": 400, **SLOW}))  # 20 s if nobody stops it
    (job,) = jq.jobs()
    a = jq.start("--until-empty", lease=2, module="jobs.slot")
    jq.wait_step(job["id"], 7)
    running = jq.job(job["id"])
    status = jq.ok("jobs.status")
    assert re.search(r"^g\s+0\s+0\s+1\s+0\s+0\s+0\s+1$", status, re.M), status
    line = re.search(rf"^{job['id']}\s+g\s+(\S+)\s+cpu\s+1\s+(\d+)/400\s+(\S+)/s\s+(\d+)([smh])\s+\d+s ago$",
                     status, re.M)
    assert line and line.group(1) == running["worker"] and int(line.group(2)) >= 1, status
    # rate and time left from the logged steps' wall times: ~20 steps/s for this slow selftest, 400 steps
    rate, left = float(line.group(3)), int(line.group(4)) * {"s": 1, "m": 60, "h": 3600}[line.group(5)]
    assert 2 < rate < 200 and 0 < left < 200, status
    follow = jq.start(job["id"], "--follow", module="jobs.logs", lease=None)
    assert jq.ok("jobs.cancel", job["id"]).strip() == "cancelled 1 job(s)"
    n_metrics, n_logs = jq.metric_count(job["id"]), len(jq.logs(job["id"]))
    t0 = time.monotonic()
    assert a.wait(15) == 0, a.output()
    assert time.monotonic() - t0 < 10
    assert "lost its lease" in a.output()
    after = jq.job(job["id"])
    assert (after["status"], after["summary"], after["attempt"]) == ("cancelled", None, 1)
    assert jq.metric_count(job["id"]) == n_metrics  # nothing more written
    assert len(jq.logs(job["id"])) == n_logs
    again = jq.cli("jobs.cancel", job["id"])  # nothing left to cancel: said, and not a success
    assert again.returncode == 1 and f"job {job['id']} is cancelled" in again.stderr
    assert follow.wait(10) == 0, follow.output()  # --follow ends with the job


def test_job_that_kills_its_slot_is_retried_and_the_worker_restarts_the_slot(jq):
    """A job that takes its process down (segfault-like) costs an attempt, not the worker."""
    jq.submit(jq.grid("crash", config={"steps": 5, "crash_at_step": 2}, max_attempts=2, priority=1))
    jq.submit(jq.grid("ok", config={"steps": 3}))
    out = jq.run_workers(module="jobs.worker", lease=1.0, timeout=120)
    crash, ok = jq.jobs("crash")[0], jq.jobs("ok")[0]
    assert (ok["status"], ok["attempt"]) == ("done", 1)
    assert (crash["status"], crash["attempt"]) == ("failed", 2)
    assert "lease expired" in crash["error"]
    assert out.count("restarting it") == 2, out


def test_two_databases_in_one_directory_never_share_checkpoints(tmp_path):
    """Job 1 of results.db and job 1 of paper.db, run from the same directory with the same runs dir:
    the second must start from step 0, not resume from the first's checkpoint."""
    runs = tmp_path / "runs"
    histories: list[list[int]] = []
    for name in ("results.db", "paper.db"):
        h = JobsHarness(f"sqlite:///{tmp_path / name}", tmp_path)  # both: runs dir tmp_path/runs
        h.submit(h.grid("g", config={"steps": 6, "checkpoint_every": 1}))
        h.run_workers()
        (job,) = h.jobs("g")
        assert job["id"] == 1 and job["status"] == "done"
        histories.append(sorted({r["step"] for r in h.metrics(job["id"])}))
        forget_engines(h.url)
    assert histories[0] == histories[1] == list(range(6))
    assert len([p for p in runs.iterdir() if p.is_dir()]) == 2  # one directory per database


def test_many_crashing_jobs_never_make_the_worker_give_up(jq):
    """Seven jobs that each kill their slot, then healthy ones: the crashes cost the crashing jobs
    their attempts, and the worker goes on to run the rest (it used to give up after 5 restarts)."""
    jq.submit(jq.grid("crash", seeds=7, config={"steps": 3, "crash_at_step": 0}, max_attempts=1, priority=1))
    jq.submit(jq.grid("ok", seeds=2, config={"steps": 3}))
    out = jq.run_workers(module="jobs.worker", lease=0.5, timeout=180)
    assert [j["status"] for j in jq.jobs("crash")] == ["failed"] * 7
    assert [j["status"] for j in jq.jobs("ok")] == ["done"] * 2
    assert out.count("restarting it") == 7 and "giving it up" not in out
