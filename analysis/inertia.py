"""The inertia experiment's table and figures (RPP paper section 6.1), from the results database.

Writes, for grid ``inertia`` (and ``inertia_prior_ablation`` when present):
  inertia_table.md        test MSE and equivariance error, mean ± std over seeds, dataset x model
  inertia_test_mse.png    test MSE against training step, one panel per dataset
  inertia_prior_ablation.png / .md   RPP test MSE against the free path's prior variance

Examples:
  python -m analysis.inertia --out figures/
  python -m analysis.inertia --db sqlite:///paper.db --grid inertia --out figures/
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import pandas as pd

from jobs import results
from jobs.cli import run

from .figures import plot_curves
from .frames import markdown, spread

MODELS = ["mlp", "emlp", "rpp"]
LABELS = {"mlp": "MLP", "emlp": "EMLP", "rpp": "RPP-EMLP"}


def table(jobs: pd.DataFrame) -> pd.DataFrame:
    """dataset x model: test MSE 'mean ± std [min, max]' over seeds (lowest mean in bold), RPP's
    equivariance error, and the number of seeds."""
    done = jobs[jobs.status == "done"]
    rows = []
    for dataset, d in done.groupby("dataset"):
        row = {"dataset": dataset}
        means = {m: d.loc[d.model == m, "summary.test_mse"].mean() for m in MODELS}
        best = min((m for m in MODELS if pd.notna(means[m])), key=means.get, default=None)
        for model in MODELS:
            text = spread(d.loc[d.model == model, "summary.test_mse"])
            row[LABELS[model]] = f"**{text}**" if model == best and text.count("±") else text
        row["RPP equivariance error"] = spread(d.loc[d.model == "rpp", "summary.equivariance_error"], 2,
                                               bounds=False)
        row["seeds"] = _seeds(d)
        rows.append(row)
    return pd.DataFrame(rows)


def _seeds(d: pd.DataFrame) -> str:
    n = d.groupby("model").seed.nunique()
    return str(n.iloc[0]) if n.nunique() == 1 else ", ".join(f"{m} {k}" for m, k in n.items())


def ablation(jobs: pd.DataFrame) -> pd.DataFrame:
    """basic_prior_var -> mean, std and count of the RPP test MSE."""
    done = jobs[(jobs.status == "done") & (jobs.model == "rpp")]
    g = done.groupby("basic_prior_var")["summary.test_mse"]
    return g.agg(["mean", "std", "count"]).reset_index()


def ablation_table(jobs: pd.DataFrame) -> pd.DataFrame:
    """The README's prior-ablation table: one column per basic_prior_var, test MSE and equivariance error."""
    done = jobs[(jobs.status == "done") & (jobs.model == "rpp")]
    groups = list(done.groupby("basic_prior_var"))
    mse = {f"{v:g}": spread(d["summary.test_mse"], 2, bounds=False) for v, d in groups}
    eq = {f"{v:g}": f"{d['summary.equivariance_error'].mean():.2g}" for v, d in groups}
    seeds = {f"{v:g}": str(d.seed.nunique()) for v, d in groups}
    return pd.DataFrame([{"basic_prior_var": "test MSE", **mse}, {"basic_prior_var": "equivariance error", **eq},
                         {"basic_prior_var": "seeds", **seeds}])


def regenerate(out: Path, db: str | None = None, grid: str = "inertia",
               ablation_grid: str | None = None) -> list[Path]:
    """Write the table and figures into ``out``; returns the paths written. The prior-ablation figure is
    drawn from ``ablation_grid`` (which must then exist), by default from ``inertia_prior_ablation`` if the
    database has it."""
    jobs = results.jobs(db, grid)
    if jobs.empty:
        raise SystemExit(f"analysis.inertia: error: no jobs of grid {grid!r} in the database")
    abl_jobs = results.jobs(db, ablation_grid or "inertia_prior_ablation")
    if ablation_grid is not None and abl_jobs.empty:
        raise SystemExit(f"analysis.inertia: error: no jobs of grid {ablation_grid!r} in the database")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    path = out / "inertia_table.md"
    path.write_text(markdown(table(jobs)))
    written.append(path)

    metrics = results.metrics(db, grid, keys=["test_mse"])
    datasets = sorted(jobs.dataset.unique())
    fig, axes = plt.subplots(1, len(datasets), figsize=(5.5 * len(datasets), 4), squeeze=False,
                             constrained_layout=True)
    for ax, dataset in zip(axes[0], datasets):
        plot_curves(metrics[metrics.dataset == dataset], "test_mse", ["model"], ax, logy=True)
        ax.set_title(dataset.replace("_", " "))
    path = out / "inertia_test_mse.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    written.append(path)

    if not abl_jobs.empty:
        abl = ablation(abl_jobs)
        fig, ax = plt.subplots(figsize=(5.5, 4), constrained_layout=True)
        ax.errorbar(abl.basic_prior_var, abl["mean"], yerr=abl["std"].fillna(0), marker="o", capsize=3,
                    label="RPP-EMLP")
        emlp = jobs[(jobs.status == "done") & (jobs.model == "emlp")]
        for dataset in abl_jobs.dataset.unique():
            ref = emlp.loc[emlp.dataset == dataset, "summary.test_mse"]
            if len(ref):
                ax.axhline(ref.mean(), color="gray", ls="--", label=f"EMLP ({dataset.replace('_', ' ')})")
        ax.set(xscale="log", yscale="log", xlabel="free-path prior variance (basic_prior_var)", ylabel="test MSE")
        ax.legend(fontsize="small")
        path = out / "inertia_prior_ablation.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        (out / "inertia_prior_ablation.md").write_text(markdown(abl))
        written += [path, out / "inertia_prior_ablation.md"]
    print(f"{len(jobs)} jobs of grid {grid}; wrote {', '.join(p.name for p in written)} to {out}/")
    return written


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.inertia", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", metavar="URL", help="database URL (default: $JOBS_DB, else sqlite:///results.db)")
    ap.add_argument("--grid", default="inertia", help="the inertia grid's name (default: inertia)")
    ap.add_argument("--ablation-grid", metavar="GRID",
                    help="the prior-ablation grid's name (default: inertia_prior_ablation, if the database has it)")
    ap.add_argument("--out", default="figures", help="output directory (default: figures)")
    args = ap.parse_args()
    matplotlib.use("Agg")
    regenerate(Path(args.out), args.db, args.grid, args.ablation_grid)
    return 0


if __name__ == "__main__":
    run("analysis.inertia", main)
