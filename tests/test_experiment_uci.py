"""The UCI experiment: its loaders on files in the formats it reads, the grid layout, a missing data set
refused at submit, the models' paths and priors, and a short run per model."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("sklearn")

from rpp.experiments import PrintLogger, ValidationError, get  # noqa: E402
from rpp.experiments.uci import as_images, build_net, grid_shape, load  # noqa: E402


def test_loaders_read_mat_and_csv_in_file_order(tmp_path):
    from scipy.io import savemat

    rows = np.arange(40, dtype=float).reshape(8, 5)
    (tmp_path / "energy").mkdir()
    savemat(tmp_path / "energy" / "energy.mat", {"data": rows})
    np.savetxt(tmp_path / "yacht.csv", rows, delimiter=",")
    np.testing.assert_array_equal(load("energy", tmp_path), rows)
    np.testing.assert_array_equal(load("yacht", tmp_path), rows)
    d = load("diabetes", tmp_path)
    assert d.shape == (442, 11)
    from rpp.experiments.uci import digest

    assert digest(load("energy", tmp_path)) == digest(load("yacht", tmp_path)) != digest(rows + 1)
    assert digest(d) == "839c546b0b4ac02c"  # scikit-learn's bundled diabetes, unscaled (the README's)
    with pytest.raises(FileNotFoundError, match="concrete.mat"):
        load("concrete", tmp_path)


def test_features_are_zero_padded_row_major_on_the_original_grids():
    assert grid_shape("energy", 8) == (3, 3) and grid_shape("wine", 11) == (4, 3)
    assert grid_shape("diabetes", 10) == (4, 4) and grid_shape("yacht", 6) == (3, 2)
    img = as_images(np.arange(1, 9, dtype=float)[None], (3, 3))
    np.testing.assert_array_equal(img[0, 0], [[1, 2, 3], [4, 5, 6], [7, 8, 0]])


def test_missing_data_set_fails_at_submit_with_one_line(tmp_path):
    exp = get("uci")
    with pytest.raises(ValidationError, match=f"dataset: UCI data set 'energy' not found: expected {tmp_path}"):
        exp.validate({"dataset": "energy", "data_dir": str(tmp_path)})
    exp.validate({"dataset": "diabetes"})  # bundled: always there


def test_models_have_the_paths_and_priors_they_name():
    from rpp.nn import RPPConv

    cfg = {"ch": 8, "num_layers": 2, "conv_wd": 1e-4, "basic_wd": 1e-2}
    layers = {m: [x for x in build_net(m, (3, 3), cfg, 100, "cpu").modules() if isinstance(x, RPPConv)]
              for m in ("conv", "mlp", "rpp")}
    assert all(x.linear is None for x in layers["conv"]) and all(x.conv is None for x in layers["mlp"])
    assert all(x.conv is not None and x.linear is not None for x in layers["rpp"])
    # the original's weight decays as prior variances at 100 examples: 1 / (2 n wd)
    assert [x.equiv_prior_var for x in layers["rpp"]] == pytest.approx([50.0, 50.0])
    assert [x.basic_prior_var for x in layers["rpp"]] == pytest.approx([0.5, 0.5])
    assert all(x.equiv_prior_var is None and x.basic_prior_var is None for x in layers["conv"] + layers["mlp"])


@pytest.mark.parametrize("model", ["conv", "mlp", "rpp"])
def test_short_runs_learn(model, tmp_path):
    exp = get("uci")
    base = {"model": model, "ch": 16, "num_layers": 2, "standardize": "zscore", "checkpoint_every": 0,
            "eval_every": 50, "lr": 3e-3}
    before = exp.run(exp.validate({**base, "epochs": 1, "lr": 0.0}), PrintLogger(tmp_path / "a", every=10**9))
    after = exp.run(exp.validate({**base, "epochs": 100}), PrintLogger(tmp_path / "b", every=10**9))
    assert after["test_rmse"] < 0.9 * before["test_rmse"], (before, after)
    assert np.isfinite(after["test_nll"]) and after["grid"] == "4x4" and after["n_train"] == 353


def test_smoke_grid_and_analysis(tmp_path, monkeypatch):
    """grids/smoke/uci.yaml through a real worker, then analysis.images_uci's CLI and the README table builder."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from jobs_fixtures import run_grids

    root = Path(__file__).resolve().parents[1]
    url = f"sqlite:///{tmp_path / 'r.db'}"
    run_grids(url, tmp_path / "runs", root / "grids/smoke/uci.yaml", root / "grids/smoke/uci_prior_sweep.yaml")
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-m", "analysis.images_uci", "--db", url, "--out", str(tmp_path / "f")],
                         env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    table = (tmp_path / "f" / "uci_table.md").read_text().splitlines()
    assert table[0] == "| dataset | model | test RMSE | test NLL | epochs | seeds |"
    assert [r.split(" | ")[1] for r in table[2:]] == ["conv", "MLP", "RPP (conv + FC)"]
    assert table[2:][0].count("**") + table[2:][1].count("**") + table[2:][2].count("**") == 2  # one best
    assert (tmp_path / "f" / "uci_test_rmse.png").stat().st_size > 5000
    # the prior sweep: its own heat map (its RPP runs are not the table's RPP row)
    sweep = (tmp_path / "f" / "uci_prior_sweep_smoke.csv").read_text().splitlines()
    assert sweep[0] == "conv_wd,basic_wd,mean,std,n" and len(sweep) == 5
    assert (tmp_path / "f" / "uci_prior_sweep_smoke.png").stat().st_size > 5000
    from test_analysis import NOTEBOOKS, _execute

    outputs = _execute(NOTEBOOKS / "images_uci.ipynb", monkeypatch, JOBS_DB=url)
    assert any("RPP (conv + FC)" in o.get("data", {}).get("text/markdown", "") for o in outputs)


