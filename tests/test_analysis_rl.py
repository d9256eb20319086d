"""analysis.rl on a real database: the smoke SAC grid run by real workers, then the CLI, the README
tables' builders and the notebook."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from jobs import results
from jobs.db import engine
from jobs_fixtures import run_grids

pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sac_db(tmp_path_factory):
    """grids/smoke/mujoco_sac.yaml as it is (the CI smoke run), plus a second seed of the MLP."""
    tmp = tmp_path_factory.mktemp("rl")
    url = f"sqlite:///{tmp / 'results.db'}"
    run_grids(url, tmp / "runs", ROOT / "grids/smoke/mujoco_sac.yaml",
              (ROOT / "grids/smoke/mujoco_sac.yaml", ["seeds=[1]", "grid.model=[mlp]"]), timeout=900)
    return url, tmp


def test_smoke_grid_runs_every_model(sac_db):
    url, _ = sac_db
    jobs = results.jobs(url, "mujoco_sac_smoke")
    assert list(jobs.status) == ["done"] * 4, jobs.error.tolist()
    assert set(jobs.model) == {"mlp", "rpp_policy", "rpp_policy_critic"}
    m = results.metrics(url, "mujoco_sac_smoke")
    keys = set(m.key)
    assert {"eval_return", "eval_length", "episode_return", "critic_loss", "actor_loss", "alpha", "entropy",
            "steps_per_s", "actor_free_fraction", "critic_free_fraction"} <= keys
    free = m[(m.key == "actor_free_fraction")].value
    assert ((free > 0) & (free < 0.5)).all()  # the free path exists, and stays small early on
    err = m[m.key == "eval_equiv_err"]
    assert sorted(err.groupby("model").size().items()) == [("mlp", 4), ("rpp_policy", 2), ("rpp_policy_critic", 2)]
    assert ((err.value >= 0) & (err.value < 1)).all()  # rel_err is at most 1
    critic_err = m[m.key == "eval_critic_equiv_err"]
    assert sorted(critic_err.groupby("model").size().items()) == sorted(err.groupby("model").size().items())
    assert ((critic_err.value > 0) & (critic_err.value < 1)).all()  # neither the MLPs nor the RPP critics exact
    assert (jobs["summary.steps"] == 1500).all()


def test_rl_cli_writes_tables_and_figures(sac_db):
    url, tmp = sac_db
    out = subprocess.run([sys.executable, "-m", "analysis.rl", "--db", url, "--out", str(tmp / "figs")],
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr
    table = (tmp / "figs" / "rl_final_returns.md").read_text().splitlines()
    assert table[0].startswith("| env | model | final return | best return | seeds | steps |")
    rows = [r.split(" | ")[1] for r in table[2:]]
    assert rows == ["MLP", "RPP policy", "RPP policy + critic"]
    assert "±" in table[2] and table[2].endswith("| 2 | 1500 |")  # two MLP seeds: a spread
    t4 = (tmp / "figs" / "rl_table4.md").read_text()
    assert "(0.5, 0.999)" in t4 and "(0.9, 0.999)" in t4 and "0.005" in t4
    cost = (tmp / "figs" / "rl_compute.md").read_text().splitlines()
    assert cost[0] == ("| env | model | CPU | env steps/s learning | training h per run | steps per run | h per 1M steps "
                       "| seeds |")
    cells = [r.split(" | ") for r in cost[2:]]
    assert [c[1] for c in cells] == ["MLP", "RPP policy", "RPP policy + critic"]
    assert all("1 thread" in c[2] and c[5] == "1500" for c in cells)
    rates = [float(c[3].split()[0]) for c in cells]  # each job's rate while learning: measured, positive
    hours = [float(c[6].split()[0]) for c in cells]
    assert all(r > 0 for r in rates) and all(abs(h - 1e6 / r / 3600) / h < 0.05 for r, h in zip(rates[1:], hours[1:]))
    equiv = (tmp / "figs" / "rl_equivariance.md").read_text().splitlines()
    assert equiv[0].startswith("| env | model | equiv. error at 0.75k steps | equiv. error at 1.5k steps | "
                               "actor free share, last | final return | seeds |")
    rows = [r.split(" | ") for r in equiv[2:]]
    assert [r[1] for r in rows] == ["MLP", "RPP policy", "RPP policy + critic"]
    assert rows[0][4] == "-" and all(0 < float(r[4].split()[0]) < 0.5 for r in rows[1:])  # MLPs have no free path
    for name in ("rl_figure6.png", "rl_figure5.png", "rl_free_fraction.png", "rl_equivariance.png"):
        assert (tmp / "figs" / name).read_bytes()[:4] == b"\x89PNG"
    assert (tmp / "figs" / "rl_figure6.pdf").read_bytes()[:4] == b"%PDF"


def test_rl_cli_without_sac_jobs_is_one_line(tmp_path):
    url = f"sqlite:///{tmp_path / 'empty.db'}"
    engine(url)
    out = subprocess.run([sys.executable, "-m", "analysis.rl", "--db", url, "--out", str(tmp_path)],
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=60)
    assert out.returncode != 0 and "no mujoco_sac jobs" in out.stderr and "Traceback" not in out.stderr


def test_rl_notebook_executes(sac_db, monkeypatch):
    from test_analysis import NOTEBOOKS, _execute

    url, _ = sac_db
    outputs = _execute(NOTEBOOKS / "rl.ipynb", monkeypatch, JOBS_DB=url, RPP_RL_GRID="mujoco_sac_smoke")
    tables = [o.get("data", {}).get("text/markdown", "") for o in outputs]
    assert any("RPP policy + critic" in t for t in tables)
    assert any("| h per 1M steps |" in t and "RPP policy + critic" in t for t in tables)  # the cost table


@pytest.fixture(scope="module")
def transition_db(sac_db):
    """grids/smoke/mujoco_transition.yaml on top of the smoke SAC grid: its jobs wait for the mlp SAC job
    and train on the replay buffer it published (the needs: path, end to end, with real workers)."""
    url, tmp = sac_db
    run_grids(url, tmp / "runs", ROOT / "grids/smoke/mujoco_transition.yaml", timeout=600)
    return url, tmp


def test_transition_smoke_grid_reads_the_sac_buffer(transition_db):
    url, _ = transition_db
    jobs = results.jobs(url, "mujoco_transition_smoke")
    assert list(jobs.status) == ["done", "done"], jobs.error.tolist()
    assert jobs.replay_buffer.str.endswith("replay_buffer.npz").all()
    assert (jobs["summary.transitions"] == 1500).all() and jobs["summary.rollout_err_h10"].gt(0).all()


def test_transition_cli_and_notebook(transition_db, monkeypatch):
    from test_analysis import NOTEBOOKS, _execute

    url, tmp = transition_db
    out = subprocess.run([sys.executable, "-m", "analysis.transition", "--db", url, "--out", str(tmp / "tr")],
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr
    table = (tmp / "tr" / "transition_table.md").read_text().splitlines()
    assert table[0] == "| env | model | error at 10 steps | median at 10 steps | diverged by 10 steps | s / epoch | seeds |"
    assert [r.split(" | ")[1] for r in table[2:]] == ["MLP", "RPP (verified reps)"]
    for suffix in ("png", "pdf"):
        assert (tmp / "tr" / f"transition_rollout.{suffix}").stat().st_size > 5000
    outputs = _execute(NOTEBOOKS / "transition.ipynb", monkeypatch, JOBS_DB=url)
    assert any("RPP (verified reps)" in o.get("data", {}).get("text/markdown", "") for o in outputs)


def test_runs_with_other_inputs_or_layers_are_never_pooled():
    """Humanoid runs whose MLPs saw the 45-entry state (mlp_inputs state, or no key: queued before it
    existed) and runs with full bilinear layers get their own env rows; the others keep the env's name."""
    import numpy as np
    import pandas as pd

    from analysis.rl import final_returns, label_inputs

    jobs = pd.DataFrame({
        "env": ["Humanoid-v5", "Humanoid-v5", "Humanoid-v5", "Hopper-v5", "Hopper-v5", "Hopper-v5"],
        "model": ["mlp"] * 6, "seed": [0, 1, 0, 0, 1, 0], "status": ["done"] * 6,
        "mlp_inputs": [np.nan, "state", "original", np.nan, "original", np.nan],
        "bilinear_rank": [np.nan, 1, 1, np.nan, 1, 0],
        "summary.final_return": [1.0, 3.0, 10.0, 100.0, 200.0, 5.0], "summary.best_return": [1.0] * 6,
        "summary.steps": [100] * 6})
    labelled = label_inputs(jobs)
    assert labelled.env.tolist() == ["Humanoid-v5 (MLPs on the 45-entry state)"] * 2 + [
        "Humanoid-v5", "Hopper-v5", "Hopper-v5", "Hopper-v5 (full bilinear layers)"]
    assert jobs.env.iloc[0] == "Humanoid-v5"  # the input frame is left alone
    table = final_returns(labelled).set_index("env")
    assert table.loc["Humanoid-v5", "final return"] == "10" and table.loc["Hopper-v5", "seeds"] == 2
    assert table.loc["Humanoid-v5 (MLPs on the 45-entry state)", "seeds"] == 2
    assert label_inputs(jobs.drop(columns=["mlp_inputs", "bilinear_rank"])).env.iloc[0].endswith("45-entry state)")


