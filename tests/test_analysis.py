"""analysis/: figures, tables and notebooks regenerate from a real database."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from analysis.frames import curves, setting_columns, summary_table
from jobs import results
from jobs_fixtures import run_grids

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def small_db(tmp_path_factory):
    """A database with a finished selftest grid: 2 settings x 3 seeds, 1 failed job."""
    tmp = tmp_path_factory.mktemp("analysis")
    url = f"sqlite:///{tmp / 'results.db'}"
    grid = tmp / "g.yaml"
    grid.write_text("name: agrid\nexperiment: selftest\nseeds: 3\ngrid:\n  steps: [5, 8]\n"
                    "overrides:\n  - match: {steps: 8, seed: 2}\n    set: {fail_at_step: 3}\nmax_attempts: 1\n")
    run_grids(url, tmp / "runs", grid, workers=1, timeout=120)
    return url, tmp


def test_frames_pool_seeds_per_setting(small_db):
    url, _ = small_db
    jobs = results.jobs(url, "agrid")
    assert len(jobs) == 6 and (jobs.status == "done").sum() == 5
    assert setting_columns(jobs) == ["fail_at_step", "steps"]  # both vary; seed never counts as a setting
    m = results.metrics(url, "agrid", keys=["y"])
    c = curves(m, "y", ["steps"])
    # y = step**2 in every seed: mean is exact, spread zero, and the failed job's 3 steps are counted
    assert set(c.columns) >= {"steps", "step", "mean", "std", "n"}
    row = c[(c.steps == 8) & (c.step == 2)].iloc[0]
    assert row["mean"] == 4.0 and row["n"] == 3
    assert c[(c.steps == 8) & (c.step == 5)].iloc[0]["n"] == 2
    table = summary_table(jobs, ["steps"])
    assert list(table.n) == [3, 2]
    assert table.loc[table.steps == 5, "final_y"].iloc[0] == "16 ± 0"


def test_figures_cli_writes_every_metric_and_table(small_db):
    url, tmp = small_db
    out_dir = tmp / "figs"
    out = subprocess.run([sys.executable, "-m", "analysis.figures", "--db", url, "--grid", "agrid", "--out", str(out_dir)],
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    for name in ("x.png", "y.png", "summary.md", "summary.csv", "jobs.csv"):
        assert (out_dir / name).stat().st_size > 0, name
    assert (out_dir / "x.png").read_bytes()[:4] == b"\x89PNG"
    assert pd.read_csv(out_dir / "jobs.csv").shape[0] == 6
    assert "6 jobs" in out.stdout


def test_figures_cli_unknown_grid_is_one_line(small_db):
    url, _ = small_db
    out = subprocess.run([sys.executable, "-m", "analysis.figures", "--db", url, "--grid", "nope"],
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=60)
    assert out.returncode != 0
    assert "no jobs of grid 'nope'" in out.stderr and "Traceback" not in out.stderr
    # a known grid beside an unknown one: refused before anything is drawn
    out_dir = small_db[1] / "figs_half"
    out = subprocess.run([sys.executable, "-m", "analysis.figures", "--db", url, "--grid", "agrid", "--grid", "nope",
                          "--out", str(out_dir)], env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 1 and "no jobs of grid 'nope'" in out.stderr and not out_dir.exists()


def test_misspelt_names_are_one_line_and_write_nothing(small_db):
    """A metric key or grid name the database lacks is an error, not an empty figure or report."""
    url, tmp = small_db
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out_dir = tmp / "figs_keys"
    out = subprocess.run([sys.executable, "-m", "analysis.figures", "--db", url, "--grid", "agrid", "--keys", "y",
                          "nosuch", "--out", str(out_dir)], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and "no metric 'nosuch' in grid 'agrid'" in out.stderr, out.stderr
    assert "Traceback" not in out.stderr and not out_dir.exists()
    out = subprocess.run([sys.executable, "-m", "analysis.figures", "--db", url, "--grid", "agrid", "--keys", "y",
                          "final_y", "--out", str(out_dir)], env=env, capture_output=True, text=True, timeout=60)
    # a summary metric counts as a key too
    assert out.returncode == 0 and (out_dir / "y.png").exists() and not (out_dir / "x.png").exists(), out.stderr
    assert "final_y" in (out_dir / "summary.md").read_text()
    out = subprocess.run([sys.executable, "-m", "jobs.status", "--db", url, "--grid", "nope"], env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and out.stdout == ""
    assert out.stderr.strip() == "jobs.status: error: no grid 'nope' in the database (it has agrid)"
    out = subprocess.run([sys.executable, "-m", "jobs.status", "--db", url, "--grid", "agrid"], env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.startswith("grid") and "agrid" in out.stdout, out.stderr


NOTEBOOKS = ROOT / "analysis" / "notebooks"


def _execute(notebook: Path, monkeypatch, **env) -> list:
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    for k, v in {**env, "PYTHONPATH": str(ROOT)}.items():
        monkeypatch.setenv(k, v)
    nb = nbformat.read(notebook, as_version=4)
    nbclient.NotebookClient(nb, timeout=180, kernel_name="python3",
                            resources={"metadata": {"path": str(notebook.parent)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs), "the notebook drew no figure"
    return outputs


def test_every_notebook_is_tested():
    assert {p.name for p in NOTEBOOKS.glob("*.ipynb")} == {"quickstart.ipynb", "inertia.ipynb", "rl.ipynb",
                                                           "synthetic.ipynb", "transition.ipynb", "images_uci.ipynb"}


def test_quickstart_notebook_executes(small_db, monkeypatch):
    url, _ = small_db
    _execute(NOTEBOOKS / "quickstart.ipynb", monkeypatch, JOBS_DB=url, RPP_NOTEBOOK_GRID="agrid")


@pytest.fixture(scope="module")
def inertia_db(tmp_path_factory):
    """Tiny versions of the paper's inertia grid and prior ablation, run by a real worker."""
    tmp = tmp_path_factory.mktemp("inertia")
    url = f"sqlite:///{tmp / 'results.db'}"
    tiny = ["seeds=1", "config.epochs=2", "config.ch=8", "config.n_train=32", "config.n_test=32",
            "config.batch_size=16", "config.eval_every=1", "config.checkpoint_every=0"]
    run_grids(url, tmp / "runs", (ROOT / "grids/paper/inertia.yaml", tiny),
              (ROOT / "grids/paper/inertia_prior_ablation.yaml", [*tiny, "grid.basic_prior_var=[0.001,1.0]"]))
    return url, tmp


