"""analysis.synthetic on a real database: tiny windy pendulum grids under both protocols, run by real
workers, then the CLI (tables, CSV, figure) and the README table's builder."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from jobs import results
from jobs_fixtures import run_grids

ROOT = Path(__file__).resolve().parents[1]
TINY = ["config.epochs=2", "config.ch=16", "config.num_layers=1", "config.n_train=32", "config.n_test=32",
        "config.batch_size=32", "config.eval_every=1", "config.checkpoint_every=0", "config.method=rk4"]


@pytest.fixture(scope="module")
def windy_db(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("synthetic")
    url = f"sqlite:///{tmp / 'results.db'}"
    small = ["config.epochs=2", "config.ch=16", "config.num_layers=1", "config.n_train=64", "config.n_test=64",
             "config.batch_size=32", "config.eval_every=1", "config.checkpoint_every=0"]
    run_grids(url, tmp / "runs", (ROOT / "grids/paper/windy_pendulum.yaml", ["seeds=[0,1]", *TINY]),
              (ROOT / "grids/paper/windy_pendulum_original.yaml", ["seeds=[0]", "grid.model=[mlp,rpp]", *TINY]),
              (ROOT / "grids/paper/windy_pendulum_decayed_baselines.yaml", ["seeds=[0]", "grid.model=[mlp]", *TINY]),
              (ROOT / "grids/paper/windy_pendulum_objax_adam.yaml", ["seeds=[0]", "grid.model=[mlp]", *TINY]),
              (ROOT / "grids/paper/windy_pendulum_objax_adam_early_rpp.yaml", ["seeds=[0]", *TINY]),
              (ROOT / "grids/paper/windy_pendulum_objax_adam_dense.yaml", ["seeds=[0]", "grid.model=[rpp]", *TINY]),
              (ROOT / "grids/paper/inertia.yaml", ["seeds=[0]", *small]),
              (ROOT / "grids/paper/equivariance_learned.yaml",
               ["seeds=[0,1]", "config.epochs=31", "config.ch=16", "config.num_layers=1", "config.n_train=64",
                "config.n_test=64", "config.batch_size=32", "config.checkpoint_every=0"]),
              (ROOT / "grids/paper/symmetry_inertia.yaml", ["seeds=[0,1]", *small]),
              (ROOT / "grids/paper/prior_var_modified_inertia.yaml",
               ["seeds=[0]", "grid.equiv_prior_var=[0.5,5.0]", "grid.basic_prior_var=[0.5,5.0]", *small]),
              timeout=900)
    return url, tmp


def test_both_protocols_ran(windy_db):
    url, _ = windy_db
    ours, orig = results.jobs(url, "windy_pendulum"), results.jobs(url, "windy_pendulum_original")
    assert (ours.status == "done").all() and len(ours) == 6
    assert (orig.status == "done").all() and set(orig.model) == {"mlp", "rpp"}
    assert orig["summary.val_mse"].notna().all() and "summary.val_mse" not in ours


def test_synthetic_cli_writes_table_csv_and_figure(windy_db):
    url, tmp = windy_db
    out = subprocess.run([sys.executable, "-m", "analysis.synthetic", "--db", url, "--out", str(tmp / "figs")],
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr
    table = (tmp / "figs" / "windy_pendulum_table.md").read_text().splitlines()
    assert table[0] == "| protocol | MLP | EMLP | RPP-EMLP | epochs | seeds |"
    labels = [r.split(" | ")[0].lstrip("| ") for r in table[2:]]
    assert labels == ["ours: exact data, test split", "original protocol: val split (the paper's number)",
                      "original protocol: held-out test split",
                      "original protocol and optimiser (objax's Adam): val split",
                      "original protocol and optimiser (objax's Adam): held-out test split",
                      "original protocol and optimiser, RPP initialised as before 24f7264: val split",
                      "original protocol and optimiser, Adam's moments on the dense weight entries as the "
                      "original's: val split",
                      "original protocol, MLP and EMLP decayed as its runner did before 4018c0c: val split",
                      "original code's table (10 trials, val split)"]
    assert "±" in table[2] and table[2].endswith("| 2 | 2 / 2 / 2 |")  # two seeds of ours: a spread; 2 epochs
    assert table[3].endswith("| 1 / 0 / 1 |")  # the original protocol ran MLP and RPP only
    assert table[5].endswith("| - | - | 2 | 1 / 0 / 0 |") and table[6].endswith("| 1 / 0 / 0 |")  # objax's Adam: MLP
    assert table[7].startswith("| original protocol and optimiser, RPP") and table[7].endswith("| 0 / 0 / 1 |")
    assert table[8].endswith("| 0 / 0 / 1 |")  # the dense-moment objax runs: RPP only here
    assert table[9].endswith("| - | - | 2 | 1 / 0 / 0 |")  # the decayed baselines: the MLP only here
    csv = pd.read_csv(tmp / "figs" / "windy_pendulum_table.csv")
    assert {"protocol", "model", "mean", "std", "n"} <= set(csv.columns) and csv["mean"].dtype == float
    for name in ("windy_pendulum", "prior_var_modified_inertia", "equivariance_learned"):
        for suffix in ("png", "pdf"):
            assert (tmp / "figs" / f"{name}.{suffix}").stat().st_size > 5000, name
    heat = pd.read_csv(tmp / "figs" / "prior_var_modified_inertia.csv")
    assert len(heat) == 4 and set(heat.equiv_prior_var) == {0.5, 5.0} and (heat.n == 1).all()
    assert not (tmp / "figs" / "prior_var_windy_pendulum.png").exists()  # no runs of that grid
    for suffix in ("png", "pdf"):
        assert (tmp / "figs" / f"symmetry.{suffix}").stat().st_size > 5000
    sym = pd.read_csv(tmp / "figs" / "symmetry_inertia.csv")
    assert list(sym["model group"]) == ["exact: O(3)", "misspecified: SL(3)"] and (sym.seeds == "2 / 2 / 2").all()
    assert not (tmp / "figs" / "symmetry_pendulum.csv").exists()
    assert not (tmp / "figs" / "symmetry_objax_adam.png").exists()  # no runs of symmetry_pendulum_objax_adam
    curves = pd.read_csv(tmp / "figs" / "windy_pendulum_optimisers.csv")  # MLP under both optimisers, RPP torch's
    assert list(zip(curves.model, curves.optimiser)) == [("MLP", "torch's Adam"), ("MLP", "objax's Adam"),
                                                         ("RPP-EMLP", "torch's Adam")]
    assert curves["train MSE, epoch 1000"].notna().all() and (curves.seeds == 1).all()
    learned = (tmp / "figs" / "equivariance_learned.md").read_text().splitlines()
    assert learned[0] == ("| task | after 6 epochs | after 16 epochs | after 31 epochs | original (after 31) "
                          "| rpp.nn measure (after 31) | test MSE (end) | seeds |")
    assert [r.split(" | ")[0].lstrip("| ") for r in learned[2:]] == ["inertia (exact O(3))",
                                                                    "modified inertia (O(2) left)"]
    assert all("±" in r and r.endswith("| 2 |") for r in learned[2:])  # two seeds: a spread at every epoch
    assert "| 0.073 |" in learned[2] and "| 0.121 |" in learned[3]


def test_readme_table_is_registered(windy_db):
    from analysis import report

    report._load_rl_tables()
    assert report.TABLES["windy_pendulum_protocols"].grids == ("windy_pendulum", "windy_pendulum_original",
                                                              "windy_pendulum_objax_adam",
                                                              "windy_pendulum_objax_adam_early_rpp",
                                                              "windy_pendulum_objax_adam_dense",
                                                              "windy_pendulum_decayed_baselines")
    md = report.compute("windy_pendulum_protocols", windy_db[0])
    assert "original code's table" in md and "0.000936" in md
    md = report.compute("symmetry_inertia", windy_db[0]).splitlines()
    assert md[0] == "| task | model group | MLP | EMLP | RPP-EMLP | RPP equivariance error | seeds |"
    assert len(md) == 4 and all(r.count("**") == 2 for r in md[2:])  # one lowest mean per row, in bold
    md = report.compute("prior_var_modified_inertia", windy_db[0]).splitlines()
    assert md[0] == "| equiv / basic prior var | 0.5 | 5 | seeds |" and len(md) == 4
    assert sum(r.count("**") for r in md) == 2
    with pytest.raises(SystemExit, match="symmetry_pendulum"):
        report.compute("symmetry_pendulum", windy_db[0])
    assert report.TABLES["equivariance_learned"].metric_keys == ("equivariance_error_scaled", "equivariance_error")
    md = report.compute("equivariance_learned", windy_db[0]).splitlines()
    assert len(md) == 4 and "| 0.121 |" in md[3]


def test_synthetic_notebook_executes(windy_db, monkeypatch):
    from test_analysis import NOTEBOOKS, _execute

    outputs = _execute(NOTEBOOKS / "synthetic.ipynb", monkeypatch, JOBS_DB=windy_db[0])
    md = [o.get("data", {}).get("text/markdown", "") for o in outputs]
    assert any("original code's table" in t for t in md)
    assert any(t.startswith("**equivariance learned**") and "| 0.121 |" in t for t in md)
    assert any(t.startswith("**symmetry inertia**") for t in md)


def test_synthetic_cli_draws_whatever_grids_finished(tmp_path):
    """A database with one synthetic grid gets its figures, not an error about the others; one with none
    gets one line naming them and no output folder."""
    url = f"sqlite:///{tmp_path / 'results.db'}"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cli = [sys.executable, "-m", "analysis.synthetic", "--db", url, "--out"]
    subprocess.run([sys.executable, "-m", "jobs.submit", str(ROOT / "grids/paper/prior_var_modified_inertia.yaml"),
                    "--db", url, "seeds=[0]", "grid.equiv_prior_var=[5.0]", "grid.basic_prior_var=[5.0]",
                    "config.epochs=2", "config.ch=16", "config.num_layers=1", "config.n_train=64",
                    "config.n_test=64", "config.batch_size=32", "config.checkpoint_every=0"],
                   env=env, check=True, capture_output=True, timeout=120)
    none = subprocess.run([*cli, str(tmp_path / "none")], env=env, capture_output=True, text=True, timeout=180)
    assert none.returncode == 1 and not (tmp_path / "none").exists()
    assert none.stderr.count("\n") == 1 and "no finished jobs of grids windy_pendulum" in none.stderr
    assert "prior_var_modified_inertia" in none.stderr
    run_grids(url, tmp_path / "runs", timeout=300)
    out = subprocess.run([*cli, str(tmp_path / "figs")], env=env, capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == [
        "prior_var_modified_inertia.csv", "prior_var_modified_inertia.pdf", "prior_var_modified_inertia.png"]


def test_symmetry_table_reads_the_logged_error_when_the_summary_lacks_it():
    """The windy pendulum experiment (symmetry_pendulum's) logs its equivariance error during training
    only: the table takes each RPP job's last logged value; a summary's value wins where there is one."""
    from analysis.frames import spread
    from analysis.synthetic import symmetry_table

    rows, logged = [], []
    for i, (group, model, seed) in enumerate((g, m, s) for g in ("O2eR3", "SO3") for m in ("mlp", "emlp", "rpp")
                                             for s in (0, 1)):
        rows.append({"job_id": i, "grid": "symmetry_pendulum", "status": "done", "group": group, "model": model,
                     "seed": seed, "summary.test_mse": 1e-4 * (1 + i)})
        if model == "rpp":
            final = (0.002 if group == "O2eR3" else 0.02) * (1 + seed)
            logged += [{"job_id": i, "key": "equivariance_error", "step": 9, "value": 1.0},
                       {"job_id": i, "key": "equivariance_error", "step": 99, "value": final}]
    t = symmetry_table(pd.DataFrame(rows), pd.DataFrame(logged))
    assert list(t["model group"]) == ["exact: O(2) about z", "misspecified: SO(3)"]
    assert list(t["RPP equivariance error"]) == [spread(pd.Series([0.002, 0.004]), 2, bounds=False),
                                                 spread(pd.Series([0.02, 0.04]), 2, bounds=False)]
    assert t["RPP equivariance error"].iloc[0].startswith("0.003 ± ")
    assert (t.seeds == "2 / 2 / 2").all()
    with_summary = pd.DataFrame(rows).assign(**{"summary.equivariance_error": float("nan")})
    with_summary.loc[(with_summary.model == "rpp") & (with_summary.group == "SO3"), "summary.equivariance_error"] = 0.5
    t = symmetry_table(with_summary, pd.DataFrame(logged))
    assert t["RPP equivariance error"].iloc[1].startswith("0.5 ± 0")


def test_decayed_symmetry_table_puts_the_decayed_baselines_beside_the_plain_grids_rpp():
    """symmetry_pendulum_decayed_baselines' table: MLP and EMLP from the decayed grid (the plain grid's
    undecayed ones left out), RPP from the plain grid; the baselines' columns name their prior."""
    from analysis.frames import spread
    from analysis.synthetic import decayed_symmetry_table

    def jobs(grid, models, offset, **extra):
        return pd.DataFrame([{"job_id": offset + i, "grid": grid, "status": "done", "group": g, "model": m, "seed": s,
                              "summary.test_mse": (offset + i + 1) * 1e-4, **extra}
                             for i, (g, m, s) in enumerate((g, m, s) for g in ("O2eR3", "SO3") for m in models
                                                           for s in (0, 1))])

    plain = jobs("symmetry_pendulum", ("mlp", "emlp", "rpp"), 0)
    decayed = jobs("symmetry_pendulum_decayed_baselines", ("mlp", "emlp"), 100, baseline_prior_var=10.0)
    t = decayed_symmetry_table(decayed, plain)
    assert list(t.columns[:5]) == ["task", "model group", "MLP, prior var 10", "EMLP, prior var 10", "RPP-EMLP"]
    exact_mlp = decayed[(decayed.group == "O2eR3") & (decayed.model == "mlp")]["summary.test_mse"]
    exact_rpp = plain[(plain.group == "O2eR3") & (plain.model == "rpp")]["summary.test_mse"]
    assert t["MLP, prior var 10"].iloc[0].strip("*") == spread(exact_mlp, 3)
    assert t["RPP-EMLP"].iloc[0].strip("*") == spread(exact_rpp, 3)
    assert t["RPP-EMLP"].iloc[0].startswith("**")  # the plain RPP's errors are the smallest here
    assert (t.seeds == "2 / 2 / 2").all()