def test_rpp_runs_with_the_original_s_adam_or_init_are_their_own_models():
    """equiv_adam: dense, rpp_init: original and a free-path decay other than 1e-6 give RPP runs their own
    model key and label (ordered after the model they vary, the MLP never tagged for options it does not
    read; the decay's value in the key), so they are never pooled with the default runs; jobs queued before
    the options existed (no key) are the defaults."""
    import numpy as np
    import pandas as pd

    from analysis.rl import color, final_returns, label, label_inputs, model_order

    jobs = pd.DataFrame({
        "env": ["Hopper-v5"] * 6, "seed": [0, 0, 1, 0, 0, 0], "status": ["done"] * 6,
        "model": ["rpp_policy_critic", "rpp_policy", "rpp_policy", "rpp_policy", "mlp", "rpp_policy"],
        "equiv_adam": ["dense", "coefficients", "dense", "dense", "dense", np.nan],
        "rpp_init": ["ours", np.nan, np.nan, "original", "original", "ours"],
        "summary.final_return": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], "summary.best_return": [1.0] * 6,
        "summary.steps": [100] * 6})
    labelled = label_inputs(jobs)
    assert labelled.model.tolist() == ["rpp_policy_critic+dense", "rpp_policy", "rpp_policy+dense",
                                       "rpp_policy+dense+orig_init", "mlp", "rpp_policy"]
    table = final_returns(labelled)
    assert table.model.tolist() == ["MLP", "RPP policy", "RPP policy (dense Adam)",
                                    "RPP policy (dense Adam, original init)", "RPP policy + critic (dense Adam)"]
    assert table.set_index("model").loc["RPP policy", "seeds"] == 1  # seed 0 twice: 2 and 6 pooled
    assert table.set_index("model").loc["RPP policy", "final return"].startswith("4 ±")
    models = model_order(labelled.model)
    assert len({color(m, models) for m in models}) == len(models)
    assert label_inputs(jobs.drop(columns=["equiv_adam", "rpp_init"])).model.tolist() == jobs.model.tolist()
    jobs["small_init"] = [True, True, False, True, False, np.nan]
    assert label_inputs(jobs).model.tolist()[2] == "rpp_policy+dense+full_head"
    assert label_inputs(jobs).model.tolist()[4] == "mlp+full_head"  # the MLP's head is started smaller too
    assert final_returns(label_inputs(jobs)).model.tolist()[2] == "RPP policy (dense Adam, full-scale head)"
    jobs["actor_basic_wd"] = [1e-6, 100.0, 1e-6, np.nan, 100.0, 0.5]
    tagged = label_inputs(jobs).model.tolist()
    assert tagged[1] == "rpp_policy+basic_wd100" and tagged[5] == "rpp_policy+basic_wd0.5"
    assert tagged[4] == "mlp+full_head"  # an MLP actor has no free path: its decay is not read
    assert tagged[3] == "rpp_policy+dense+orig_init"  # not recorded: the default
    assert label("rpp_policy+basic_wd100") == "RPP policy (free-path decay 100)"
    assert label("rpp_policy+dense+basic_wd0.5") == "RPP policy (dense Adam, free-path decay 0.5)"
    emlp = pd.DataFrame({"env": ["Walker2d-v5"] * 2, "model": ["emlp_policy"] * 2, "actor_basic_wd": [100.0, 1e-6],
                         "equiv_adam": ["dense", "coefficients"]})
    assert label_inputs(emlp).model.tolist() == ["emlp_policy+dense", "emlp_policy"]  # it has no free path
    critics = pd.DataFrame({"env": ["Walker2d-v5"] * 5, "critic_basic_wd": [100.0, 0.0, 100.0, 100.0, np.nan],
                            "model": ["rpp_policy_critic", "rpp_policy_critic", "rpp_policy", "emlp_policy_critic",
                                      "rpp_policy_critic"]})
    # only an RPP critic has a free path to decay (MLP critics', if set, are not a variant of the RPP model)
    assert label_inputs(critics).model.tolist() == ["rpp_policy_critic+critic_wd100", "rpp_policy_critic",
                                                    "rpp_policy", "emlp_policy_critic", "rpp_policy_critic"]
    assert label("rpp_policy_critic+critic_wd100") == "RPP policy + critic (critic free-path decay 100)"
    assert label("emlp_policy") == "EMLP policy"


