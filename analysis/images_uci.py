"""RPP on data without an exact symmetry (paper 5.4): the UCI and image tables, from the results database.

Writes, for every ``uci`` grid in the database (or the ``--grid`` ones):

  uci_table.md / .csv     per data set and model (conv, MLP, RPP): test RMSE and Gaussian NLL, mean ± std
                          [min, max] over seeds (Markdown; CSV: numeric mean, std, n)
  uci_test_rmse.png / .pdf   every seed's test RMSE per data set and model

  images_table.md / .csv  per data set (cifar10, digits) and model: test accuracy and NLL over seeds
  <grid>_selected.md / .csv  for a prior sweep with held-out rows (val_fraction > 0): per seed the cell with
                          the lowest validation RMSE, its test RMSE beside conv and MLP of the same setting
  <grid>.png / .pdf / .csv  for a grid sweeping the two paths' weight decays (conv_wd x basic_wd, e.g.
                          uci_prior_sweep): RPP's test RMSE heat map and against the free path's prior,
                          conv and MLP of the same data set and standardisation as references

Examples:
  python -m analysis.images_uci --out figures/uci
  python -m analysis.images_uci --db sqlite:///paper.db --grid uci_diabetes
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import pandas as pd

from jobs import results
from jobs.cli import run

from .figures import prior_sweep_figure, save_figure
from .frames import markdown, require_grids, spread, sweep_grid

MODELS = [("conv", "conv"), ("mlp", "MLP"), ("rpp", "RPP (conv + FC)")]


def sweep_grids(done: pd.DataFrame) -> set[str]:
    """The grids of ``done`` that sweep a model's weight decays (conv_wd, basic_wd): their rows are not one
    model each, so they get their own figures and the held-out selection, not rows of the main table."""
    if done.empty or "conv_wd" not in done:
        return set()
    varied = done.groupby(["grid", "model"])[["conv_wd", "basic_wd"]].nunique().max(axis=1)
    return set(varied[varied > 1].index.get_level_values("grid"))


def uci_jobs(jobs: pd.DataFrame, sweeps: bool = False) -> pd.DataFrame:
    """The finished uci jobs; without ``sweeps``, less the grids that sweep the weight decays
    (:func:`sweep_grids`)."""
    done = jobs[(jobs.experiment == "uci") & (jobs.status == "done")] if not jobs.empty else jobs
    if sweeps:
        return done
    return done[~done.grid.isin(sweep_grids(done))]


def _column(frame: pd.DataFrame, name: str, default) -> pd.Series:
    return frame[name].fillna(default) if name in frame else pd.Series(default, index=frame.index)


def _label(dataset: str, standardize: str, val_fraction: float, baseline_decay: bool = False,
           val_rows: str = "last") -> str:
    """``diabetes``, ``diabetes (zscore)``, ``diabetes (zscore, NLL noise on 15% held out)``."""
    parts = [standardize] if standardize != "none" else []
    if val_fraction:
        parts.append(f"NLL noise on {val_fraction:.0%} held out" + (" at random" if val_rows == "random" else ""))
    if baseline_decay:
        parts.append("baselines decayed")
    return f"{dataset} ({', '.join(parts)})" if parts else dataset


def labelled(done: pd.DataFrame, baseline_decay: bool = True) -> pd.DataFrame:
    """``done`` with ``dataset`` naming the setting too (standardisation, held-out noise fit): one block of
    rows, one figure panel and one CSV group per setting."""
    if done.empty:
        return done
    return done.assign(dataset=[_label(ds, st, vf, bool(bd), vr) for ds, st, vf, bd, vr in
                                zip(done.dataset, _column(done, "standardize", "none"),
                                    _column(done, "val_fraction", 0.0),
                                    _column(done, "baseline_decay", False) & baseline_decay,
                                    _column(done, "val_rows", "last"))])


def _model_rows(done: pd.DataFrame, metric: str, column: str, best) -> pd.DataFrame:
    """dataset x model rows of ``summary.<metric>`` (the ``best`` of the models' means, min or max, in bold)
    and the test NLL, over seeds."""
    rows = []
    for ds, d in done.groupby("dataset") if not done.empty else ():
        means = {m: d.loc[d.model == m, f"summary.{metric}"].mean() for m, _ in MODELS}
        top = best((m for m in means if pd.notna(means[m])), key=means.get, default=None)
        for m, label in MODELS:
            a = d[d.model == m]
            if a.empty:
                continue
            value = spread(a[f"summary.{metric}"], 3)
            rows.append({"dataset": ds, "model": label, column: f"**{value}**" if m == top else value,
                         "test NLL": spread(a["summary.test_nll"], 3, bounds=False),
                         "epochs": str(int(a.epochs.iloc[0])), "seeds": str(a.seed.nunique())})
    return pd.DataFrame(rows)


def table(jobs: pd.DataFrame) -> pd.DataFrame:
    """dataset x model: test RMSE and NLL over seeds (the lowest mean RMSE of a data set in bold)."""
    return _model_rows(labelled(uci_jobs(jobs)), "test_rmse", "test RMSE", min)


def image_table(jobs: pd.DataFrame) -> pd.DataFrame:
    """dataset x model: test accuracy (the highest mean in bold) and NLL over seeds (experiment cifar10)."""
    done = jobs[(jobs.experiment == "cifar10") & (jobs.status == "done")] if not jobs.empty else jobs
    return _model_rows(done, "test_accuracy", "test accuracy", max)


def numbers(jobs: pd.DataFrame) -> pd.DataFrame:
    done = labelled(uci_jobs(jobs))
    g = done.groupby(["dataset", "model"])
    out = pd.DataFrame({"rmse_mean": g["summary.test_rmse"].mean(), "rmse_std": g["summary.test_rmse"].std(),
                        "nll_mean": g["summary.test_nll"].mean(), "nll_std": g["summary.test_nll"].std(),
                        "n": g["summary.test_rmse"].count()})
    return out.reset_index()


def figure(jobs: pd.DataFrame, path: Path) -> list[Path]:
    done = labelled(uci_jobs(jobs))
    sets = sorted(done.dataset.unique())
    fig, axes = plt.subplots(1, len(sets), figsize=(4.5 * len(sets), 3.8), squeeze=False, constrained_layout=True)
    for ax, ds in zip(axes[0], sets):
        d = done[done.dataset == ds]
        for i, (m, label) in enumerate(MODELS):
            v = d.loc[d.model == m, "summary.test_rmse"]
            ax.scatter([i] * len(v), v, s=14, color=f"C{i}")
            if len(v):
                ax.hlines(v.mean(), i - 0.25, i + 0.25, color=f"C{i}")
        ax.set(xticks=range(len(MODELS)), xticklabels=[label for _, label in MODELS], ylabel="test RMSE",
               title=f"{ds} (each seed; bar: mean)")
        ax.grid(alpha=0.3, axis="y")
    return save_figure(fig, path)


def sweep_frame(jobs: pd.DataFrame) -> pd.DataFrame:
    """conv_wd x basic_wd -> mean, std, n of RPP's test RMSE over seeds (a prior sweep grid's jobs)."""
    done = uci_jobs(jobs, sweeps=True)
    done = done[done.model == "rpp"] if not done.empty else done
    if done.empty or done.conv_wd.nunique() < 2 or done.basic_wd.nunique() < 2:
        return pd.DataFrame()
    g = done.groupby(["conv_wd", "basic_wd"])["summary.test_rmse"]
    return pd.DataFrame({"mean": g.mean(), "std": g.std(), "n": g.count()}).reset_index()


def sweep_table(jobs: pd.DataFrame) -> pd.DataFrame:
    """A prior sweep as a Markdown-ready grid: conv path decay (rows) x fully connected path decay
    (columns), RPP's mean ± std test RMSE over seeds in each cell (the lowest in bold)."""
    return sweep_grid(sweep_frame(jobs), "conv_wd", "basic_wd", "conv_wd / basic_wd")


