"""The MuJoCo SAC tables and figures (RPP paper Table 4, Figures 5 and 6), from the results database.

Reads every job of the ``mujoco_sac`` experiment in the given grids and writes:
  rl_table4.md            the configuration each (env, model) actually ran with (tau, betas, priors, ...)
  rl_final_returns.md/csv final and best evaluation return, mean ± std over seeds, with seeds and steps
  rl_figure6.png/.pdf     per env: best evaluation return so far vs env steps, mean ± std over seeds,
                          MLP vs RPP policy vs RPP policy + critic (the paper's Figure 6)
  rl_figure5.png/.pdf     per env: evaluation return vs env steps, MLP vs RPP policy (Figure 5)
  rl_compute.md           per env and model: the CPU, env steps/s while learning, training hours per run
                          and per 1M steps (to size a grid)
  rl_equivariance.md      per env and model: that error at each evaluation, the actor's final free share
  rl_equivariance.png/.pdf (where the runs logged it: those queued before it existed did not)
                          per env: the policy's mean-action equivariance error on the evaluation episodes'
                          states (rpp.rl.networks.policy_equivariance_error) vs env steps, every model
  rl_critic_equivariance.md, rl_critic_equivariance.png/.pdf
                          the same for the critics' Q invariance error at the policy's actions
                          (rpp.rl.networks.critic_invariance_error), where the runs logged it
  rl_free_fraction.png/.pdf
                          per env: the free path's share of the RPP networks' weight norm vs env steps
                          (how far actor and critic drift from equivariance), mean ± std over seeds

Examples:
  python -m analysis.rl --out figures/rl
  python -m analysis.rl --db sqlite:///paper.db --grid mujoco_sac_cpu --out figures/rl
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from jobs import results
from jobs.cli import run
from rpp.experiments.mujoco_sac import EQUIVARIANT_CRITIC_MODELS, FREE_PATH_MODELS

from .figures import save_figure
from .frames import markdown, spread

MODELS = ["mlp", "rpp_policy", "rpp_policy_critic", "emlp_policy", "emlp_policy_critic"]
LABELS = {"mlp": "MLP", "rpp_policy": "RPP policy", "rpp_policy_critic": "RPP policy + critic",
          "emlp_policy": "EMLP policy", "emlp_policy_critic": "EMLP policy + critic"}
COLORS = {"mlp": "tab:gray", "rpp_policy": "tab:blue", "rpp_policy_critic": "tab:orange", "emlp_policy": "tab:green",
          "emlp_policy_critic": "gold"}
# runs with the original's optimiser or initialisation, a full-scale actor head or a free-path decay other
# than the paper's: (parameter, its default, tag, label); a tag or label with "{}" takes the run's value
# (formatted with :g). Such a run's model is e.g. "rpp_policy+dense" or "rpp_policy+basic_wd100", labelled
# "RPP policy (dense Adam)" or "RPP policy (free-path decay 100)", never pooled with the default
VARIANTS = [("equiv_adam", "coefficients", "dense", "dense Adam"), ("rpp_init", "ours", "orig_init", "original init"),
            ("small_init", True, "full_head", "full-scale head"),
            ("actor_basic_wd", 1e-6, "basic_wd{}", "free-path decay {}"),
            ("critic_basic_wd", 0.0, "critic_wd{}", "critic free-path decay {}")]
# the models that read each option (the others are never tagged with it)
READ_BY = {"equiv_adam": {*FREE_PATH_MODELS, "emlp_policy", "emlp_policy_critic"},
           "rpp_init": set(FREE_PATH_MODELS), "actor_basic_wd": set(FREE_PATH_MODELS),
           "critic_basic_wd": set(FREE_PATH_MODELS) & set(EQUIVARIANT_CRITIC_MODELS)}  # an RPP critic's free path
_VARIANT_COLORS = ["tab:purple", "tab:red", "tab:brown", "tab:pink", "tab:olive", "tab:cyan"]


def label(model: str) -> str:
    """The display name of a model key: ``rpp_policy+dense+orig_init`` -> ``RPP policy (dense Adam, original init)``."""
    base, *tags = model.split("+")
    return LABELS.get(base, base) + (f" ({', '.join(_variant_text(t) for t in tags)})" if tags else "")


def _variant_text(tag: str) -> str:
    for _, _, pattern, text in VARIANTS:
        if "{}" not in pattern:
            if tag == pattern:
                return text
            continue
        pre, post = pattern.split("{}")
        if tag.startswith(pre) and tag.endswith(post) and len(tag) > len(pre) + len(post):
            return text.format(tag[len(pre):len(tag) - len(post)])
    return tag


def color(model: str, models: list[str]) -> str:
    """The line colour of ``model``: the base models' own, then one per variant in ``models``' order."""
    if model in COLORS:
        return COLORS[model]
    variants = [m for m in models if m not in COLORS]
    return _VARIANT_COLORS[variants.index(model) % len(_VARIANT_COLORS)]


def model_order(models) -> list[str]:
    """``models`` sorted: the base models in :data:`MODELS` order, each followed by its variants."""
    def key(m):
        base, *tags = m.split("+")
        return (MODELS.index(base) if base in MODELS else len(MODELS), len(tags), m)
    return sorted(set(models), key=key)


def sac_jobs(db: str | None, grids: list[str] | None = None) -> pd.DataFrame:
    """The mujoco_sac jobs of ``grids`` (default: every grid that has some)."""
    jobs = results.jobs(db, grids)
    return label_inputs(jobs[jobs.experiment == "mujoco_sac"].reset_index(drop=True))


def label_inputs(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with its own ``env`` label for the jobs whose MLPs saw less than the original's did
    (``mlp_inputs: state`` on Humanoid) and for those with full bilinear layers (``bilinear_rank: 0``), and
    its own ``model`` key for runs with a :data:`VARIANTS` option, so that tables and figures never
    pool them with the others."""
    if df.empty or "env" not in df:
        return df
    from rpp.rl import symmetries

    def column(name, default):
        if name not in df:  # every job queued before the parameter existed
            return pd.Series(default, index=df.index, dtype=object)
        return df[name].astype(object).where(df[name].notna(), default)

    sizes = {e: s.obs_dim for e in symmetries.ENVS if (s := symmetries.get(e)).original_obs_dim != s.obs_dim}
    short = df.env.isin(list(sizes)) & (column("mlp_inputs", "state") != "original")
    full = column("bilinear_rank", 1) == 0
    tags = pd.Series("", index=df.index, dtype=object)
    if "model" in df:
        for name, default, tag, _ in VARIANTS:
            values = column(name, default)
            on = values != default
            if name in READ_BY:
                on &= df.model.isin(READ_BY[name])
            if "{}" in tag:
                tags[on] = tags[on] + "+" + values[on].map(lambda v, t=tag: t.format(f"{v:g}"))
            else:
                tags[on] = tags[on] + "+" + tag
    if not (short.any() or full.any() or (tags != "").any()):
        return df
    df = df.copy()
    if (tags != "").any():
        df["model"] = df.model.astype(object) + tags
    df.loc[short, "env"] = df.loc[short, "env"].map(lambda e: f"{e} (MLPs on the {sizes[e]}-entry state)")
    df.loc[full, "env"] = df.loc[full, "env"] + " (full bilinear layers)"
    return df


