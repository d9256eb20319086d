"""Regenerate a grid's figures and tables from the results database.

For every metric key: a curve per setting (the config keys that vary in the
grid, seeds pooled), mean ± one standard deviation over seeds. For the jobs'
summary metrics: a table of mean ± std and the number of seeds, as Markdown and CSV.

Examples:
  python -m analysis.figures --grid quickstart --out figures/quickstart
  python -m analysis.figures --db postgresql://host/db --grid inertia --keys test_mse
"""
from __future__ import annotations

import argparse
import re
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt

from jobs import results
from jobs.cli import run

from .frames import curves, label, markdown, require_grids, setting_columns, summary_numbers, summary_table


NAMES = {"test_mse": "test MSE", "train_mse": "training MSE", "loss": "training loss (MAP objective)",
         "equivariance_error": "equivariance error (rms relative)", "eval_return": "average return",
         "episode_return": "training episode return", "critic_loss": "critic loss", "actor_loss": "actor loss",
         "alpha": "temperature alpha", "steps_per_s": "env steps / s"}
ERRORS = ("mse", "loss", "error")  # keys plotted on a log scale whenever they are positive


def metric_name(key: str) -> str:
    """A readable axis label for a metric key."""
    return NAMES.get(key, key.replace("_", " "))


def is_error(key: str) -> bool:
    return any(e in key for e in ERRORS)


def save_figure(fig, path: Path, formats: tuple[str, ...] = ("png", "pdf"), dpi: int = 150) -> list[Path]:
    """Write ``fig`` as ``path`` in each format (the suffix of ``path`` is replaced), close it, and
    return the files written."""
    written = []
    for ext in formats:
        fig.savefig(path.with_suffix(f".{ext}"), dpi=dpi)
        written.append(path.with_suffix(f".{ext}"))
    plt.close(fig)
    return written


def prior_sweep_figure(frame, refs: dict[str, float], title: str, ylabel: str, path: Path,
                       rows: tuple[str, str], cols: tuple[str, str], line_label: str) -> list[Path]:
    """A two-prior sweep: left, the heat map of the mean error (log colour) over ``rows`` x ``cols``
    (each ``(column, axis label)``) with the values written in; right, the error against ``cols`` (mean ±
    std over seeds), one line per ``rows`` value, and the reference models (``refs``: label -> mean) as
    horizontal lines. ``frame`` has the two columns and ``mean``, ``std``."""
    import numpy as np
    from matplotlib.colors import LogNorm

    (rk, rlabel), (ck, clabel) = rows, cols
    heat = frame.pivot(index=rk, columns=ck, values="mean").sort_index()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    im = a.imshow(heat.values, origin="lower", cmap="viridis", norm=LogNorm(), aspect="auto")
    a.set(xticks=range(heat.shape[1]), xticklabels=[f"{v:g}" for v in heat.columns],
          yticks=range(heat.shape[0]), yticklabels=[f"{v:g}" for v in heat.index],
          xlabel=clabel, ylabel=rlabel, title=title)
    if heat.shape[1] > 6:  # long sweeps: slanted labels do not run into each other
        a.tick_params(axis="x", labelrotation=45)
    for (i, j), v in np.ndenumerate(heat.values):
        if np.isfinite(v):
            a.text(j, i, f"{v:.3g}", ha="center", va="center", fontsize=7, color="w")
    fig.colorbar(im, ax=a, label=ylabel)
    for rv, d in frame.sort_values(ck).groupby(rk):
        b.errorbar(d[ck], d["mean"], yerr=d["std"].fillna(0), marker="o", ms=3, capsize=2,
                   label=f"{line_label} {rv:g}")
    for k, (name, v) in enumerate(refs.items()):
        b.axhline(v, color="k", ls=["--", ":"][k % 2], label=name)
    # two lines: on one, the title overflows the panel
    b.set(xscale="log", yscale="log", xlabel=clabel, ylabel=ylabel, title=f"{title}:\nagainst {ck}")
    b.legend(fontsize="x-small")
    b.grid(alpha=0.3)
    return save_figure(fig, path)


