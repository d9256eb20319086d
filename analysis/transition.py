"""The MuJoCo transition models' table and figure (RPP paper C.4), from the results database.

Writes, for every ``mujoco_transition`` grid in the database (or the ``--grid`` ones):

  transition_table.md / .csv   per env and model (MLP, RPP verified, RPP paper): held-out rollout error
                               at horizons 10 and 100 (mean ± std over seeds), the median over held-out
                               trajectories at 100 and the diverged fraction (runs that log them),
                               seconds per epoch, seeds
  transition_rollout.png / .pdf   rollout error against horizon per env, log y, mean ± std over seeds

Examples:
  python -m analysis.transition --out figures/transition
  python -m analysis.transition --db sqlite:///paper.db --grid mujoco_transition_cpu
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import pandas as pd

from jobs import results
from jobs.cli import run

from .figures import save_figure
from .frames import markdown, require_grids, spread

ARMS = [("mlp", None, "MLP"), ("rpp", "verified", "RPP (verified reps)"), ("rpp", "paper", "RPP (paper reps)")]


def _arm(jobs: pd.DataFrame, model: str, variant: str | None) -> pd.DataFrame:
    d = jobs[jobs.model == model]
    return d if variant is None else d[d.variant == variant]


def horizons(jobs: pd.DataFrame) -> list[int]:
    cols = [c for c in jobs.columns if c.startswith("summary.rollout_err_h")]
    return sorted(int(c.removeprefix("summary.rollout_err_h")) for c in cols)


def table(jobs: pd.DataFrame, at: tuple[int, ...] = (10, 100)) -> pd.DataFrame:
    """env x model: rollout error at the horizons ``at`` (those the runs logged), s/epoch, seeds."""
    done = jobs[jobs.status == "done"]
    hs = [h for h in at if h in horizons(done)] or horizons(done)[-1:]
    rows = []
    for env, d in done.groupby("env"):
        for model, variant, label in ARMS:
            a = _arm(d, model, variant)
            if a.empty:
                continue
            row = {"env": env, "model": label}
            for h in hs:
                row[f"error at {h} steps"] = spread(a[f"summary.rollout_err_h{h}"], 3, bounds=False)
            med = f"summary.rollout_median_h{hs[-1]}"
            if med in a and a[med].notna().any():  # runs before the median have no column
                row[f"median at {hs[-1]} steps"] = spread(a[med], 3, bounds=False)
            div = f"summary.rollout_diverged_h{hs[-1]}"
            if div in a and a[div].notna().any():  # runs before the divergence count have no column
                row[f"diverged by {hs[-1]} steps"] = f"{a[div].mean():.0%}"
            row["s / epoch"] = f"{a['summary.epoch_s'].mean():.3g}"
            row["seeds"] = str(a.seed.nunique())
            rows.append(row)
    df = pd.DataFrame(rows).fillna("-")  # a median and diverged count only for runs made since they are logged
    def rank(c: str) -> int:  # errors, median, diverged, then time and seeds (sorted is stable)
        return 3 if c in ("s / epoch", "seeds") else 2 if c.startswith("diverged") else int(c.startswith("median"))

    return df[sorted(df.columns, key=rank)]


def numbers(jobs: pd.DataFrame) -> pd.DataFrame:
    """One row per (env, model, horizon): mean, std, n of the held-out rollout error (for CSV)."""
    done = jobs[jobs.status == "done"]
    rows = []
    for env, d in done.groupby("env"):
        for model, variant, label in ARMS:
            a = _arm(d, model, variant)
            for h in horizons(a):
                v = a[f"summary.rollout_err_h{h}"].dropna()
                if len(v):
                    rows.append({"env": env, "model": label, "horizon": h, "mean": v.mean(), "std": v.std(),
                                 "n": len(v)})
    return pd.DataFrame(rows)


def figure(jobs: pd.DataFrame, path: Path) -> list[Path]:
    num = numbers(jobs)
    envs = sorted(num.env.unique())
    fig, axes = plt.subplots(1, len(envs), figsize=(5 * len(envs), 4), squeeze=False, constrained_layout=True)
    for ax, env in zip(axes[0], envs):
        for k, (_, _, label) in enumerate(ARMS):
            d = num[(num.env == env) & (num.model == label)].sort_values("horizon")
            if d.empty:
                continue
            n = int(d.n.max())
            ax.plot(d.horizon, d["mean"], marker="o", ms=3, color=f"C{k}",
                    label=f"{label} ({'mean ± std, ' if n > 1 else ''}{n} seed{'s' if n > 1 else ''})")
            if n > 1:
                ax.fill_between(d.horizon, d["mean"] - d["std"].fillna(0), d["mean"] + d["std"].fillna(0),
                                color=f"C{k}", alpha=0.2, lw=0)
        ax.set(yscale="log", xlabel="rollout horizon (env steps)", ylabel="mean absolute error (state features)",
               title=env)
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    return save_figure(fig, path)


def regenerate(out: Path, db: str | None = None, grids: list[str] | None = None) -> list[Path]:
    jobs = results.jobs(db, grids)
    require_grids("analysis.transition", jobs, grids)
    jobs = jobs[jobs.experiment == "mujoco_transition"] if not jobs.empty else jobs
    if jobs.empty or not (jobs.status == "done").any():
        raise SystemExit("analysis.transition: error: no finished mujoco_transition jobs in the database; "
                         "run python -m jobs.submit grids/paper/mujoco_transition_cpu.yaml (after its SAC grid)")
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "transition_table.md", out / "transition_table.csv"]
    written[0].write_text(markdown(table(jobs)))
    numbers(jobs).to_csv(written[1], index=False)
    written += figure(jobs, out / "transition_rollout")
    print(f"{len(jobs)} mujoco_transition jobs; wrote {', '.join(p.name for p in written)} to {out}/")
    return written


def _register() -> None:
    from .report import register

    register("mujoco_transition_cpu", ("mujoco_transition_cpu",),
             lambda j: table(j["mujoco_transition_cpu"][j["mujoco_transition_cpu"].experiment == "mujoco_transition"]),
             "transition models on the CPU SAC grid's buffers: held-out rollout error at 10 and 100 steps")


_register()


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.transition", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", metavar="URL", help="database URL (default: $JOBS_DB, else sqlite:///results.db)")
    ap.add_argument("--grid", action="append", help="only these grids (repeatable; default: every one)")
    ap.add_argument("--out", default="figures/transition", help="output directory (default: figures/transition)")
    args = ap.parse_args()
    matplotlib.use("Agg")
    regenerate(Path(args.out), args.db, args.grid)
    return 0


if __name__ == "__main__":
    run("analysis.transition", main)
