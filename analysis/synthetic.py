"""The synthetic experiments' tables and figures (RPP paper section 5, Figure 2), from the results database.

The windy double spring pendulum under both protocols (``rpp.experiments.windy_pendulum``): ours
(grid ``windy_pendulum``: fresh exact data per seed, a test set) and the original code's (grid
``windy_pendulum_original``: its pooled data, its models, its *val* split; ``windy_pendulum_objax_adam``: that
and its optimiser, objax's Adam); the prior-variance sweeps
(grids ``prior_var_windy_pendulum``, its ``_objax_adam`` twin, ``prior_var_modified_inertia``) and RPP's equivariance over
training (grids ``equivariance_learned`` -- else ``inertia`` -- and ``windy_pendulum``), each where its grid
has finished jobs. Writes:

  windy_pendulum_table.md / .csv   rollout MSE per protocol x model (Markdown: mean ± std [min, max]
                                   and seeds; CSV: numeric mean, std, n), beside the original's numbers
  windy_pendulum.png / .pdf        every seed's MSE per model and protocol (log scale), the original's
                                   means as marks
  windy_pendulum_optimisers.md / .csv   each model's training MSE over epochs under torch's and objax's
                                   Adam (the original protocol), and where the first reaches the other's end
  prior_var_*.png / .pdf / .csv    heat map of the error over (equivariant x free) prior variance, and
                                   the error against the free path's prior with MLP / EMLP as lines
  equivariance_learned.png / .pdf  RPP's equivariance error and each layer's free fraction over epochs
  equivariance_learned.md / .csv   the error after 6, 16, 31 epochs per task, beside the original's
  symmetry.png / .pdf, symmetry_*.md / .csv   Figure 2a: each model's error with an exact and a misspecified
                                   group (grids ``symmetry_inertia``, ``symmetry_pendulum``), every seed;
                                   symmetry_objax_adam.png / .pdf: ``symmetry_pendulum_objax_adam`` (the
                                   original runners' protocol and optimiser, val split);
                                   ``symmetry_pendulum_decayed_baselines``: its MLP / EMLP with the
                                   original runners' decay on every parameter, beside its RPP

Examples:
  python -m analysis.synthetic --out figures/
  python -m analysis.synthetic --db sqlite:///paper.db --out figures/
"""
from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import pandas as pd

from jobs import results
from jobs.cli import run

from .figures import prior_sweep_figure, save_figure
from .frames import markdown, spread, sweep_grid

MODELS = ["mlp", "emlp", "rpp"]
LABELS = {"mlp": "MLP", "emlp": "EMLP", "rpp": "RPP-EMLP"}
# The original code's table (10 trials, val split; docs/original-code/synthetic.md, section 1)
PAPER = {"mlp": 9.36e-4, "emlp": 5.71e-4, "rpp": 3.61e-4}
# (grid, summary key, row label)
ROWS = [("windy_pendulum", "test_mse", "ours: exact data, test split"),
        ("windy_pendulum_original", "val_mse", "original protocol: val split (the paper's number)"),
        ("windy_pendulum_original", "test_mse", "original protocol: held-out test split"),
        ("windy_pendulum_objax_adam", "val_mse", "original protocol and optimiser (objax's Adam): val split"),
        ("windy_pendulum_objax_adam", "test_mse", "original protocol and optimiser (objax's Adam): held-out test split"),
        ("windy_pendulum_objax_adam_early_rpp", "val_mse",
         "original protocol and optimiser, RPP initialised as before 24f7264: val split"),
        ("windy_pendulum_objax_adam_dense", "val_mse",
         "original protocol and optimiser, Adam's moments on the dense weight entries as the original's: val split"),
        ("windy_pendulum_decayed_baselines", "val_mse",
         "original protocol, MLP and EMLP decayed as its runner did before 4018c0c: val split")]
WINDY_GRIDS = tuple(dict.fromkeys(g for g, _, _ in ROWS))


def _done(jobs: pd.DataFrame) -> pd.DataFrame:
    return jobs[jobs.status == "done"] if not jobs.empty else jobs


