"""The README's results tables are what the shipped reference database gives, and reading it changes nothing."""
from __future__ import annotations

import hashlib
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

from analysis import report
from jobs import results

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "results" / "reference.db"


def _digest() -> str:
    return hashlib.sha256(REF.read_bytes()).hexdigest()


def test_every_readme_table_matches_the_reference_database():
    before = _digest()
    report._load_rl_tables()
    names = set(report.readme_tables((ROOT / "README.md").read_text()))
    done = set(results.jobs(f"sqlite:///{REF}").query("status == 'done'").grid)
    shipped = {n for n, t in report.TABLES.items() if set(t.grids) <= done}
    assert names == shipped, "every table whose runs are shipped is in the README, and only those"
    assert report.check(ROOT / "README.md", f"sqlite:///{REF}") == []
    assert _digest() == before  # reading the reference database left it as committed


def test_report_check_fails_when_a_number_drifts(tmp_path):
    readme = tmp_path / "README.md"
    text = (ROOT / "README.md").read_text()
    block = report.readme_tables(text)["inertia"]
    changed = block.replace("10 |", "9 |", 1)
    assert changed != block
    readme.write_text(text.replace(block, changed))
    out = subprocess.run([sys.executable, "-m", "analysis.report", "--check", "--readme", str(readme)],
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=120)
    assert out.returncode == 1 and "table 'inertia' differs" in out.stderr


def test_reference_runs_carry_their_reproducibility_record():
    jobs = results.jobs(f"sqlite:///{REF}")
    # finished runs, and failures the README reports (each with the error that ended it)
    failed = jobs[jobs.status == "failed"]
    assert jobs.status.isin(["done", "failed"]).all() and len(jobs) >= 84 and len(failed) <= 2
    assert failed.error.map(lambda e: isinstance(e, str) and "Error" in e).all()
    prov = jobs.provenance
    assert prov.map(lambda p: bool(p) and p["threads"] == 1 and bool(p["torch"]) and bool(p["cpu"])).all()


def test_report_without_table_names_writes_the_tables_the_database_has(tmp_path):
    """All tables at once: those whose grids the database lacks are skipped with a line saying so; a
    table asked for by name must be there (exit 1, one line)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    db = f"sqlite:///{tmp_path / 'empty.db'}"
    out = subprocess.run([sys.executable, "-m", "analysis.report", "--out", str(tmp_path / "t")],
                         env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    written = sorted(p.stem for p in (tmp_path / "t").iterdir())
    report._load_rl_tables()
    done = set(results.jobs(f"sqlite:///{REF}").query("status == 'done'").grid)
    assert written == sorted(n for n, t in report.TABLES.items() if set(t.grids) <= done)
    assert out.stdout.strip() == f"{len(written)} tables -> {tmp_path / 't'}/"
    skipped = [n for n in report.TABLES if n not in written]
    assert [line.split(":")[0] for line in out.stderr.splitlines()] == [f"skipped {n}" for n in skipped]
    out = subprocess.run([sys.executable, "-m", "analysis.report", "--db", db, "--table", "inertia"],
                         env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stderr == f"analysis.report: error: no database at {tmp_path / 'empty.db'}\n"
    out = subprocess.run([sys.executable, "-m", "analysis.report", "--db", db, "--out", str(tmp_path / "none")],
                         env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and not (tmp_path / "none").exists()  # nothing written for bad input
    shutil.copy(REF, tmp_path / "part.db")
    with sqlite3.connect(tmp_path / "part.db") as con:
        con.execute("UPDATE jobs SET grid = 'other' WHERE grid = 'inertia'")
    out = subprocess.run([sys.executable, "-m", "analysis.report", "--db", f"sqlite:///{tmp_path / 'part.db'}",
                          "--table", "inertia"], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 1 and out.stderr.count("\n") == 1 and "needs finished jobs of grid 'inertia'" in out.stderr