def test_objax_symmetry_grid_reports_the_val_split_in_a_figure_of_its_own(tmp_path):
    """symmetry_pendulum_objax_adam (the original runners' protocol) is scored on its val split, as the
    original's plotter read it, and drawn in symmetry_objax_adam.png, not in symmetry.png's panels."""
    import matplotlib

    matplotlib.use("Agg")
    from analysis.frames import spread
    from analysis.synthetic import SYMMETRY_FIGURES, symmetry_figure, symmetry_table

    rows = [{"job_id": i, "grid": "symmetry_pendulum_objax_adam", "status": "done", "group": g, "model": m, "seed": s,
             "summary.val_mse": 1e-4 * (i + 1), "summary.test_mse": 1.0}
            for i, (g, m, s) in enumerate((g, m, s) for g in ("O2eR3", "SO3") for m in ("mlp", "emlp", "rpp")
                                          for s in (0, 1))]
    jobs = pd.DataFrame(rows)
    t = symmetry_table(jobs)
    exact_mlp = jobs[(jobs.group == "O2eR3") & (jobs.model == "mlp")]["summary.val_mse"]
    assert t["MLP"].iloc[0].strip("*") == spread(exact_mlp, 3)
    assert t["task"].iloc[0] == "double spring pendulum, original protocol and objax's Adam"
    assert SYMMETRY_FIGURES["symmetry"] == ("symmetry_inertia", "symmetry_pendulum")
    paths = symmetry_figure({"symmetry_pendulum_objax_adam": jobs}, tmp_path / "symmetry_objax_adam")
    assert [p.suffix for p in paths] == [".png", ".pdf"] and all(p.stat().st_size > 5000 for p in paths)


