"""Scheduling with real workers: priorities, --max-jobs, --until-empty, cancel, requeue, needs, results."""
from __future__ import annotations

import re
import signal

from jobs_fixtures import assert_selftest_metrics, wait_for


def test_priorities_higher_first(jq):
    jq.submit(jq.grid("low", seeds=2, config={"steps": 1}))
    jq.submit(jq.grid("high", seeds=2, config={"steps": 1}, priority=5))
    jq.submit(jq.grid("mid", seeds=1, config={"steps": 1}, priority=1))
    out = jq.run_workers()  # one slot: it says in order which job it started
    order = [(g, int(i)) for i, g in re.findall(r"\] job (\d+) \((\w+), attempt 1/3\) started", out)]
    low, high, mid = ([j["id"] for j in jq.jobs(g)] for g in ("low", "high", "mid"))
    assert order == [("high", high[0]), ("high", high[1]), ("mid", mid[0]), ("low", low[0]), ("low", low[1])]
    assert all(j["status"] == "done" and j["attempt"] == 1 for j in jq.jobs())
    started = [jq.job(i)["started"] for _, i in order]
    assert started == sorted(started)  # the database clock agrees


def test_prioritize_reorders_queued_jobs(jq):
    jq.submit(jq.grid("a", seeds=2, config={"steps": 1}))
    jq.submit(jq.grid("b", seeds=2, config={"steps": 1}))
    a, b = ([j["id"] for j in jq.jobs(g)] for g in ("a", "b"))
    assert jq.ok("jobs.prioritize", "--priority", 3, "--grid", "b").strip() == "re-prioritised 2 job(s) to priority 3"
    assert jq.ok("jobs.prioritize", "--priority", 7, a[1]).strip() == "re-prioritised 1 job(s) to priority 7"
    out = jq.run_workers()
    order = [int(i) for i in re.findall(r"\] job (\d+) \(\w+, attempt 1/3\) started", out)]
    assert order == [a[1], b[0], b[1], a[0]]
    r = jq.cli("jobs.prioritize", "--priority", 1, "--grid", "a")  # finished jobs are left alone
    assert r.returncode == 1 and "nothing re-prioritised" in r.stderr and "is done" in r.stderr
    assert [j["priority"] for j in jq.jobs("a")] == [0, 7]


def test_max_jobs_and_until_empty(jq):
    jq.submit(jq.grid("g", seeds=5, config={"steps": 1}))
    w = jq.start("--max-jobs", 2, module="jobs.slot")  # no --until-empty: it stops because of --max-jobs alone
    assert w.wait(30) == 0, w.output()
    assert [j["status"] for j in jq.jobs()] == ["done", "done", "queued", "queued", "queued"]

    out = jq.run_workers("--workers", 2, module="jobs.worker")
    assert "2 slot(s)" in out
    assert {j["status"] for j in jq.jobs()} == {"done"}
    assert len(re.findall(r"started", out)) == 3
    out = jq.run_workers()  # nothing left: exits at once
    assert "started" not in out

    # an idle worker (no --until-empty) waits for work until told to stop
    idle = jq.start()
    wait_for(lambda: len(jq.rows("SELECT id FROM slots")) >= 5, 20, "the idle worker to register")
    assert idle.alive()
    idle.signal(signal.SIGTERM)
    assert idle.wait(10) == 0, idle.output()