def selected(jobs: pd.DataFrame) -> pd.DataFrame:
    """Per model and seed, the weight decays of a sweep grid (:func:`sweep_grids`) with the lowest final
    ``val_rmse`` (the held-out training rows; the test rows play no part): one row per (model, seed)
    with its decays, val and test metrics."""
    done = uci_jobs(jobs, sweeps=True)
    if done.empty or "summary.val_rmse" not in done:
        return pd.DataFrame()
    done = done[done.grid.isin(sweep_grids(done)) & done["summary.val_rmse"].notna()].reset_index(drop=True)
    if done.empty:
        return pd.DataFrame()
    best = done.loc[done.groupby(["model", "seed"])["summary.val_rmse"].idxmin()]
    return best[["model", "seed", "conv_wd", "basic_wd", "summary.val_rmse", "summary.test_rmse",
                 "summary.test_nll"]].reset_index(drop=True)


def _decays(model: str, conv_wd, basic_wd) -> str:
    return {"conv": f"{conv_wd:g}, -", "mlp": f"-, {basic_wd:g}"}.get(model, f"{conv_wd:g}, {basic_wd:g}")


def selected_table(jobs: pd.DataFrame) -> pd.DataFrame:
    """One setting's models as run (the grids with fixed decays: conv, MLP, RPP at the original's decays)
    and with their decays chosen per seed on held-out rows (:func:`selected` of the sweep grids): test
    RMSE and NLL over seeds, the decays (conv, FC) used, the lowest mean RMSE in bold. Fixed-decay rows
    of other settings (e.g. z-scored runs of the same grid) are left out."""
    done, pick = uci_jobs(jobs, sweeps=True).reset_index(drop=True), selected(jobs)
    lab = labelled(done, baseline_decay=False).dataset
    settings = set(lab[done.grid.isin(sweep_grids(done))]) if not done.empty else set()
    if len(settings) > 1:
        raise ValueError(f"one setting per selection table, got {sorted(settings)}")
    fixed = uci_jobs(done[lab.isin(settings)]) if settings else uci_jobs(done)  # the sweep's setting only

    def row(label: str, how: str, decays: str, a: pd.DataFrame) -> dict:
        return {"model": label, "decays": how, "decays (conv, FC)": decays, "_mean": a["summary.test_rmse"].mean(),
                "test RMSE": spread(a["summary.test_rmse"], 3),
                "test NLL": spread(a["summary.test_nll"], 3, bounds=False), "seeds": str(a.seed.nunique())}

    rows = []
    for m, label in MODELS:
        a = fixed[fixed.model == m] if not fixed.empty else fixed
        if not a.empty:
            decayed = m == "rpp" or bool(_column(a, "baseline_decay", False).any())
            decays = ", ".join(sorted({f"({_decays(m, c, b)})" for c, b in zip(a.conv_wd, a.basic_wd)}))
            rows.append(row(label, "fixed", decays if decayed else "none", a))
    for m, label in MODELS:
        a = pick[pick.model == m] if not pick.empty else pick
        if not a.empty:
            chosen = a.groupby(["conv_wd", "basic_wd"]).size().sort_values(ascending=False, kind="stable")
            decays = ", ".join(f"({_decays(m, c, b)}) x{n}" for (c, b), n in chosen.items())
            rows.append(row(label, "chosen on held-out rows", decays, a))
    out = pd.DataFrame(rows)
    if out.empty:
        return out
    best = out["_mean"].idxmin()
    out.loc[best, "test RMSE"] = f"**{out.loc[best, 'test RMSE']}**"
    return out.drop(columns="_mean")