def test_optimiser_curves_table_finds_where_the_reference_curve_reaches_the_other_final():
    """Two seeds per model; torch's MLP curve falls as 1/epoch, objax's MLP ends at torch's epoch-400
    value: the table reads the curves at epochs 250/500/1000 (geometric means over seeds), the fall over
    the second half, and epoch 400 for objax's final; a model whose reference never gets as low says so."""
    import numpy as np

    from analysis.synthetic import optimiser_curves_table

    frames, jid = {}, 0
    steps = np.append(np.arange(0, 1000, 10), 999)  # logged after epochs 1, 11, ..., 991 and at the last step
    shapes = {"windy_pendulum_original": {"mlp": lambda e: 1.0 / (e + 1), "rpp": lambda e: 0.01 + 0 * e},
              "windy_pendulum_objax_adam": {"mlp": lambda e: 1.0 / (0.4 * e + 1), "rpp": lambda e: 0.005 + 0 * e}}
    for grid, models in shapes.items():
        jobs, rows = [], []
        for model, f in models.items():
            for seed, scale in ((0, 0.5), (1, 2.0)):  # geometric mean of the two seeds: f itself
                jobs.append({"job_id": jid, "grid": grid, "status": "done", "model": model, "seed": seed,
                             "n_train": 500, "batch_size": 500})
                rows += [{"job_id": jid, "key": "train_mse", "step": int(s), "value": scale * f(s + 1)} for s in steps]
                jid += 1
        frames[grid], frames[f"{grid}.metrics"] = pd.DataFrame(jobs), pd.DataFrame(rows)
    t = optimiser_curves_table(frames).set_index(["model", "optimiser"])
    torch_mlp, objax_mlp = t.loc[("MLP", "torch's Adam")], t.loc[("MLP", "objax's Adam")]
    assert torch_mlp["train MSE, epoch 250"] == f"{1 / 242:.3g}"  # the last logged step at or before epoch 250
    assert torch_mlp["train MSE, epoch 1000"] == f"{1 / 1001:.3g}"
    assert torch_mlp["fall, epochs 500-1000"] == f"{1001 / 492:.2g}x"
    assert objax_mlp["torch's Adam reaches this final at epoch"] == "401"  # 1/(e+1) <= 1/(0.4*1000+1)
    assert torch_mlp["torch's Adam reaches this final at epoch"] == ""
    assert t.loc[("RPP-EMLP", "objax's Adam"), "torch's Adam reaches this final at epoch"] == "never (ends at 0.01)"
    assert (t.seeds == "2").all() and "EMLP" not in t.index.get_level_values(0)