def test_free_fraction_curves_average_each_part_over_seeds():
    """rl_free_fraction's curves: per env, model and part (actor, critic), the mean, std and count of the
    logged free share over seeds at each step (steps counted from 1); other keys are ignored."""
    import pandas as pd

    from analysis.rl import free_fraction_curves

    m = pd.DataFrame({
        "env": ["Hopper-v5"] * 6, "model": ["rpp_policy_critic"] * 4 + ["rpp_policy"] * 2,
        "job_id": [1, 2, 1, 2, 3, 3], "step": [999] * 6,
        "key": ["actor_free_fraction"] * 2 + ["critic_free_fraction"] * 2 + ["actor_free_fraction", "eval_return"],
        "value": [0.2, 0.4, 0.1, 0.1, 0.5, 900.0]})
    c = free_fraction_curves(m).set_index(["model", "part"])
    assert len(c) == 3 and set(c.steps) == {1000}
    assert abs(c.loc[("rpp_policy_critic", "actor"), "mean"] - 0.3) < 1e-12
    assert c.loc[("rpp_policy_critic", "actor"), "n"] == 2 and c.loc[("rpp_policy_critic", "critic"), "std"] == 0
    assert c.loc[("rpp_policy", "actor"), "mean"] == 0.5 and c.loc[("rpp_policy", "actor"), "n"] == 1