def table4(jobs: pd.DataFrame) -> pd.DataFrame:
    """env x model: the settings the jobs ran with (one row per distinct setting)."""
    rows = []
    for (env, model), d in jobs.groupby(["env", "model"], sort=False):
        c = d.iloc[0]
        betas = c.adam_betas if c.adam_betas != "auto" else ("(0.5, 0.999)" if model != "mlp" else "(0.9, 0.999)")
        base = model.split("+")[0]
        free = base == "mlp" or base in FREE_PATH_MODELS  # the EMLP networks have no free-path decay
        rows.append({"env": env, "model": label(model), "_key": model, "variant": c.variant, "tau": f"{c.tau:g}",
                     "lr": f"{c.lr:g}", "batch": int(c.batch_size), "Adam betas": betas,
                     "actor wd (equiv, basic)": f"{c.actor_equiv_wd:g}, " + (f"{c.actor_basic_wd:g}" if free else "-"),
                     "critic wd (equiv, basic)": f"{c.critic_equiv_wd:g}, " + (
                         f"{c.critic_basic_wd:g}" if free or base not in EQUIVARIANT_CRITIC_MODELS else "-"),
                     "steps": int(c.total_steps), "seeds": int(d.seed.nunique())})
    return _order(pd.DataFrame(rows))