def test_cancel_queued_and_requeue(jq):
    jq.submit(jq.grid("a", seeds=2, config={"steps": 2}))
    jq.submit(jq.grid("b", seeds=2, config={"steps": 2}))
    jq.submit(jq.grid("f", config={"fail_at_step": 1}, max_attempts=1))
    a1, a2 = jq.jobs("a")
    (f,) = jq.jobs("f")
    assert jq.ok("jobs.cancel", "--grid", "b").strip() == "cancelled 2 job(s)"
    assert jq.ok("jobs.cancel", a2["id"]).strip() == "cancelled 1 job(s)"
    jq.run_workers()
    got = {j["id"]: (j["status"], j["attempt"]) for j in jq.jobs()}
    assert got.pop(a1["id"]) == ("done", 1)
    assert got.pop(f["id"]) == ("failed", 1)
    assert list(got.values()) == [("cancelled", 0)] * 3  # never claimed
    status = jq.ok("jobs.status")
    assert re.search(r"^b\s+0\s+0\s+0\s+0\s+0\s+2\s+2$", status, re.M), status

    assert jq.ok("jobs.requeue", "--grid", "b").strip() == "re-queued 2 job(s)"
    assert jq.ok("jobs.requeue", a1["id"], f["id"]).strip() == "re-queued 1 job(s)"  # done: not by default
    f_now = jq.job(f["id"])
    assert (f_now["status"], f_now["attempt"], f_now["error"]) == ("queued", 0, None)
    assert jq.ok("jobs.requeue", "--status", "done", a1["id"]).strip() == "re-queued 1 job(s)"
    assert (jq.job(a1["id"])["status"], jq.job(a1["id"])["attempt"]) == ("queued", 0)
    jq.run_workers()
    got = {j["id"]: (j["status"], j["attempt"]) for j in jq.jobs()}
    assert got.pop(a2["id"]) == ("cancelled", 0)
    assert got.pop(f["id"]) == ("failed", 1)  # ran (and failed) once more
    assert list(got.values()) == [("done", 1)] * 3
    for j in jq.jobs():
        if j["status"] == "done":
            assert_selftest_metrics(jq, j["id"], 2)


def test_requeue_done_runs_from_scratch_and_nothing_matched_is_an_error(jq):
    """A finished job re-queued runs again from step 0 (not from its final checkpoint, which would
    finish in no time with the old metrics); its new metrics replace the old ones."""
    jq.submit(jq.grid("d", seeds=1, config={"steps": 6, "checkpoint_every": 2}))
    jq.run_workers()
    (job,) = jq.jobs("d")
    assert jq.checkpoint(job["id"])["next_step"] == 6
    r = jq.cli("jobs.requeue", "--status", "done", job["id"])
    assert r.returncode == 0 and r.stdout.strip() == "re-queued 1 job(s)"
    assert jq.metric_count(job["id"]) == 0 and jq.job(job["id"])["summary"] is None
    jq.run_workers()
    again = jq.job(job["id"])
    assert again["status"] == "done" and again["summary"]["resumed"] == 0 and not again["restart"]
    assert_selftest_metrics(jq, job["id"], 6)
    for args in (["--grid", "nope"], [job["id"]], ["--status", "failed", job["id"]]):
        r = jq.cli("jobs.requeue", *args)
        assert r.returncode == 1 and "nothing re-queued" in r.stderr, args
    r = jq.cli("jobs.cancel", job["id"])
    assert r.returncode == 1 and f"job {job['id']} is done" in r.stderr


def test_needs_wait_for_producers_and_get_their_artefacts(jq):
    # A: two step counts x two seeds; B needs the steps=3 job of its own seed, under another parameter name
    jq.submit(jq.grid("a", seeds=2, grid={"steps": [3, 4]}, config={"artefact": True, "sleep_s": 0.02}))
    b = jq.grid("b", seeds=2, config={"steps": 2}, priority=10,
                needs={"input": {"grid": "a", "artefact": "selftest_output", "match": ["seed"], "where": {"steps": 3}}})
    out = jq.submit(b)
    assert "2 new" in out
    jq.submit(jq.grid("c", config={"steps": 1}, max_attempts=1,
                      needs={"input": {"grid": "a", "artefact": "no_such_artefact", "where": {"steps": 4, "seed": 0}}}))
    assert "0 new, 2 already queued" in jq.submit(b)  # needs do not break idempotence
    status = jq.ok("jobs.status")
    assert re.search(r"^b\s+0\s+2\s+0\s+0\s+0\s+0\s+2$", status, re.M), status  # queued 0, waiting 2

    # one job at a time: B's jobs have the higher priority, yet only A's can be claimed
    w = jq.start("--max-jobs", 3, module="jobs.slot")
    assert w.wait(30) == 0, w.output()
    # a(seed 0) -> b(seed 0), whose need is now met -> a(seed 1), not b(seed 1): its producer was not done
    assert [j["status"] for j in jq.jobs("a")] == ["done", "done", "queued", "queued"]
    assert [j["status"] for j in jq.jobs("b")] == ["done", "queued"]
    jq.run_workers()

    producers = {(j["config"]["seed"], j["config"]["steps"]): j for j in jq.jobs("a")}
    assert {j["status"] for j in producers.values()} == {"done"}
    for job in jq.jobs("b"):
        seed = job["config"]["seed"]
        prod = producers[(seed, 3)]
        assert job["status"] == "done"
        assert job["started"] >= prod["finished"]
        path = job["summary"]["needed"]
        assert path == str(jq.run_dir(prod["id"]).resolve() / "checkpoint" / "selftest.txt")
        assert open(path).read() == f"selftest seed {seed} steps 3\n"
        assert job["config"]["input"] is None  # the stored config (and its hash) stays as submitted
        assert job["needs"] == {"input": {"grid": "a", "job": prod["id"], "artefact": "selftest_output"}}
    # a need of an artefact the producer never registers fails the consumer with a clear error
    (c,) = jq.jobs("c")
    prod = producers[(0, 4)]
    assert (c["status"], c["attempt"]) == ("failed", 1)
    assert f"needs.input: job {prod['id']} of grid 'a' registered no artefact 'no_such_artefact'" in c["error"]