def test_table4_shows_no_free_path_decay_for_the_emlp_networks():
    """Table 4's decay columns: '-' for the free path an EMLP actor (emlp_policy, emlp_policy_critic) or
    EMLP critics (emlp_policy_critic) do not have; the MLP, RPP and MLP critics show the configured values."""
    import pandas as pd

    from analysis.rl import label, model_order, table4

    models = ["mlp", "rpp_policy", "rpp_policy_critic", "emlp_policy", "emlp_policy_critic"]
    jobs = pd.DataFrame({"env": ["Walker2d-v5"] * 5, "model": models, "seed": 0, "variant": "verified", "tau": 0.005,
                         "lr": 3e-4, "batch_size": 256, "adam_betas": "auto", "actor_equiv_wd": 1e-6,
                         "actor_basic_wd": 1e-6, "critic_equiv_wd": 0.0, "critic_basic_wd": 0.5,
                         "total_steps": 100})
    t = table4(jobs).set_index("model")
    assert t["actor wd (equiv, basic)"].to_dict() == {
        "MLP": "1e-06, 1e-06", "RPP policy": "1e-06, 1e-06", "RPP policy + critic": "1e-06, 1e-06",
        "EMLP policy": "1e-06, -", "EMLP policy + critic": "1e-06, -"}
    assert t["critic wd (equiv, basic)"].to_dict() == {
        "MLP": "0, 0.5", "RPP policy": "0, 0.5", "RPP policy + critic": "0, 0.5", "EMLP policy": "0, 0.5",
        "EMLP policy + critic": "0, -"}
    assert t.loc["EMLP policy + critic", "Adam betas"] == "(0.5, 0.999)"
    assert label("emlp_policy_critic+dense") == "EMLP policy + critic (dense Adam)"
    assert model_order(reversed(models)) == models


def test_equivariance_table_reads_the_actor_or_the_critic_error():
    """equivariance_table: per env and model, the policy's (eval_equiv_err) or the critics' error
    (eval_critic_equiv_err) at each evaluation over seeds, with that network's last free share; jobs that
    did not log the part's metric are left out."""
    import pandas as pd

    from analysis.rl import equivariance_table

    jobs = pd.DataFrame({"env": ["Walker2d-v5"] * 3, "model": ["rpp_policy_critic", "rpp_policy_critic", "mlp"],
                         "job_id": [1, 2, 3], "seed": [0, 1, 0], "status": ["done"] * 3,
                         "summary.final_return": [10.0, 20.0, 5.0]})
    rows = [(1, 9999, "eval_equiv_err", 0.5), (2, 9999, "eval_equiv_err", 0.7), (3, 9999, "eval_equiv_err", 0.9),
            (1, 9999, "eval_critic_equiv_err", 0.1), (2, 9999, "eval_critic_equiv_err", 0.3),
            (1, 9998, "critic_free_fraction", 0.4), (2, 9998, "critic_free_fraction", 0.6),
            (1, 9998, "actor_free_fraction", 0.2), (2, 9998, "actor_free_fraction", 0.2)]
    metrics = pd.DataFrame(rows, columns=["job_id", "step", "key", "value"])
    actor = equivariance_table(jobs, metrics).set_index("model")
    critic = equivariance_table(jobs, metrics, "critic").set_index("model")
    assert list(actor.index) == ["MLP", "RPP policy + critic"] and list(critic.index) == ["RPP policy + critic"]
    assert actor.loc["RPP policy + critic", "equiv. error at 10k steps"].startswith("0.6 ±")
    assert actor.loc["RPP policy + critic", "actor free share, last"].startswith("0.2 ± 0 ")
    assert critic.loc["RPP policy + critic", "Q invariance error at 10k steps"].startswith("0.2 ±")
    assert critic.loc["RPP policy + critic", "critic free share, last"].startswith("0.5 ±")
    assert critic.loc["RPP policy + critic", "seeds"] == 2