def final_returns(jobs: pd.DataFrame) -> pd.DataFrame:
    """env x model over finished jobs: final and best eval return (mean ± std [min, max]), seeds, steps."""
    done = jobs[jobs.status == "done"]
    rows = []
    for (env, model), d in done.groupby(["env", "model"], sort=False):
        rows.append({"env": env, "model": label(model), "_key": model,
                     "final return": spread(d["summary.final_return"], 4),
                     "best return": spread(d["summary.best_return"], 4),
                     "seeds": int(d.seed.nunique()), "steps": int(d["summary.steps"].max())})
    return _order(pd.DataFrame(rows))


def compute_cost(jobs: pd.DataFrame, metrics: pd.DataFrame) -> pd.DataFrame:
    """env x model over finished jobs: the CPUs and threads they ran on, env steps/s while learning (each
    job's median logged rate after the random phase), training hours per run (evaluation excluded) and
    hours per 1M steps at that rate, each as mean ± std over the seeds. ``metrics``: their ``steps_per_s``."""
    done = jobs[jobs.status == "done"]
    m = metrics[(metrics.key == "steps_per_s") & metrics.job_id.isin(done.job_id)]
    start = done.set_index("job_id").start_steps
    m = m[m.step >= 2 * m.job_id.map(start)]  # rates of whole logging intervals with updates in every step
    rate = m.groupby("job_id").value.median()
    rows = []
    for (env, model), d in done.groupby(["env", "model"], sort=False):
        r = d.job_id.map(rate)
        prov = d.provenance.map(lambda p: p or {})
        cpus = sorted({f"{str(p.get('cpu', '?')).replace('(R)', '')}, {p.get('threads', '?')} "
                       f"thread{'s' if p.get('threads') != 1 else ''}" for p in prov})
        rows.append({"env": env, "model": label(model), "_key": model, "CPU": " / ".join(cpus),
                     "env steps/s learning": spread(r, 3),
                     "training h per run": spread(d["summary.train_wall_s"] / 3600, 2),
                     "steps per run": int(d["summary.steps"].max()),
                     "h per 1M steps": spread(1e6 / r / 3600, 2), "seeds": int(d.seed.nunique())})
    return _order(pd.DataFrame(rows))


EQUIV_KEYS = {"actor": "eval_equiv_err", "critic": "eval_critic_equiv_err"}  # per evaluation, by network


def equivariance_table(jobs: pd.DataFrame, metrics: pd.DataFrame, part: str = "actor") -> pd.DataFrame:
    """env x model over finished jobs that logged it: the policy's equivariance error (``eval_equiv_err``;
    ``part="critic"``: the critics' invariance error, ``eval_critic_equiv_err``), mean ± std over seeds at
    each evaluation, that network's final free-path share and the final return."""
    done = jobs[jobs.status == "done"]
    m = metrics[metrics.job_id.isin(done.job_id)]
    err = m[m.key == EQUIV_KEYS[part]]
    done = done[done.job_id.isin(err.job_id)]
    steps = sorted(err.step.unique())
    what = "equiv. error" if part == "actor" else "Q invariance error"
    rows = []
    for (env, model), d in done.groupby(["env", "model"], sort=False):
        e = err[err.job_id.isin(d.job_id)]
        row = {"env": env, "model": label(model), "_key": model}
        for st in steps:
            row[f"{what} at {(st + 1) / 1000:g}k steps"] = spread(e[e.step == st].value, 3)
        free = m[(m.key == f"{part}_free_fraction") & m.job_id.isin(d.job_id)]
        last = free[free.step == free.groupby("job_id").step.transform("max")].value
        row[f"{part} free share, last"] = spread(last, 3) if len(last) else "-"
        row["final return"] = spread(d["summary.final_return"], 4)
        row["seeds"] = int(d.seed.nunique())
        rows.append(row)
    return _order(pd.DataFrame(rows))