def test_nll_noise_from_held_out_rows(tmp_path):
    """val_fraction keeps training rows out to fit the NLL's noise variance; 0 (default) is the old run."""
    exp = get("uci")
    base = {"model": "mlp", "ch": 8, "num_layers": 2, "epochs": 2, "checkpoint_every": 0, "eval_every": 1}
    old = exp.run(exp.validate(base), PrintLogger(tmp_path / "a", every=10**9))
    new = exp.run(exp.validate({**base, "val_fraction": 0.2}), PrintLogger(tmp_path / "b", every=10**9))
    assert (old["n_train"], old["n_val"], old["n_test"]) == (353, 0, 89) and "val_rmse" not in old
    assert (new["n_train"], new["n_val"], new["n_test"]) == (282, 71, 89) and new["val_rmse"] > 0
    assert exp.identity(exp.validate(base)) == exp.identity(exp.validate({**base, "val_fraction": 0.0}))
    with pytest.raises(ValueError, match="below 0.9"):
        exp.run(exp.validate({**base, "val_fraction": 0.95}), PrintLogger(tmp_path / "c", every=10**9))


def test_table_keeps_each_setting_apart():
    """Rows differing in standardisation or in the held-out noise fit are separate blocks of the table, of
    the CSV and of the figure, not pooled seeds of one model (jobs from before val_fraction have none)."""
    import pandas as pd

    from analysis.images_uci import labelled, numbers, table

    rows = []
    for st, vf in (("none", float("nan")), ("zscore", float("nan")), ("zscore", 0.15)):
        for m, rmse in (("conv", 3.0), ("mlp", 2.0), ("rpp", 1.0)):
            for seed in (0, 1):
                rows.append({"experiment": "uci", "status": "done", "grid": f"g{vf}", "dataset": "diabetes",
                             "standardize": st, "val_fraction": vf, "model": m, "seed": seed, "epochs": 5,
                             "conv_wd": 1e-4, "basic_wd": 1e-2,
                             "summary.test_rmse": rmse + (st == "zscore") * 10 + (vf == 0.15) * 100 + seed,
                             "summary.test_nll": 1.0})
    jobs = pd.DataFrame(rows)
    assert list(dict.fromkeys(labelled(jobs).dataset)) == [
        "diabetes", "diabetes (zscore)", "diabetes (zscore, NLL noise on 15% held out)"]
    t = table(jobs)
    assert len(t) == 9 and (t.seeds == "2").all()
    n = numbers(jobs).set_index(["dataset", "model"])
    assert n.loc[("diabetes", "rpp"), "rmse_mean"] == 1.5
    assert n.loc[("diabetes (zscore, NLL noise on 15% held out)", "conv"), "rmse_mean"] == 113.5
    assert (n.n == 2).all()