def sweep_figures(jobs: pd.DataFrame, out: Path) -> list[Path]:
    """A heat map per prior sweep grid (:func:`sweep_frame`), with the data set's conv and MLP as references."""
    written = []
    done = uci_jobs(jobs, sweeps=True).reset_index(drop=True)
    lab = labelled(done, baseline_decay=False)  # a sweep's references: the same setting, the other grids
    for grid, d in done.groupby("grid") if not done.empty else ():
        frame = sweep_frame(d)
        if frame.empty:
            continue
        ds, st = d.dataset.iloc[0], d.standardize.iloc[0] if "standardize" in d else "none"
        ref = lab[(lab.dataset == lab.loc[d.index[0], "dataset"]) & (lab.grid != grid)]
        fixed = uci_jobs(ref)
        refs = {f"{label} (mean)": fixed.loc[fixed.model == m, "summary.test_rmse"].mean()
                for m, label in MODELS[:2] if (fixed.model == m).any()}
        frame.to_csv(out / f"{grid}.csv", index=False)
        written.append(out / f"{grid}.csv")
        if not selected(d).empty:  # with the setting's other grids: fixed models and tuned baselines
            both = pd.concat([done.loc[d.index], done.loc[ref.index]])
            (out / f"{grid}_selected.md").write_text(markdown(selected_table(both)))
            selected(both).rename(columns=lambda c: c.removeprefix("summary.")).to_csv(out / f"{grid}_selected.csv", index=False)
            written += [out / f"{grid}_selected.md", out / f"{grid}_selected.csv"]
        wd = "(weight decay; prior variance 1 / (2 n wd))"
        written += prior_sweep_figure(frame, refs, f"{ds} ({st}): RPP's two priors", "test RMSE", out / grid,
                                      rows=("conv_wd", f"conv path {wd}"), cols=("basic_wd", f"fully connected path {wd}"),
                                      line_label="RPP, conv_wd")
    return written