def _order(df: pd.DataFrame) -> pd.DataFrame:
    """Rows by env, then model (:func:`model_order`); drops the rows' ``_key`` (their model key)."""
    if df.empty:
        return df
    rank = {m: i for i, m in enumerate(model_order(df._key))}
    return df.assign(_rank=df._key.map(rank)).sort_values(["env", "_rank"]).drop(
        columns=["_key", "_rank"]).reset_index(drop=True)


def _over_seeds(m: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """``by`` -> mean, std and n of ``m.value`` (one row per seed and step)."""
    return m.groupby(by).value.agg(["mean", "std", "count"]).reset_index().rename(columns={"count": "n"})


def eval_curves(metrics: pd.DataFrame, running_max: bool, key: str = "eval_return") -> pd.DataFrame:
    """env, model, step (env steps) -> mean, std and n over seeds of the eval return (or its running max,
    or another per-evaluation ``key``)."""
    m = metrics[metrics.key == key].sort_values(["job_id", "step"]).copy()
    if m.empty:
        return pd.DataFrame(columns=["env", "model", "steps", "mean", "std", "n"])
    if running_max:
        m["value"] = m.groupby("job_id").value.cummax()
    m["steps"] = m.step + 1
    return _over_seeds(m, ["env", "model", "steps"])


FREE_KEYS = {"actor_free_fraction": ("actor", "-"), "critic_free_fraction": ("critic", "--")}


def free_fraction_curves(metrics: pd.DataFrame) -> pd.DataFrame:
    """env, model, part (actor | critic), steps -> mean, std and n over seeds of the free path's share
    ``|B| / (|A| + |B|)`` of the RPP networks' weights."""
    m = metrics[metrics.key.isin(list(FREE_KEYS))].copy()
    if m.empty:
        return pd.DataFrame(columns=["env", "model", "part", "steps", "mean", "std", "n"])
    m["part"] = m.key.map(lambda k: FREE_KEYS[k][0])
    m["steps"] = m.step + 1
    return _over_seeds(m, ["env", "model", "part", "steps"])


def _env_panels(envs: list[str]):
    """A figure with one panel per env, three to a row; the panels beyond ``envs`` hidden."""
    cols = min(3, max(1, len(envs)))
    rows = int(np.ceil(len(envs) / cols)) or 1
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.6 * rows), squeeze=False, constrained_layout=True)
    for ax in list(axes.flat)[len(envs):]:
        ax.set_visible(False)
    return fig, list(axes.flat)[:len(envs)]


def _band(ax, c: pd.DataFrame, color: str, alpha: float, text: str, *style, **kw) -> None:
    """``c``'s mean over seeds as a line, with a band of ± one std where there are several seeds."""
    ax.plot(c.steps, c["mean"], *style, color=color, label=text, **kw)
    if int(c.n.max()) > 1:
        ax.fill_between(c.steps, c["mean"] - c["std"].fillna(0), c["mean"] + c["std"].fillna(0),
                        color=color, alpha=alpha, lw=0)


def _label_panel(ax, env: str, ylabel: str) -> None:
    ax.set_title(env)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 3))
    ax.grid(alpha=0.3)