def _sweep_jobs():
    """A raw-target prior sweep with held-out rows (3 seeds x 2 x 2 decays), a conv decay sweep (tuned
    baselines) and the fixed-decay grid, where the RPP cell best on the test rows, (1, 1), is never the
    best on the held-out ones."""
    import pandas as pd

    common = {"experiment": "uci", "status": "done", "dataset": "diabetes", "standardize": "none",
              "val_fraction": 0.15, "epochs": 5}
    val = {(1e-4, 1e-2): 60.0, (1e-4, 100.0): 50.0, (1.0, 1e-2): 55.0, (1.0, 1.0): 58.0}
    test = {(1e-4, 1e-2): 64.0, (1e-4, 100.0): 57.0, (1.0, 1e-2): 62.0, (1.0, 1.0): 40.0}
    rows = []
    for seed in (0, 1, 2):
        for (cw, bw), v in val.items():
            # seed 2 prefers (1, 1e-2) on its held-out rows
            vv = v - 10.0 if (seed == 2 and (cw, bw) == (1.0, 1e-2)) else v
            rows.append({**common, "grid": "sweep", "model": "rpp", "seed": seed, "conv_wd": cw, "basic_wd": bw,
                         "summary.val_rmse": vv + seed, "summary.test_rmse": test[(cw, bw)] + seed,
                         "summary.test_nll": 5.0})
        for cw, v, t in ((1e-4, 58.0, 56.0), (1.0, 54.0, 60.0)):  # conv: the held-out rows prefer decay 1
            rows.append({**common, "grid": "baselines", "model": "conv", "seed": seed, "conv_wd": cw, "basic_wd": 1e-2,
                         "baseline_decay": True, "summary.val_rmse": v, "summary.test_rmse": t + seed,
                         "summary.test_nll": 5.2})
        for m, t in (("conv", 56.0), ("mlp", 61.0), ("rpp", 64.0)):
            rows.append({**common, "grid": "ref", "model": m, "seed": seed, "conv_wd": 1e-4, "basic_wd": 1e-2,
                         "baseline_decay": False, "summary.val_rmse": 0.0, "summary.test_rmse": t + seed,
                         "summary.test_nll": 5.5})
        # the same grid's z-scored runs: another setting, never in this selection's table
        rows.append({**common, "grid": "ref", "model": "conv", "seed": seed, "conv_wd": 1e-4, "basic_wd": 1e-2,
                     "standardize": "zscore", "baseline_decay": False, "summary.val_rmse": 0.0,
                     "summary.test_rmse": 1.0, "summary.test_nll": 1.0})
    frame = pd.DataFrame(rows)
    # as jobs.results gives them, one frame per grid, each indexed from 0: concatenated, labels repeat
    return pd.concat([frame[frame.grid == g].reset_index(drop=True) for g in ("sweep", "baselines", "ref")])


def test_decays_chosen_on_held_out_rows_not_test():
    """uci_selected: per model and seed the sweep's decays with the lowest val_rmse, whatever the test
    rows say; the fixed-decay grid's conv, MLP and RPP beside them, the lowest mean in bold; the sweep
    grids (RPP's and the tuned baselines') stay out of the main table."""
    from analysis.images_uci import selected, selected_table, sweep_grids, table

    jobs = _sweep_jobs()
    assert sweep_grids(jobs) == {"sweep", "baselines"}
    pick = selected(jobs)
    rpp = pick[pick.model == "rpp"].set_index("seed")
    assert list(zip(rpp.conv_wd, rpp.basic_wd)) == [(1e-4, 100.0), (1e-4, 100.0), (1.0, 1e-2)]
    assert list(rpp["summary.test_rmse"]) == [57.0, 58.0, 64.0]
    conv = pick[pick.model == "conv"]
    assert list(conv.conv_wd) == [1.0] * 3 and list(conv["summary.test_rmse"]) == [60.0, 61.0, 62.0]
    t = selected_table(jobs)
    assert list(zip(t.model, t.decays)) == [("conv", "fixed"), ("MLP", "fixed"), ("RPP (conv + FC)", "fixed"),
                                            ("conv", "chosen on held-out rows"),
                                            ("RPP (conv + FC)", "chosen on held-out rows")]
    assert list(t["decays (conv, FC)"]) == ["none", "none", "(0.0001, 0.01)", "(1, -) x3",
                                            "(0.0001, 100) x2, (1, 0.01) x1"]
    assert t["test RMSE"].iloc[0].startswith("**57 ± 1")  # the untuned conv (57) beats the chosen RPP (59.7)
    assert t["test RMSE"].iloc[4].startswith("59.7 ± ") and (t.seeds == "3").all()
    assert sum("**" in v for v in t["test RMSE"]) == 1
    main = table(jobs[jobs.standardize == "none"])
    assert list(main.model) == ["conv", "MLP", "RPP (conv + FC)"] and main["test RMSE"].iloc[0].startswith("**57 ± 1")
    with pytest.raises(ValueError, match="one setting"):
        selected_table(jobs.assign(standardize=["zscore" if g == "baselines" else s
                                                for g, s in zip(jobs.grid, jobs.standardize)]))
    # a sweep without held-out rows has nothing to choose on
    assert selected(jobs.drop(columns="summary.val_rmse")).empty


