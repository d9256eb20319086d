"""``python -m jobs.submit`` and the other command-line tools: idempotent, all-or-nothing, clear errors."""
from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys

import pytest

from jobs_fixtures import REPO, JobsHarness, assert_one_clean_line, forget_engines


def test_submit_resubmit_and_counts(jq):
    path = jq.grid("g", seeds=2, grid={"steps": [1, 2]})
    out = jq.submit(path)
    assert out.strip() == "grid g: 4 jobs: 4 new, 0 already queued, 0 already done, 0 already failed"
    assert len(jq.jobs()) == 4
    assert {j["status"] for j in jq.jobs()} == {"queued"}
    assert len({j["config_hash"] for j in jq.jobs()}) == 4

    out = jq.submit(path)
    assert "0 new, 4 already queued" in out and "nothing to add" in out
    assert len(jq.jobs()) == 4

    # the grid grows by one seed: only the new points are added
    out = jq.submit(path, "seeds=3")
    assert "2 new, 4 already queued" in out
    assert len(jq.jobs()) == 6

    # the same grid under another name is another set of jobs
    assert "4 new" in jq.submit(path, "name=g_smoke")
    assert len(jq.jobs("g_smoke")) == 4


def test_submit_counts_done_and_failed_and_rerun_failed(jq):
    path = jq.grid("g", grid={"fail_at_step": [None, 0]}, max_attempts=1)
    jq.submit(path)
    jq.run_workers()
    by_fail = {j["config"]["fail_at_step"]: j for j in jq.jobs()}
    assert by_fail[None]["status"] == "done" and by_fail[0]["status"] == "failed"

    out = jq.submit(path)
    assert "0 new, 0 already queued, 1 already done, 1 already failed" in out and "nothing to add" in out
    assert jq.job(by_fail[0]["id"])["status"] == "failed"

    out = jq.submit(path, "--rerun-failed")
    assert "1 failed jobs re-queued" in out
    failed = jq.job(by_fail[0]["id"])
    assert (failed["status"], failed["attempt"], failed["error"]) == ("queued", 0, None)
    assert jq.job(by_fail[None]["id"])["status"] == "done"  # done jobs are left alone
    assert len(jq.jobs()) == 2


def test_dry_run_writes_nothing(jq, tmp_path):
    path = jq.grid("g", seeds=3)
    r = jq.cli("jobs.submit", path, "--dry-run")
    assert r.returncode == 0, r.stderr
    assert len(r.stdout.strip().splitlines()) == 3
    assert "3 jobs (dry run, nothing written)" in r.stderr
    r = jq.cli("jobs.submit", path, "--dry-run", "seeds=2")  # overrides may follow the options
    assert r.returncode == 0 and "2 jobs (dry run, nothing written)" in r.stderr, r.stderr
    if jq.sqlite:
        assert not (tmp_path / "results.db").exists()
    else:
        assert jq.jobs() == []


def test_submit_is_all_or_nothing(jq):
    # one bad point among many: nothing is inserted
    path = jq.grid("g", seeds=3, grid={"steps": [1, 2]},
                   overrides=[{"match": {"steps": 2, "seed": 2}, "set": {"sleep_s": "slow"}}])
    r = jq.cli("jobs.submit", path)
    assert r.returncode == 2
    assert_one_clean_line(r.stderr, str(path), "overrides[0].set.sleep_s")
    # a needs that only some jobs can meet: nothing is inserted either
    jq.submit(jq.grid("a", seeds=2, config={"artefact": True}))
    b = jq.grid("b", seeds=3, needs={"input": {"grid": "a", "artefact": "selftest_output", "match": ["seed"]}})
    r = jq.cli("jobs.submit", b)
    assert r.returncode == 2
    assert_one_clean_line(r.stderr, str(b), "needs.input", "seed=2")
    assert [j["grid"] for j in jq.jobs()] == ["a", "a"]


BAD_GRIDS = {
    "bad_yaml": ("name: g\nexperiment: selftest\ngrid: {steps: [1, 2\n", "invalid YAML"),
    "unknown_experiment": ("name: g\nexperiment: nosuch\n", "experiment"),
    "unknown_param": ("name: g\nexperiment: selftest\nconfig: {stepz: 3}\n", "config.stepz"),
    "mistyped_param": ('name: g\nexperiment: selftest\nconfig: {steps: "ten"}\n', "config.steps"),
    "empty_grid": ("name: g\nexperiment: selftest\ngrid: {steps: []}\n", "grid.steps"),
    "all_excluded": ("name: g\nexperiment: selftest\ngrid: {steps: [1, 2]}\nexclude: [{seed: 0}]\n", "exclude"),
}