def plot_free_fraction(curves: pd.DataFrame):
    """One panel per env: each RPP model's actor (solid) and critic (dashed) free share, ± one std."""
    envs = sorted(curves.env.unique()) or ["(no RPP runs)"]
    fig, axes = _env_panels(envs)
    present = model_order(curves.model.unique())
    for ax, env in zip(axes, envs):
        for model in present:
            for part, style in FREE_KEYS.values():
                c = curves[(curves.env == env) & (curves.model == model) & (curves.part == part)]
                if c.empty:
                    continue
                n = int(c.n.max())
                _band(ax, c, color(model, present), 0.15, f"{label(model)}: {part} ({n} seed{'s' if n > 1 else ''})",
                      style)
        ax.set_ylim(0, 1)
        _label_panel(ax, env, "free path's share |B| / (|A| + |B|)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="x-small")
    fig.suptitle("SAC on MuJoCo: how far the RPP networks drift from equivariance")
    return fig


def plot_returns(curves: pd.DataFrame, models: list[str], title: str, ylabel: str):
    """One panel per env, one line per model with a band of ± one std over seeds (``models``: the base
    models drawn, each with its :data:`VARIANTS` runs)."""
    envs = sorted(curves.env.unique())
    fig, axes = _env_panels(envs)
    present = model_order(m for m in curves.model.unique() if m.split("+")[0] in models)
    for ax, env in zip(axes, envs):
        for model in present:
            c = curves[(curves.env == env) & (curves.model == model)]
            if c.empty:
                continue
            n = int(c.n.max())
            text = f"{label(model)} (mean ± std, {n} seeds)" if n > 1 else f"{label(model)} (1 seed)"
            _band(ax, c, color(model, present), 0.2, text, marker="o" if len(c) < 12 else None, ms=3)
        lo, hi = ax.get_ylim()  # returns from 0: a flat curve (Ant standing still) must not look like a gap
        ax.set_ylim(min(lo, 0.0), max(hi, 0.0))
        _label_panel(ax, env, ylabel)
        ax.legend(fontsize="x-small")
    fig.suptitle(title)
    return fig


def regenerate(out: Path, db: str | None = None, grids: list[str] | None = None) -> list[Path]:
    """Write the tables and figures into ``out``; returns the paths written."""
    jobs = sac_jobs(db, grids)
    if jobs.empty:
        raise SystemExit("analysis.rl: error: no mujoco_sac jobs in the database "
                         f"{'(grids ' + ', '.join(grids) + ')' if grids else ''}; run grids/smoke/mujoco_sac.yaml "
                         "or grids/paper/mujoco_sac_cpu.yaml first")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    done = jobs[jobs.status == "done"]
    for name, df in (("rl_table4", table4(done)), ("rl_final_returns", final_returns(jobs))):
        (out / f"{name}.md").write_text(markdown(df))
        written.append(out / f"{name}.md")
    (out / "rl_final_returns.csv").write_text(final_returns_numeric(jobs).to_csv(index=False))
    written.append(out / "rl_final_returns.csv")
    metrics = label_inputs(results.metrics(db, list(jobs.grid.unique()),
                                           keys=["eval_return", *EQUIV_KEYS.values(), "steps_per_s", *FREE_KEYS]))
    metrics = metrics[metrics.job_id.isin(done.job_id)]  # curves of finished runs only: no partial seeds
    (out / "rl_compute.md").write_text(markdown(compute_cost(done, metrics)))
    written.append(out / "rl_compute.md")
    for part, name in (("actor", "rl_equivariance"), ("critic", "rl_critic_equivariance")):
        equiv = equivariance_table(done, metrics, part)
        if not equiv.empty:
            (out / f"{name}.md").write_text(markdown(equiv))
            written.append(out / f"{name}.md")
    figures = {
        "rl_figure6": (eval_curves(metrics, True), MODELS, "SAC on MuJoCo: RPP policy and critic (Figure 6)",
                       "best average return so far"),
        "rl_figure5": (eval_curves(metrics, False), ["mlp", "rpp_policy"], "SAC on MuJoCo: MLP vs RPP (Figure 5)",
                       "average return (deterministic)"),
        "rl_equivariance": (eval_curves(metrics, False, "eval_equiv_err"), MODELS,
                            "SAC on MuJoCo: how equivariant the policies are, on the evaluation states",
                            "rel. equivariance error of the mean action"),
        "rl_critic_equivariance": (eval_curves(metrics, False, "eval_critic_equiv_err"), MODELS,
                                   "SAC: the critics' invariance", "rel. invariance error of Q"),
    }
    for name, (curves, models, title, ylabel) in figures.items():
        # runs queued before a metric existed have none of it
        if curves.empty and name in ("rl_equivariance", "rl_critic_equivariance"):
            continue
        written += save_figure(plot_returns(curves, models, title, ylabel), out / name)
    written += save_figure(plot_free_fraction(free_fraction_curves(metrics)), out / "rl_free_fraction")
    print(f"{len(jobs)} mujoco_sac jobs ({', '.join(sorted(jobs.grid.unique()))}); "
          f"wrote {len(written)} files to {out}/")
    return written


def final_returns_numeric(jobs: pd.DataFrame) -> pd.DataFrame:
    """The final-return table with numeric columns (for CSV)."""
    done = jobs[jobs.status == "done"]
    g = done.groupby(["env", "model"])
    out = g["summary.final_return"].agg(["mean", "std", "min", "max", "count"]).add_prefix("final_return_")
    best = g["summary.best_return"].agg(["mean", "std"]).add_prefix("best_return_")
    return out.join(best).reset_index().rename(columns={"final_return_count": "seeds"})


# README tables (analysis.report)
def readme_final_returns(frames: dict[str, pd.DataFrame]) -> pd.DataFrame:
    jobs = label_inputs(pd.concat(frames.values()))
    return final_returns(jobs[jobs.experiment == "mujoco_sac"])


def readme_table4(frames: dict[str, pd.DataFrame]) -> pd.DataFrame:
    jobs = label_inputs(pd.concat(frames.values()))
    return table4(jobs[(jobs.experiment == "mujoco_sac") & (jobs.status == "done")])


def readme_compute(frames: dict[str, pd.DataFrame]) -> pd.DataFrame:
    jobs = label_inputs(pd.concat(v for k, v in frames.items() if not k.endswith(".metrics")))
    metrics = pd.concat(v for k, v in frames.items() if k.endswith(".metrics"))
    return compute_cost(jobs[jobs.experiment == "mujoco_sac"], metrics)


def readme_equivariance(frames: dict[str, pd.DataFrame], part: str = "actor") -> pd.DataFrame:
    jobs = label_inputs(pd.concat(v for k, v in frames.items() if not k.endswith(".metrics")))
    metrics = label_inputs(pd.concat(v for k, v in frames.items() if k.endswith(".metrics")))
    return equivariance_table(jobs[jobs.experiment == "mujoco_sac"], metrics, part)


def readme_critic_equivariance(frames: dict[str, pd.DataFrame]) -> pd.DataFrame:
    return readme_equivariance(frames, "critic")


def _register() -> None:
    from .report import register

    register("mujoco_sac_equivariance", ("mujoco_sac_equivariance",), readme_equivariance,
             "SAC: how equivariant the MLP and RPP policies become (eval_equiv_err)",
             metric_keys=("eval_equiv_err", "actor_free_fraction"))
    register("mujoco_sac_critic_equivariance", ("mujoco_sac_equivariance",), readme_critic_equivariance,
             "SAC: how invariant the MLP and RPP critics become (eval_critic_equiv_err)",
             metric_keys=("eval_critic_equiv_err", "critic_free_fraction"))

    register("mujoco_sac_cpu", ("mujoco_sac_cpu",), readme_final_returns,
             "SAC at CPU scale (Hopper-v5 first, then more envs): final and best evaluation return")
    register("mujoco_sac_cpu_table4", ("mujoco_sac_cpu",), readme_table4,
             "SAC at CPU scale: the settings the runs used (Table 4)")
    register("mujoco_sac_cpu_compute", ("mujoco_sac_cpu",), readme_compute,
             "SAC at CPU scale: what each run cost, and a 1M-step run at that rate", metric_keys=("steps_per_s",))


_register()


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.rl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", metavar="URL", help="database URL (default: $JOBS_DB, else sqlite:///results.db)")
    ap.add_argument("--grid", action="append", help="only these grids (repeatable; default: every mujoco_sac grid)")
    ap.add_argument("--out", default="figures/rl", help="output directory (default: figures/rl)")
    args = ap.parse_args()
    matplotlib.use("Agg")
    regenerate(Path(args.out), args.db, args.grid)
    return 0


if __name__ == "__main__":
    run("analysis.rl", main)