def regenerate(out: Path, db: str | None = None, grids: list[str] | None = None) -> list[Path]:
    jobs = results.jobs(db, grids)
    require_grids("analysis.images_uci", jobs, grids)
    images = image_table(jobs)
    if uci_jobs(jobs).empty and images.empty:
        raise SystemExit("analysis.images_uci: error: no finished uci or cifar10 jobs in the database; run "
                         "python -m jobs.submit grids/paper/uci_diabetes.yaml (or digits.yaml) and python -m jobs.worker")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    if not uci_jobs(jobs).empty:
        written += [out / "uci_table.md", out / "uci_table.csv"]
        written[0].write_text(markdown(table(jobs)))
        numbers(jobs).to_csv(written[1], index=False)
        written += figure(jobs, out / "uci_test_rmse")
        written += sweep_figures(jobs, out)
    if not images.empty:
        (out / "images_table.md").write_text(markdown(images))
        images.to_csv(out / "images_table.csv", index=False)
        written += [out / "images_table.md", out / "images_table.csv"]
    print(f"wrote {', '.join(p.name for p in written)} to {out}/")
    return written


def _register() -> None:
    from .report import register

    register("uci_diabetes", ("uci_diabetes",), lambda j: table(j["uci_diabetes"]),
             "UCI pipeline on scikit-learn's diabetes: conv vs MLP vs RPP, test RMSE and NLL")
    register("uci_diabetes_heldout", ("uci_diabetes_heldout",), lambda j: table(j["uci_diabetes_heldout"]),
             "UCI pipeline on diabetes with the NLL's noise fitted on 15% held-out training rows")
    register("uci_prior_sweep", ("uci_prior_sweep",), lambda j: sweep_table(j["uci_prior_sweep"]),
             "RPP's two path priors on z-scored diabetes: test RMSE over conv_wd x basic_wd")
    register("uci_prior_sweep_heldout", ("uci_prior_sweep_heldout",), lambda j: sweep_table(j["uci_prior_sweep_heldout"]),
             "RPP's two path priors on diabetes's raw target, 15% of the training rows held out: test RMSE")
    held_out = ("uci_diabetes_heldout", "uci_prior_sweep_heldout", "uci_baselines_heldout")
    register("uci_selected", held_out, lambda j: selected_table(pd.concat([j[g] for g in held_out], ignore_index=True)),
             "diabetes, raw target: each model's decays as run and as chosen per seed on held-out rows")
    register("uci_selected_random", ("uci_heldout_random",), lambda j: selected_table(j["uci_heldout_random"]),
             "diabetes, raw target: each model's decays chosen per seed on 53 training rows held out at random")
    register("digits", ("digits",), lambda j: image_table(j["digits"]),
             "image pipeline on scikit-learn's digits: conv vs MLP vs RPP, test accuracy and NLL")


_register()


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.images_uci", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", metavar="URL", help="database URL (default: $JOBS_DB, else sqlite:///results.db)")
    ap.add_argument("--grid", action="append", help="only these grids (repeatable; default: every one)")
    ap.add_argument("--out", default="figures/uci", help="output directory (default: figures/uci)")
    args = ap.parse_args()
    matplotlib.use("Agg")
    regenerate(Path(args.out), args.db, args.grid)
    return 0


if __name__ == "__main__":
    run("analysis.images_uci", main)