def test_sweep_outputs_include_the_selection(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import pandas as pd

    from analysis.images_uci import sweep_figures

    written = {p.name for p in sweep_figures(_sweep_jobs(), tmp_path)}
    assert {"sweep.csv", "sweep.png", "sweep_selected.md", "sweep_selected.csv"} <= written
    assert not any(n.startswith("baselines") for n in written)  # no RPP rows: no heat map of its own
    md = (tmp_path / "sweep_selected.md").read_text()
    assert "chosen on held-out rows" in md and "**57 ± 1" in md and "(1, -) x3" in md
    csv = pd.read_csv(tmp_path / "sweep_selected.csv")
    assert list(csv.columns) == ["model", "seed", "conv_wd", "basic_wd", "val_rmse", "test_rmse", "test_nll"]
    assert len(csv) == 6


@pytest.mark.parametrize("model", ["conv", "mlp"])
def test_baseline_decay_puts_the_decay_on_the_baselines_one_path(model):
    """baseline_decay: the conv model's convolutions get conv_wd, the MLP's layers basic_wd; without it
    (the original, and every job before the option) the baselines carry no prior."""
    import torch

    from rpp.experiments.uci import build_net

    exp = get("uci")
    cfg = exp.validate({"model": model, "ch": 4, "num_layers": 2, "conv_wd": 1.0, "basic_wd": 3.0})
    flat = build_net(model, (4, 4), cfg, 100, torch.device("cpu"))
    assert float(torch.as_tensor(flat.prior_penalty()).detach()) == 0.0
    decayed = build_net(model, (4, 4), {**cfg, "baseline_decay": True}, 100, torch.device("cpu"))
    blocks = [m for m in decayed.modules() if hasattr(m, "equiv_prior_var")]
    assert blocks and float(decayed.prior_penalty().detach()) > 0
    for b in blocks:
        assert (b.equiv_prior_var is None) == (model == "mlp") and (b.basic_prior_var is None) == (model == "conv")
    assert exp.identity(cfg) == exp.identity({**cfg, "baseline_decay": False})
    assert exp.identity(cfg) != exp.identity({**cfg, "baseline_decay": True})


def test_random_held_out_rows(tmp_path):
    """val_rows: random holds out a seeded choice of the training rows (the same for every job of a seed,
    another for another seed); the test rows stay the last 20% either way."""
    exp = get("uci")
    base = {"model": "mlp", "ch": 8, "num_layers": 2, "epochs": 2, "checkpoint_every": 0, "eval_every": 1,
            "val_fraction": 0.15}
    last = exp.run(exp.validate(base), PrintLogger(tmp_path / "a", every=10**9))
    rand = exp.run(exp.validate({**base, "val_rows": "random"}), PrintLogger(tmp_path / "b", every=10**9))
    again = exp.run(exp.validate({**base, "val_rows": "random"}), PrintLogger(tmp_path / "c", every=10**9))
    other = exp.run(exp.validate({**base, "val_rows": "random", "seed": 1}), PrintLogger(tmp_path / "d", every=10**9))
    assert (rand["n_train"], rand["n_val"], rand["n_test"]) == (last["n_train"], last["n_val"], last["n_test"])
    assert rand["val_rmse"] != last["val_rmse"] and rand["val_rmse"] == again["val_rmse"]
    assert other["val_rmse"] != rand["val_rmse"]
    assert exp.identity(exp.validate(base)) == exp.identity(exp.validate({**base, "val_rows": "last"}))