def plot_curves(metrics, key: str, by: list[str], ax, logy: bool | None = None,
                xlabel: str = "optimizer step") -> None:
    """Mean ± std over seeds of ``key`` against step, one line per setting (band: ± one std).

    ``logy`` None: log scale for errors and losses (``is_error``) when every value is positive.
    """
    c = curves(metrics, key, by)
    groups = c.groupby(by, dropna=False) if by else [((), c)]
    for values, df in groups:
        values = values if isinstance(values, tuple) else (values,)
        name = label(dict(zip(by, values)), by)
        n = int(df.n.max()) if len(df) else 0
        name += f" (mean ± std, {n} seeds)" if n > 1 else " (1 seed)" if n == 1 else ""
        line, = ax.plot(df.step, df["mean"], label=name, marker="o" if len(df) <= 15 else None, ms=3)
        if n > 1:
            ax.fill_between(df.step, df["mean"] - df["std"].fillna(0), df["mean"] + df["std"].fillna(0),
                            alpha=0.2, color=line.get_color(), lw=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(metric_name(key))
    if logy is None:
        logy = is_error(key)
    if logy and len(c) and (c["mean"] > 0).all():
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")


def regenerate(grid: str, out: Path, db: str | None = None, keys: list[str] | None = None) -> list[Path]:
    """Write every figure and table of ``grid`` into ``out``; returns the paths written."""
    jobs = results.jobs(db, grid)
    if jobs.empty:
        raise SystemExit(f"analysis.figures: error: no jobs of grid {grid!r} in the database")
    metrics = results.metrics(db, grid, keys)
    by = setting_columns(jobs)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for key in sorted(metrics.key.unique()):
        fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
        values = metrics.value[metrics.key == key]
        spread = bool((values > 0).all() and values.max() / max(values.min(), 1e-300) > 100)
        plot_curves(metrics, key, by, ax, logy=is_error(key) or spread)
        ax.set_title(f"{grid}: {metric_name(key)}")
        path = out / f"{key}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    table = summary_table(jobs, by, keys)
    if not table.empty:
        (out / "summary.csv").write_text(summary_numbers(jobs, by, keys).to_csv(index=False))
        (out / "summary.md").write_text(markdown(table))
        written += [out / "summary.csv", out / "summary.md"]
    status = jobs.status.value_counts().to_dict()
    (out / "jobs.csv").write_text(jobs.drop(columns=["summary", "error"]).to_csv(index=False))
    written.append(out / "jobs.csv")
    print(f"grid {grid}: {len(jobs)} jobs ({', '.join(f'{n} {s}' for s, n in status.items())}); "
          f"{len(written)} files in {out}/")
    return written


def require_keys(db: str | None, grid: str, keys: list[str]) -> None:
    """SystemExit naming each of ``keys`` that is neither a logged metric nor a summary metric of ``grid``."""
    jobs = results.jobs(db, grid)
    have = set(results.metrics(db, grid, keys).key) | {c.removeprefix("summary.") for c in jobs.columns
                                                       if c.startswith("summary.")}
    missing = [k for k in keys if k not in have]
    if missing:
        raise SystemExit(f"analysis.figures: error: no metric {', '.join(map(repr, missing))} in grid {grid!r}")


def safe_name(grid: str) -> str:
    """``grid`` as one path component inside the output directory (a grid named ``../x`` stays inside)."""
    return re.sub(r"[^A-Za-z0-9._=-]", "_", grid).lstrip(".") or "grid"


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.figures", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", metavar="URL", help="database URL (default: $JOBS_DB, else sqlite:///results.db)")
    ap.add_argument("--grid", required=True, action="append", help="grid name (repeatable)")
    ap.add_argument("--out", default="figures", help="output directory (default: figures/GRID)")
    ap.add_argument("--keys", nargs="*", help="only these metric keys")
    args = ap.parse_args()
    matplotlib.use("Agg")  # files only; notebooks importing this module keep their own backend
    if len(args.grid) > 1 or args.keys:  # every grid and key checked before any is drawn: nothing half-written
        require_grids("analysis.figures", results.jobs(args.db, args.grid), args.grid)
    if args.keys:
        for grid in args.grid:
            require_keys(args.db, grid, args.keys)
    for grid in args.grid:
        out = Path(args.out) if len(args.grid) == 1 else Path(args.out) / safe_name(grid)
        regenerate(grid, out, args.db, args.keys)
    return 0


if __name__ == "__main__":
    run("analysis.figures", main)
