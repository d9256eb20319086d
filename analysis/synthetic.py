"""The synthetic experiments' tables and figures (RPP paper section 5, Figure 2), from the results database.

So far the windy double spring pendulum under both protocols (``rpp.experiments.windy_pendulum``):
ours (grid ``windy_pendulum``: fresh exact data per seed, a test set) and the original code's
(grid ``windy_pendulum_original``: its pooled data, its models, its *val* split). Writes:

  windy_pendulum_table.md / .csv   rollout MSE per protocol x model (Markdown: mean ± std [min, max]
                                   and seeds; CSV: numeric mean, std, n), beside the original's numbers
  windy_pendulum.png / .pdf        every seed's MSE per model and protocol (log scale), the original's
                                   means as marks

Examples:
  python -m analysis.synthetic --out figures/
  python -m analysis.synthetic --db sqlite:///paper.db --out figures/
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import pandas as pd

from jobs import results
from jobs.cli import run

from .frames import markdown, spread

MODELS = ["mlp", "emlp", "rpp"]
LABELS = {"mlp": "MLP", "emlp": "EMLP", "rpp": "RPP-EMLP"}
# The original code's table (10 trials, val split; docs/original-code/synthetic.md, section 1)
PAPER = {"mlp": 9.36e-4, "emlp": 5.71e-4, "rpp": 3.61e-4}
# (grid, summary key, row label)
ROWS = [("windy_pendulum", "test_mse", "ours: exact data, test split"),
        ("windy_pendulum_original", "val_mse", "original protocol: val split (the paper's number)"),
        ("windy_pendulum_original", "test_mse", "original protocol: held-out test split")]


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
    """protocol x model: rollout MSE 'mean ± std [min, max]' over seeds, epochs and seeds; the last
    row is the original's published means."""
    recs = windy_rows(jobs, rows)
    table = []
    for label in dict.fromkeys(r["protocol"] for r in recs):
        mine = [r for r in recs if r["protocol"] == label]
        row = {"protocol": label}
        for r in mine:
            row[LABELS[r["model"]]] = spread(r["values"], 3)
        row["epochs"] = ", ".join(str(e) for e in sorted({e for r in mine for e in r["epochs"]}))
        row["seeds"] = str(max(len(r["values"]) for r in mine))
        table.append(row)
    table.append({"protocol": "original code's table (10 trials, val split)",
                  **{LABELS[m]: f"{v:.3g}" for m, v in PAPER.items()}, "epochs": "1000", "seeds": "10"})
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
    fig, ax = plt.subplots(figsize=(7.5, 4.2), constrained_layout=True)
    width = 0.8 / max(1, len(labels) + 1)
    for i, model in enumerate(MODELS):
        for k, label in enumerate(labels):
            (r,) = [r for r in recs if r["model"] == model and r["protocol"] == label] or [None]
            if r is None or r["values"].empty:
                continue
            x = i + (k - len(labels) / 2) * width
            ax.boxplot([r["values"]], positions=[x], widths=width * 0.8, showfliers=False,
                       medianprops={"color": f"C{k}"}, boxprops={"color": f"C{k}"})
            ax.scatter([x] * len(r["values"]), r["values"], s=12, color=f"C{k}", zorder=3,
                       label=label if i == 0 else None)
        ax.scatter([i + (len(labels) / 2) * width], [PAPER[model]], marker="*", s=90, color="k", zorder=3,
                   label="original code's table (mean of 10)" if i == 0 else None)
    ax.set(xticks=range(len(MODELS)), xticklabels=[LABELS[m] for m in MODELS], yscale="log",
           ylabel="rollout MSE (5 states, dt 0.2)", title="Windy double spring pendulum")
    ax.legend(fontsize="small", loc="upper right")
    written = []
    for suffix in (".png", ".pdf"):
        p = path.with_suffix(suffix)
        fig.savefig(p, dpi=150)
        written.append(p)
    plt.close(fig)
    return written


def load(db: str | None) -> dict[str, pd.DataFrame]:
    return {g: results.jobs(db, g) for g in dict.fromkeys(g for g, _, _ in ROWS)}


def regenerate(out: Path, db: str | None = None) -> list[Path]:
    """Write the windy pendulum table and figure into ``out``; returns the paths written."""
    jobs = load(db)
    if all(_done(j).empty for j in jobs.values()):
        raise SystemExit("analysis.synthetic: error: no finished jobs of grids "
                         f"{', '.join(jobs)} in the database")
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "windy_pendulum_table.md", out / "windy_pendulum_table.csv"]
    written[0].write_text(markdown(windy_table(jobs)))
    windy_numbers(jobs).to_csv(written[1], index=False)
    written += windy_figure(jobs, out / "windy_pendulum")
    print(f"wrote {', '.join(p.name for p in written)} to {out}/")
    return written


def _register() -> None:
    from .report import register

    register("windy_pendulum_protocols", ("windy_pendulum", "windy_pendulum_original"), windy_table,
             "windy pendulum: our protocol vs the original code's, beside its table")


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