def windy_rows(jobs: dict[str, pd.DataFrame], rows=ROWS) -> list[dict]:
    """One record per (row of ``rows``, model): the seeds' values of the row's summary key."""
    out = []
    for grid, key, label in rows:
        done = _done(jobs.get(grid, pd.DataFrame()))
        if done.empty or f"summary.{key}" not in done:
            continue
        for model in MODELS:
            d = done[done.model == model]
            out.append({"protocol": label, "grid": grid, "model": model, "values": d[f"summary.{key}"].dropna(),
                        "epochs": sorted(d.epochs.unique().tolist()) if "epochs" in d else []})
    return out


def windy_table(jobs: dict[str, pd.DataFrame], rows=ROWS) -> pd.DataFrame:
    """protocol x model: rollout MSE 'mean ± std [min, max]' over seeds, the epochs, and the seeds of
    each model (MLP / EMLP / RPP); the last row is the original's published means."""
    recs = windy_rows(jobs, rows)
    table = []
    for label in dict.fromkeys(r["protocol"] for r in recs):
        mine = [r for r in recs if r["protocol"] == label]
        row = {"protocol": label}
        for r in mine:
            row[LABELS[r["model"]]] = spread(r["values"], 3)
        row["epochs"] = ", ".join(str(e) for e in sorted({e for r in mine for e in r["epochs"]}))
        counts = {r["model"]: len(r["values"]) for r in mine}
        row["seeds"] = " / ".join(str(counts.get(m, 0)) for m in MODELS)
        table.append(row)
    table.append({"protocol": "original code's table (10 trials, val split)",
                  **{LABELS[m]: f"{v:.3g}" for m, v in PAPER.items()}, "epochs": "1000", "seeds": "10 / 10 / 10"})
    return pd.DataFrame(table)


def windy_numbers(jobs: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """:func:`windy_table` as numbers (for CSV): protocol, model, mean, std, n."""
    recs = windy_rows(jobs)
    rows = [{"protocol": r["protocol"], "model": r["model"], "mean": r["values"].mean(),
             "std": r["values"].std(), "n": len(r["values"])} for r in recs]
    rows += [{"protocol": "original code's table", "model": m, "mean": v, "std": float("nan"), "n": 10}
             for m, v in PAPER.items()]
    return pd.DataFrame(rows)


def windy_figure(jobs: dict[str, pd.DataFrame], path: Path) -> list[Path]:
    """Every seed's MSE, one column group per model, one colour per protocol row; log y."""
    recs = windy_rows(jobs)
    labels = list(dict.fromkeys(r["protocol"] for r in recs))
    fig, ax = plt.subplots(figsize=(7.5, 4.8), constrained_layout=True)
    width = 0.8 / max(1, len(labels) + 1)
    labelled = set()  # each protocol named once, at its first box (a row may lack the MLP)
    for i, model in enumerate(MODELS):
        for k, label in enumerate(labels):
            (r,) = [r for r in recs if r["model"] == model and r["protocol"] == label] or [None]
            if r is None or r["values"].empty:
                continue
            x = i + (k - len(labels) / 2) * width
            ax.boxplot([r["values"]], positions=[x], widths=width * 0.8, showfliers=False,
                       medianprops={"color": f"C{k}"}, boxprops={"color": f"C{k}"})
            ax.scatter([x] * len(r["values"]), r["values"], s=12, color=f"C{k}", zorder=3,  # two legend columns fit
                       label=textwrap.fill(label, 46) if label not in labelled else None)
            labelled.add(label)
        ax.scatter([i + (len(labels) / 2) * width], [PAPER[model]], marker="*", s=90, color="k", zorder=3,
                   label="original code's table (mean of 10)" if i == 0 else None)
    ax.set(xticks=range(len(MODELS)), xticklabels=[LABELS[m] for m in MODELS], yscale="log",
           ylabel="rollout MSE (5 states, dt 0.2)", title="Windy double spring pendulum")
    ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=2)  # below: clear of the boxes
    return save_figure(fig, path)


# prior-variance sweeps (Figure 2b): grid, the summary key reported, and the grid with MLP / EMLP references
ABLATIONS = [("prior_var_windy_pendulum", "val_mse", "windy_pendulum_original", {}),
             ("prior_var_windy_pendulum_objax_adam", "val_mse", "windy_pendulum_objax_adam", {}),
             ("prior_var_modified_inertia", "test_mse", "inertia", {"dataset": "modified_inertia"})]


# the same protocol under the two optimisers: (grid, optimiser's label); the first is the reference
OPTIMISER_GRIDS = (("windy_pendulum_original", "torch's Adam"), ("windy_pendulum_objax_adam", "objax's Adam"))
CURVE_EPOCHS = (250, 500, 1000)