def test_inertia_table_and_figures(inertia_db):
    url, tmp = inertia_db
    out = subprocess.run([sys.executable, "-m", "analysis.inertia", "--db", url, "--out", str(tmp / "figs")],
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    table = (tmp / "figs" / "inertia_table.md").read_text().splitlines()
    assert table[0] == "| dataset | MLP | EMLP | RPP-EMLP | RPP equivariance error | seeds |"
    assert [r.split(" | ")[0] for r in table[2:]] == ["| inertia", "| modified_inertia"]
    assert all(r.endswith("| 1 |") and "±" not in r for r in table[2:])  # one seed: a value, no spread
    abl = (tmp / "figs" / "inertia_prior_ablation.md").read_text().splitlines()
    assert [r.split(" | ")[0] for r in abl[2:]] == ["| 0.001", "| 1.0"]
    for name in ("inertia_test_mse.png", "inertia_prior_ablation.png"):
        assert (tmp / "figs" / name).read_bytes()[:4] == b"\x89PNG"
    # an ablation grid asked for by name must exist (the default one is drawn only if present)
    out = subprocess.run([sys.executable, "-m", "analysis.inertia", "--db", url, "--ablation-grid", "nosuch",
                          "--out", str(tmp / "figs_abl")], env={**os.environ, "PYTHONPATH": str(ROOT)},
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 1 and "no jobs of grid 'nosuch'" in out.stderr and not (tmp / "figs_abl").exists()


def test_inertia_notebook_executes(inertia_db, monkeypatch):
    url, _ = inertia_db
    outputs = _execute(NOTEBOOKS / "inertia.ipynb", monkeypatch, JOBS_DB=url)
    assert any("RPP-EMLP" in o.get("data", {}).get("text/markdown", "") for o in outputs)


@pytest.mark.parametrize("notebook,grid_env", [("quickstart.ipynb", "RPP_NOTEBOOK_GRID"),
                                               ("inertia.ipynb", "RPP_INERTIA_GRID"), ("rl.ipynb", "RPP_RL_GRID"),
                                               ("synthetic.ipynb", "RPP_UNUSED"), ("transition.ipynb", "RPP_UNUSED"),
                                               ("images_uci.ipynb", "RPP_UNUSED")])
@pytest.mark.parametrize("where", ["no_database", "no_grid"])
def test_notebooks_say_which_grid_to_run(small_db, tmp_path, monkeypatch, notebook, grid_env, where):
    """On a database without their grid (make demo's, say), or no database at all, every notebook runs
    to the end and says in one output what to run."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    url = small_db[0] if where == "no_grid" else f"sqlite:///{tmp_path / 'none.db'}"
    for k, v in {"JOBS_DB": url, "PYTHONPATH": str(ROOT), grid_env: "not_here"}.items():
        monkeypatch.setenv(k, v)
    nb = nbformat.read(NOTEBOOKS / notebook, as_version=4)
    nbclient.NotebookClient(nb, timeout=180, kernel_name="python3",
                            resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs)
    assert "python -m jobs.submit" in text or "make demo" in text, text
    assert not (tmp_path / "none.db").exists()


def test_summary_csv_is_numeric(small_db):
    url, tmp = small_db
    out = subprocess.run([sys.executable, "-m", "analysis.figures", "--db", url, "--grid", "agrid", "--out",
                          str(tmp / "csv")], env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    df = pd.read_csv(tmp / "csv" / "summary.csv")
    assert {"final_y_mean", "final_y_std", "n"} <= set(df.columns)
    assert df.final_y_mean.dtype.kind == "f" and df.n.dtype.kind == "i"
    assert sorted(df.n) == [2, 3]


def test_sweep_grid_marks_the_best_cell_and_a_row_of_mixed_seed_counts():
    """A prior sweep's grid: mean ± std where a cell has several seeds, the lowest mean in bold, '-' for a
    cell not run, and the seeds per row as a range where the row's cells differ."""
    from analysis.frames import sweep_grid

    frame = pd.DataFrame({"a": [1.0, 1.0, 10.0, 10.0], "b": [0.1, 1.0, 0.1, 1.0], "mean": [0.5, 0.2, 0.3, 0.4],
                          "std": [0.1, float("nan"), 0.05, 0.02], "n": [2, 1, 2, 2]})
    g = sweep_grid(frame.drop(index=3), "a", "b", "a / b").set_index("a / b")
    assert g.loc["1", "0.1"] == "0.5 ± 0.1" and g.loc["1", "1"] == "**0.2**" and g.loc["10", "1"] == "-"
    assert g.seeds.to_dict() == {"1": "1-2", "10": "2"}
    assert sweep_grid(frame, "a", "b", "a / b").seeds.tolist() == ["1-2", "2"]