def test_results_dataframes(jq):
    from jobs import results

    jq.submit(jq.grid("r", seeds=2, grid={"steps": [3, 5]}))
    jq.submit(jq.grid("other", config={"steps": 2}))
    jq.run_workers()
    df = results.jobs(jq.url, grid="r")
    assert len(df) == 4
    for col in ("job_id", "grid", "status", "attempt", "steps", "seed", "sleep_s", "summary.final_y"):
        assert col in df.columns, col
    assert set(df.status) == {"done"} and set(df.grid) == {"r"}
    assert sorted(zip(df.steps, df.seed)) == [(3, 0), (3, 1), (5, 0), (5, 1)]
    assert (df["summary.final_y"] == (df.steps - 1) ** 2).all()
    assert str(df.finished.dtype).startswith("datetime64")
    assert len(results.jobs(jq.url)) == 5

    m = results.metrics(jq.url, grid="r", keys=["y"])
    assert len(m) == 2 * (3 + 5)
    assert set(m.key) == {"y"}
    assert {"job_id", "step", "value", "steps", "seed", "grid"} <= set(m.columns)
    assert (m.value == m.step ** 2).all()
    assert m.groupby(["job_id", "key", "step"]).size().max() == 1
    assert (m.groupby("job_id").step.max() == m.groupby("job_id").steps.first() - 1).all()
    both = results.metrics(jq.url, grid=["r", "other"])
    assert len(both) == 2 * 2 * (3 + 5) + 2 * 2


def test_many_workers_each_job_exactly_once(jq):
    # 16 slots on one SQLite file; fewer on PostgreSQL (its connections are shared with everyone's tests)
    n, workers = (300, 16) if jq.sqlite else (60, 6)
    # two steps each: every job also writes metrics, a read-then-write transaction (the fence, then rows).
    # Bare jobs can all be done before the last slots have started (a slot claims its next job in the
    # same transaction as it finishes one), so each step sleeps a little for the slots to overlap.
    config = {"steps": 2, "sleep_s": 0.005 if jq.sqlite else 0.05}
    jq.submit(jq.grid("many", seeds=n, config=config))
    p = jq.start("--workers", workers, "--until-empty", lease=30, poll=0.1)  # jobs.worker: the supervisor
    assert p.wait(150) == 0, p.output()[-3000:]
    out = p.output()
    assert "locked" not in out.lower() and "Traceback" not in out and "error" not in out.lower(), out[-3000:]
    assert f"{workers} slot(s)" in out
    rows = jq.jobs()
    assert len(rows) == n
    assert {(j["status"], j["attempt"]) for j in rows} == {("done", 1)}
    started = re.findall(r"\] job (\d+) \(many, attempt (\d+)/3\) started", out)
    assert sorted(int(i) for i, _ in started) == sorted(j["id"] for j in rows)  # each claimed exactly once
    assert {a for _, a in started} == {"1"}
    by_worker: dict[str, list] = {}
    for j in rows:
        by_worker.setdefault(j["worker"], []).append((j["started"], j["finished"]))
    assert len(by_worker) >= 2  # the work was shared
    for spans in by_worker.values():  # a slot runs one job at a time
        spans.sort()
        assert all(f <= s2 for (_, f), (s2, _) in zip(spans, spans[1:]))
    assert not any("locked" in r["text"].lower() for j in rows for r in jq.logs(j["id"]))
    m = jq.rows("SELECT count(*) AS n, count(DISTINCT job_id) AS jobs, sum(value) AS total FROM metrics")[0]
    assert (m["n"], m["jobs"], m["total"]) == (4 * n, n, 2.0 * n)  # x: 0+1, y: 0+1 per job