def optimiser_curves_table(frames: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """model x optimiser under the original protocol: the training MSE over seeds (geometric mean, at the
    last logged step of epochs 250, 500, 1000), how much it fell over the second half, and the epoch at
    which the first optimiser's curve reaches the other's final value (is a model's error set by a
    descent the slower optimiser has not finished, or by a plateau both reach?). ``frames``: each grid's
    jobs and its ``GRID.metrics`` (``train_mse``)."""
    import numpy as np

    curves, seeds = {}, {}
    for grid, label in OPTIMISER_GRIDS:
        done = _done(frames[grid])
        m = frames[f"{grid}.metrics"]
        m = m[(m.key == "train_mse") & m.job_id.isin(done.job_id)]
        model = m.job_id.map(dict(zip(done.job_id, done.model)))
        for name, d in m.groupby(model):
            spe = _steps_per_epoch(done[done.model == name].iloc[0])
            # thinned series keep the same steps in every job, so each step's mean is over all seeds
            c = d.groupby("step").value.agg(geo_mean=lambda v: float(np.exp(np.log(v).mean())), n="count")
            c = c[c.n == c.n.max()]
            curves[(label, name)] = pd.Series(c.geo_mean.values, index=(c.index + 1) / spe)  # epochs done
            seeds[(label, name)] = done.loc[done.model == name, "seed"].nunique()
    ref = OPTIMISER_GRIDS[0][1]
    rows = []
    for model in MODELS:
        for _, label in OPTIMISER_GRIDS:
            c = curves.get((label, model))
            if c is None:
                continue
            row = {"model": LABELS[model], "optimiser": label}
            for e in CURVE_EPOCHS:
                upto = c[c.index <= e]
                row[f"train MSE, epoch {e}"] = f"{upto.iloc[-1]:.3g}" if not upto.empty else "-"
            half = c[c.index <= CURVE_EPOCHS[-1] / 2]
            row["fall, epochs 500-1000"] = f"{half.iloc[-1] / c.iloc[-1]:.2g}x" if not half.empty else "-"
            r = curves.get((ref, model))
            reach = ""
            if label != ref and r is not None:
                hit = r[r <= c.iloc[-1]]
                reach = f"{hit.index[0]:.0f}" if not hit.empty else f"never (ends at {r.iloc[-1]:.3g})"
            row[f"{ref} reaches this final at epoch"] = reach
            row["seeds"] = str(seeds[(label, model)])
            rows.append(row)
    return pd.DataFrame(rows)


def ablation_frame(jobs: pd.DataFrame, key: str) -> pd.DataFrame:
    """equiv_prior_var x basic_prior_var -> mean, std, n of summary ``key`` over seeds."""
    done = _done(jobs)
    g = done.groupby(["equiv_prior_var", "basic_prior_var"])[f"summary.{key}"]
    return pd.DataFrame({"mean": g.mean(), "std": g.std(), "n": g.count()}).reset_index()


def ablation_figure(frame: pd.DataFrame, refs: dict[str, float], title: str, ylabel: str, path: Path) -> list[Path]:
    """The heat map of the mean error over the two prior variances and the error against the free path's
    prior variance, MLP / EMLP dashed (:func:`analysis.figures.prior_sweep_figure`)."""
    return prior_sweep_figure(frame, refs, title, ylabel, path, rows=("equiv_prior_var", "equivariant prior variance"),
                              cols=("basic_prior_var", "free-path prior variance (basic_prior_var)"),
                              line_label="RPP, equivariant var")


def ablation_table(jobs: pd.DataFrame, key: str = "test_mse") -> pd.DataFrame:
    """A prior-variance sweep as a grid: equivariant (rows) x free (columns) prior variance, RPP's mean ±
    std of summary ``key`` over seeds (the lowest in bold)."""
    return sweep_grid(ablation_frame(jobs, key), "equiv_prior_var", "basic_prior_var", "equiv / basic prior var")


# exact and misspecified symmetry (Figure 2a): grid, the task, the summary key, and each group's role
SYMMETRY = {"symmetry_inertia": ("inertia", "test_mse", {"O3": "exact: O(3)", "SL3": "misspecified: SL(3)"}),
            "symmetry_pendulum": ("double spring pendulum", "test_mse",
                                  {"O2eR3": "exact: O(2) about z", "SO3": "misspecified: SO(3)"}),
            # the original runners' protocol (pooled data, val split, every model decayed) and optimiser
            "symmetry_pendulum_objax_adam": ("double spring pendulum, original protocol and objax's Adam", "val_mse",
                                             {"O2eR3": "exact: O(2) about z", "SO3": "misspecified: SO(3)"})}
# the figures of Figure 2a: file name -> the grids whose panels it draws
SYMMETRY_FIGURES = {"symmetry": ("symmetry_inertia", "symmetry_pendulum"),
                    "symmetry_objax_adam": ("symmetry_pendulum_objax_adam",)}


def _final_equivariance_error(done: pd.DataFrame, metrics: pd.DataFrame | None) -> pd.Series:
    """Each job's equivariance error at the end: its summary's, else the last logged one (the windy
    pendulum experiment logs it during training only)."""
    col = done["summary.equivariance_error"] if "summary.equivariance_error" in done else pd.Series(
        float("nan"), index=done.index)
    if metrics is not None and not metrics.empty and col.isna().any():
        m = metrics[metrics.key == "equivariance_error"].sort_values("step")
        last = m.groupby("job_id").value.last()
        col = col.fillna(done.job_id.map(last))
    return col


def symmetry_table(jobs: pd.DataFrame, metrics: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per model group (exact, misspecified): each model's error 'mean ± std [min, max]' over seeds
    (the lowest mean in bold), RPP's equivariance error under the data's symmetry at the end of training
    (``metrics``: the logged series, for jobs whose summary lacks it), the seeds."""
    done = _done(jobs)
    done = done.assign(**{"summary.equivariance_error": _final_equivariance_error(done, metrics)})
    task, key, roles = SYMMETRY[done.grid.iloc[0]]
    rows = []
    for group, role in roles.items():
        d = done[done.group == group]
        if d.empty:
            continue
        means = {m: d.loc[d.model == m, f"summary.{key}"].mean() for m in MODELS}
        best = min((m for m in MODELS if pd.notna(means[m])), key=means.get)
        row = {"task": task, "model group": role}
        for m in MODELS:
            v = spread(d.loc[d.model == m, f"summary.{key}"], 3)
            row[LABELS[m]] = f"**{v}**" if m == best else v
        row["RPP equivariance error"] = spread(d.loc[d.model == "rpp", "summary.equivariance_error"], 2, bounds=False)
        row["seeds"] = " / ".join(str(d.loc[d.model == m, "seed"].nunique()) for m in MODELS)
        rows.append(row)
    return pd.DataFrame(rows)


# the original runners' comparison: MLP and EMLP with its decay on every parameter (grid of their own),
# RPP as in the plain grid: (the decayed grid, the plain grid, the baselines' prior variance)
DECAYED_SYMMETRY = {"symmetry_pendulum_decayed_baselines": ("symmetry_pendulum", 10.0)}


def decayed_symmetry_table(decayed: pd.DataFrame, plain: pd.DataFrame, metrics: pd.DataFrame | None = None) -> pd.DataFrame:
    """:func:`symmetry_table` with the MLP and EMLP jobs of ``decayed`` (a prior on every parameter, as the
    original runners' decay) beside the RPP jobs of ``plain``; the baselines' columns say their prior."""
    grid = decayed.grid.iloc[0]
    plain_grid, var = DECAYED_SYMMETRY[grid]
    base = _done(decayed)
    base = base[base.model.isin(["mlp", "emlp"]) & (base["baseline_prior_var"] == var)]
    rpp = _done(plain)
    both = pd.concat([base, rpp[rpp.model == "rpp"]], ignore_index=True).assign(grid=plain_grid)
    t = symmetry_table(both, metrics)
    return t.rename(columns={LABELS[m]: f"{LABELS[m]}, prior var {var:g}" for m in ("mlp", "emlp")})


def symmetry_figure(grids: dict[str, pd.DataFrame], path: Path) -> list[Path]:
    """Figure 2a: one panel per (task, model group), every seed's error per model over a box; log y."""
    panels = [(g, group, role) for g, j in grids.items() for group, role in SYMMETRY[g][2].items()
              if not _done(j).empty and (_done(j).group == group).any()]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.8), squeeze=False,
                             constrained_layout=True)
    for ax, (g, group, role) in zip(axes[0], panels):
        task, key, _ = SYMMETRY[g]
        d = _done(grids[g])
        d = d[d.group == group]
        for i, m in enumerate(MODELS):
            v = d.loc[d.model == m, f"summary.{key}"].dropna()
            if v.empty:
                continue
            ax.boxplot([v], positions=[i], widths=0.6, showfliers=False)
            ax.scatter([i] * len(v), v, s=12, color=f"C{i}", zorder=3)
        ax.set(xticks=range(len(MODELS)), xticklabels=[LABELS[m] for m in MODELS], yscale="log",
               ylabel=key.replace("_mse", " MSE"), title=f"{textwrap.fill(task, 40)}\n{role}")
        ax.grid(alpha=0.3, axis="y")
    return save_figure(fig, path)


# equivariance learned (section 5.3): RPP's equivariance error over training, per task; the inertia
# tasks from grid equivariance_learned (the original's protocol), else from grid inertia
EQUIV_TASKS = [("equivariance_learned", {"dataset": "inertia"}, "inertia (exact O(3))"),
               ("equivariance_learned", {"dataset": "modified_inertia"}, "modified inertia (O(2) left)"),
               ("inertia", {"dataset": "inertia"}, "inertia (exact O(3)), grid inertia"),
               ("inertia", {"dataset": "modified_inertia"}, "modified inertia (O(2) left), grid inertia"),
               ("windy_pendulum", {}, "windy pendulum (O(2) about z broken)")]
EQUIV_KEYS = ["equivariance_error_scaled", "equivariance_error"]
# The original's numbers (Ensembles/plotter.ipynb: the scale-adjusted error at its epoch index 30, i.e.
# after 31 epochs, mean of 10 trials; ../shared/notes/anchors.md)
EQUIV_PAPER = {"inertia": 0.073, "modified_inertia": 0.121}
EQUIV_EPOCHS = (5, 15, 30)  # the original's epoch indices (its log after epoch e's training: e + 1 epochs)


def _steps_per_epoch(job) -> int:
    """Optimiser steps per epoch of a job (a row with ``n_train`` and ``batch_size``): metrics are logged
    at an epoch's last step."""
    n = int(job.n_train)
    return -(-n // min(int(job.batch_size), n))


def equivariance_table(frames: dict[str, pd.DataFrame], grid: str = "equivariance_learned") -> pd.DataFrame:
    """Per task: RPP's scale-adjusted equivariance error (the original's measure) after 6, 16, 31 epochs
    (its epoch indices 5, 15, 30), mean ± std over seeds, beside the original's value, and
    ``rpp.nn.equivariance_error`` after 31 epochs."""
    jobs, m = frames[grid], frames[f"{grid}.metrics"]
    done = jobs[(jobs.status == "done") & (jobs.model == "rpp")]
    m = m[m.job_id.isin(done.job_id)]
    rows = []
    for dataset, label in ((match["dataset"], label) for g, match, label in EQUIV_TASKS if g == grid):
        d = done[done.dataset == dataset]
        if d.empty:
            continue
        spe = _steps_per_epoch(d.iloc[0])
        md = m[m.job_id.isin(d.job_id)]
        at = lambda key, e: md[(md.key == key) & (md.step == (e + 1) * spe - 1)].value  # noqa: E731
        row = {"task": label}
        for e in EQUIV_EPOCHS:
            row[f"after {e + 1} epochs"] = spread(at("equivariance_error_scaled", e), 3, bounds=False)
        row["original (after 31)"] = f"{EQUIV_PAPER[dataset]:.3g}"
        row["rpp.nn measure (after 31)"] = spread(at("equivariance_error", EQUIV_EPOCHS[-1]), 3, bounds=False)
        row["test MSE (end)"] = spread(d["summary.test_mse"], 3, bounds=False)
        row["seeds"] = str(d.seed.nunique())
        rows.append(row)
    return pd.DataFrame(rows)


def equivariance_figure(metrics: dict[str, pd.DataFrame], path: Path) -> list[Path]:
    """RPP's equivariance error against epoch on each task (mean ± std over seeds), and the free path's
    weight-norm fraction per layer over training."""
    from .frames import curves

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    learned = metrics.get("equivariance_learned") is not None and not metrics["equivariance_learned"].empty
    for k, (grid, match, label) in enumerate(EQUIV_TASKS):
        m = metrics.get(grid)
        if m is None or m.empty or (grid == "inertia" and learned):  # the original's protocol is there: draw it
            continue
        m = m[(m.model == "rpp") & (m.status == "done")]
        for col, v in match.items():
            m = m[m[col] == v]
        if m.empty:
            continue
        spe = _steps_per_epoch(m.iloc[0])
        key = next((k2 for k2 in EQUIV_KEYS if (m.key == k2).any()), None)
        if key is None:  # runs from before the error was logged during training
            continue
        c = curves(m, key, [])
        label = f"{label}{' (scale-adjusted)' if key == 'equivariance_error_scaled' else ''}"
        n = int(c.n.max())
        epoch = (c.step + 1) / spe  # logged at an epoch's last step
        a.plot(epoch, c["mean"], color=f"C{k}", label=f"{label} ({n} seed{'s' if n > 1 else ''})")
        a.fill_between(epoch, c["mean"] - c["std"].fillna(0), c["mean"] + c["std"].fillna(0),
                       color=f"C{k}", alpha=0.2, lw=0)
        layers = sorted(k2 for k2 in m.key.unique() if k2.startswith("free_fraction_L"))
        for j, key in enumerate(layers):
            f = curves(m, key, [])
            b.plot((f.step + 1) / spe, f["mean"], color=f"C{k}", ls=["-", "--", ":", "-."][j % 4],
                   label=f"{label}, layer {key.removeprefix('free_fraction_L')}")
    # log epochs: the inertia protocols train for 50 epochs, the windy pendulum's for 2000
    a.set(xscale="log", yscale="log", xlabel="epoch", ylabel="relative equivariance error",
          title="RPP: equivariance learned")
    b.set(xscale="log", yscale="log", xlabel="epoch", ylabel="|B| / (|A| + |B|)",
          title="RPP: free path's share of each layer")
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize="x-small")
    return save_figure(fig, path)


def load(db: str | None) -> dict[str, pd.DataFrame]:
    return {g: results.jobs(db, g) for g in WINDY_GRIDS}


def regenerate(out: Path, db: str | None = None) -> list[Path]:
    """Write the tables and figures of every synthetic grid with finished jobs into ``out``; returns the
    paths written (an error, and nothing written, when no grid has any)."""
    jobs = load(db)
    created = [d for d in (out, *out.parents) if not d.exists()]  # removed again if nothing is written
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if not all(_done(j).empty for j in jobs.values()):
        written += [out / "windy_pendulum_table.md", out / "windy_pendulum_table.csv"]
        written[0].write_text(markdown(windy_table(jobs)))
        windy_numbers(jobs).to_csv(written[1], index=False)
        written += windy_figure(jobs, out / "windy_pendulum")
    if all(not _done(jobs.get(g, pd.DataFrame())).empty for g, _ in OPTIMISER_GRIDS):
        frames = {**jobs, **{f"{g}.metrics": results.metrics(db, g, keys=["train_mse"]) for g, _ in OPTIMISER_GRIDS}}
        t = optimiser_curves_table(frames)
        (out / "windy_pendulum_optimisers.md").write_text(markdown(t))
        t.to_csv(out / "windy_pendulum_optimisers.csv", index=False)
        written += [out / "windy_pendulum_optimisers.md", out / "windy_pendulum_optimisers.csv"]
    for grid, key, ref_grid, match in ABLATIONS:
        abl = results.jobs(db, grid)
        if _done(abl).empty:
            continue
        frame = ablation_frame(abl, key)
        ref = _done(results.jobs(db, ref_grid))
        for col, v in match.items():
            ref = ref[ref[col] == v] if not ref.empty else ref
        refs = {f"{LABELS[m]} (mean)": ref.loc[ref.model == m, f"summary.{key}"].mean()
                for m in ("mlp", "emlp") if not ref.empty and (ref.model == m).any()}
        frame.to_csv(out / f"{grid}.csv", index=False)
        written.append(out / f"{grid}.csv")
        written += ablation_figure(frame, refs, grid.removeprefix("prior_var_").replace("_", " "),
                                   key.replace("_", " "), out / grid)
    sym = {g: results.jobs(db, g) for g in SYMMETRY}
    sym = {g: j for g, j in sym.items() if not _done(j).empty}
    if sym:
        for g, j in sym.items():
            t = symmetry_table(j, results.metrics(db, g, keys=["equivariance_error"]))
            (out / f"{g}.md").write_text(markdown(t))
            t.to_csv(out / f"{g}.csv", index=False)
            written += [out / f"{g}.md", out / f"{g}.csv"]
        for name, grids in SYMMETRY_FIGURES.items():
            if any(g in sym for g in grids):
                written += symmetry_figure({g: sym[g] for g in grids if g in sym}, out / name)
    for g, (plain, _) in DECAYED_SYMMETRY.items():
        decayed = results.jobs(db, g)
        if _done(decayed).empty or plain not in sym:
            continue
        t = decayed_symmetry_table(decayed, sym[plain], results.metrics(db, plain, keys=["equivariance_error"]))
        (out / f"{g}.md").write_text(markdown(t))
        t.to_csv(out / f"{g}.csv", index=False)
        written += [out / f"{g}.md", out / f"{g}.csv"]
    metrics = {g: results.metrics(db, g, keys=EQUIV_KEYS + [f"free_fraction_L{i}" for i in range(8)])
               for g in dict.fromkeys(g for g, _, _ in EQUIV_TASKS)}
    if any(not m.empty for m in metrics.values()):
        written += equivariance_figure(metrics, out / "equivariance_learned")
    learned = results.jobs(db, "equivariance_learned")
    if not _done(learned).empty:
        t = equivariance_table({"equivariance_learned": learned,
                                "equivariance_learned.metrics": metrics["equivariance_learned"]})
        (out / "equivariance_learned.md").write_text(markdown(t))
        t.to_csv(out / "equivariance_learned.csv", index=False)
        written += [out / "equivariance_learned.md", out / "equivariance_learned.csv"]
    if not written:
        for d in created:
            d.rmdir()
        grids = [*jobs, *(a[0] for a in ABLATIONS), *SYMMETRY, *DECAYED_SYMMETRY, "equivariance_learned"]
        raise SystemExit(f"analysis.synthetic: error: no finished jobs of grids {', '.join(grids)} in the database")
    print(f"wrote {', '.join(p.name for p in written)} to {out}/")
    return written


def _register() -> None:
    from .report import register

    register("windy_pendulum_protocols", WINDY_GRIDS, windy_table,
             "windy pendulum: our protocol vs the original code's, beside its table")
    for g in SYMMETRY:
        register(g, (g,), lambda j, g=g: symmetry_table(j[g], j.get(f"{g}.metrics")),
                 f"Figure 2a, {SYMMETRY[g][0]}: MLP / EMLP / RPP with an exact and a misspecified group",
                 metric_keys=("equivariance_error",))
    for g, (plain, var) in DECAYED_SYMMETRY.items():
        register(g, (g, plain), lambda j, g=g, plain=plain: decayed_symmetry_table(j[g], j[plain], j.get(f"{plain}.metrics")),
                 f"Figure 2a, {SYMMETRY[plain][0]}: MLP / EMLP with a prior of variance {var:g} on every parameter "
                 "(the original runners' decay) beside RPP", metric_keys=("equivariance_error",))
    for grid, key, _, _ in ABLATIONS:  # the summary key its figure reports, so table and figure agree
        register(grid, (grid,), lambda j, grid=grid, key=key: ablation_table(j[grid], key=key),
                 f"Figure 2b, {grid.removeprefix('prior_var_').replace('_', ' ')}: RPP's "
                 f"{key.removesuffix('_mse')} MSE over the two prior variances")
    register("windy_pendulum_optimisers", tuple(g for g, _ in OPTIMISER_GRIDS), optimiser_curves_table,
             "windy pendulum, original protocol: each model's training curve under torch's and objax's Adam",
             metric_keys=("train_mse",))
    register("equivariance_learned", ("equivariance_learned",), equivariance_table,
             "RPP's learned equivariance error on inertia vs modified inertia, beside the original's",
             metric_keys=tuple(EQUIV_KEYS))


_register()


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.synthetic", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", metavar="URL", help="database URL (default: $JOBS_DB, else sqlite:///results.db)")
    ap.add_argument("--out", default="figures", help="output directory (default: figures)")
    args = ap.parse_args()
    matplotlib.use("Agg")
    regenerate(Path(args.out), args.db)
    return 0


if __name__ == "__main__":
    run("analysis.synthetic", main)