@pytest.mark.parametrize("case", list(BAD_GRIDS))
def test_bad_grid_one_line_exit_2_database_untouched(jq, tmp_path, case):
    text, key = BAD_GRIDS[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    r = jq.cli("jobs.submit", path)
    assert r.returncode == 2, r.stderr
    assert_one_clean_line(r.stderr, "jobs.submit: error:", str(path), key)
    assert r.stdout == ""
    if jq.sqlite:
        assert not (tmp_path / "results.db").exists()  # not even created
    else:
        assert jq.jobs() == []


def test_bad_grid_leaves_existing_database_unchanged(tmp_path):
    h = JobsHarness(f"sqlite:///{tmp_path / 'results.db'}", tmp_path)
    h.submit(h.grid("g", seeds=2))
    before = (tmp_path / "results.db").read_bytes()
    path = tmp_path / "bad.yaml"
    path.write_text('name: g\nexperiment: selftest\nseeds: 4\nconfig: {steps: "ten"}\n')
    r = h.cli("jobs.submit", path)
    assert r.returncode == 2
    assert_one_clean_line(r.stderr, str(path), "config.steps", "expected int")
    assert (tmp_path / "results.db").read_bytes() == before
    assert len(h.jobs()) == 2


def test_needs_on_a_grid_not_submitted(jq):
    path = jq.grid("b", needs={"input": {"grid": "a", "artefact": "selftest_output", "match": ["seed"]}})
    r = jq.cli("jobs.submit", path)
    assert r.returncode == 2
    assert_one_clean_line(r.stderr, str(path), "needs.input", "'a'", "submit it first")
    assert jq.jobs() == []


def _closed_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _unusable_dbs(tmp_path):
    yield "postgres_closed_port", f"postgresql://postgres@127.0.0.1:{_closed_port()}/test", "cannot use database"
    yield "sqlite_missing_dir", f"sqlite:///{tmp_path}/no/such/dir/results.db", "does not exist"
    yield "sqlite_under_proc", "sqlite:////proc/results.db", "cannot use database"
    if shutil.which("chattr"):  # root ignores chmod; an immutable directory and file stop even root
        ro = tmp_path / "ro" / "results.db"
        ro.parent.mkdir()
        h = JobsHarness(f"sqlite:///{ro}", ro.parent)
        h.submit(h.grid("g"))
        forget_engines(h.url)
        if subprocess.run(["chattr", "+i", str(ro), str(ro.parent)], capture_output=True).returncode == 0:
            yield "sqlite_immutable_dir", f"sqlite:///{ro}", "cannot use database"


def test_status_reads_a_database_in_an_immutable_directory(tmp_path):
    """Readers open an SQLite file they cannot write read-only (as immutable when no WAL is left
    beside it); writers still fail with one line."""
    if not shutil.which("chattr"):
        pytest.skip("chattr not available")
    ro = tmp_path / "ro" / "results.db"
    ro.parent.mkdir()
    h = JobsHarness(f"sqlite:///{ro}", tmp_path)
    h.submit(h.grid("g"))
    g2 = h.grid("g2")
    forget_engines(h.url)
    if subprocess.run(["chattr", "+i", str(ro), str(ro.parent)], capture_output=True).returncode != 0:
        pytest.skip("cannot make the directory immutable here")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    try:
        r = subprocess.run([sys.executable, "-m", "jobs.status", "--db", h.url], env=env, cwd=tmp_path,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert "g" in r.stdout and "queued" in r.stdout
        r = subprocess.run([sys.executable, "-m", "jobs.submit", str(g2), "--db", h.url], env=env,
                           cwd=tmp_path, capture_output=True, text=True, timeout=60)
        assert r.returncode == 1
        assert_one_clean_line(r.stderr, "jobs.submit: error:", "cannot use database")
    finally:
        subprocess.run(["chattr", "-i", str(ro.parent), str(ro)], capture_output=True)


def test_unusable_database_one_line_no_traceback(tmp_path):
    grid = tmp_path / "g.yaml"
    grid.write_text("name: other\nexperiment: selftest\n")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    seen = []
    try:
        for case, url, needle in _unusable_dbs(tmp_path):
            seen.append(case)
            cmds = [["jobs.submit", str(grid)], ["jobs.worker", "--until-empty"]]
            if case != "sqlite_immutable_dir":  # readers open that one read-only (test above)
                cmds.append(["jobs.status"])
            for cmd in cmds:
                r = subprocess.run([sys.executable, "-m", *cmd, "--db", url], env=env, cwd=tmp_path,
                                   capture_output=True, text=True, timeout=60)
                if cmd[0] == "jobs.status" and case.startswith("sqlite"):  # readers never create: no file
                    assert r.returncode == 2, (case, cmd, r.returncode, r.stdout, r.stderr)
                    assert_one_clean_line(r.stderr, f"{cmd[0]}: error:", "no database at")
                    continue
                assert r.returncode == 1, (case, cmd, r.returncode, r.stdout, r.stderr)
                assert_one_clean_line(r.stderr, f"{cmd[0]}: error:", needle)
    finally:
        subprocess.run(["chattr", "-i", str(tmp_path / "ro"), str(tmp_path / "ro" / "results.db")],
                       capture_output=True)
    assert len(seen) >= 3


CLIS = ["jobs.submit", "jobs.worker", "jobs.slot", "jobs.status", "jobs.logs", "jobs.cancel", "jobs.requeue",
        "jobs.prioritize", "rpp.experiments"]

# Runs each command's __main__ in one interpreter (start-up is the slow part) and reports, per
# command line, the exit status and what it printed.
_RUN_MAINS = r"""
import contextlib, io, json, runpy, sys
out = []
for argv in json.loads(sys.argv[1]):
    o, e = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
        sys.argv = list(argv)
        try:
            runpy.run_module(argv[0], run_name="__main__", alter_sys=True)
        except SystemExit as x:
            code = x.code if isinstance(x.code, int) else (0 if x.code is None else 1)
    out.append({"argv": argv, "code": code, "stdout": o.getvalue(), "stderr": e.getvalue()})
print(json.dumps(out))
"""


def _run_mains(tmp_path, argvs):
    env = {**os.environ, "PYTHONPATH": str(REPO), "JOBS_DB": f"sqlite:///{tmp_path}/results.db"}
    r = subprocess.run([sys.executable, "-c", _RUN_MAINS, json.dumps(argvs)], env=env, cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_help_and_usage_errors(tmp_path):
    argvs = [[m, "--help"] for m in CLIS] + [[m, "--no-such-option"] for m in CLIS] + [
        ["jobs.cancel"], ["jobs.requeue"], ["jobs.logs"], ["jobs.logs", "x"], ["jobs.submit"],
        ["jobs.worker", "--workers", "0"], ["jobs.worker", "--devices", "tpu"], ["jobs.worker", "--lease", "0"],
        ["jobs.worker", "--max-jobs", "0"], ["jobs.requeue", "--status", "running", "1"],
        ["jobs.prioritize", "1"], ["jobs.prioritize", "--priority", "x", "1"], ["jobs.prioritize", "--priority", "3"],
        ["jobs.prioritize", "--priority", str(2**31), "1"],
        ["rpp.experiments", "nosuch"], ["rpp.experiments", "selftest", "--cfg", "steps=ten"],
        ["rpp.experiments", "selftest", "--cfg", "stepz=1"], ["rpp.experiments", "selftest", "--device", "nosuch"],
        ["jobs.worker", "--poll", "0"], ["jobs.slot", "--threads", "0"], ["jobs.slot", "--lease", "-5"]]
    results = _run_mains(tmp_path, argvs)
    assert len(results) == len(argvs)
    for r in results:
        if r["argv"][1:] == ["--help"]:
            assert r["code"] == 0 and "usage: python -m " + r["argv"][0] in r["stdout"], r
            assert r["stderr"] == "", r
        else:  # a usage error: exit 2, the usage line, no traceback
            assert r["code"] == 2, r
            assert "usage:" in r["stderr"] and "error:" in r["stderr"] and "Traceback" not in r["stderr"], r
    assert not (tmp_path / "results.db").exists()  # no usage error touched the database


def test_concurrent_submits_of_one_grid(jq):
    path = jq.grid("race", seeds=1500)
    cmd = [sys.executable, "-m", "jobs.submit", "--db", jq.url, str(path)]
    procs = [subprocess.Popen(cmd, env=jq.env, cwd=jq.tmp, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(3)]
    results = [p.communicate(timeout=120) + (p.returncode,) for p in procs]
    assert [rc for _, _, rc in results] == [0, 0, 0], results
    assert sorted(out.split(": ", 2)[2].split(",")[0] for out, _, _ in results) == ["0 new", "0 new", "1500 new"]
    assert len(jq.jobs()) == 1500


def test_bad_input_leaves_no_database_behind(tmp_path):
    """A mistyped database path must not turn into a new empty database: the commands that act on jobs
    already there refuse it, and a submit that fails on its grid removes the file it created."""
    missing = tmp_path / "typo.db"
    grid = tmp_path / "b.yaml"
    grid.write_text("name: b\nexperiment: selftest\nseeds: 1\n"
                    "needs:\n  input: {grid: a, artefact: selftest_output, match: [seed]}\n")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    for args in (["jobs.cancel", "5"], ["jobs.requeue", "5"], ["jobs.prioritize", "--priority", "1", "5"],
                 ["jobs.submit", str(grid)]):
        r = subprocess.run([sys.executable, "-m", *args, "--db", f"sqlite:///{missing}"], env=env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert_one_clean_line(r.stderr, "submit it first" if args[0] == "jobs.submit" else "no database at")
        assert sorted(p.name for p in tmp_path.iterdir()) == ["b.yaml"], args
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00name: x")
    r = subprocess.run([sys.executable, "-m", "jobs.submit", str(binary), "--dry-run"], env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert_one_clean_line(r.stderr, str(binary), "not UTF-8")
