"""Shape the database's long-form metrics for tables and figures."""
from __future__ import annotations

import pandas as pd

# Columns of jobs.results frames that are bookkeeping, not experiment settings.
META = {"job_id", "grid", "experiment", "status", "attempt", "device", "key", "step", "value", "wall", "worker",
        "created", "started", "finished", "error", "summary", "provenance"}


def setting_columns(df: pd.DataFrame, exclude=("seed",)) -> list[str]:
    """Config columns that vary within ``df`` (the axes a figure should separate), seed excluded."""
    cols = []
    for c in df.columns:
        if c in META or c in exclude or c.startswith("summary."):
            continue
        values = df[c].map(lambda v: repr(v) if isinstance(v, (list, dict)) else v)
        if values.nunique(dropna=False) > 1:
            cols.append(c)
    return cols


def require_grids(prog: str, jobs: pd.DataFrame, grids: list[str] | None) -> None:
    """SystemExit naming every grid of ``grids`` that has no job in ``jobs`` (a grid asked for by name is
    never silently left out)."""
    have = set() if jobs.empty else set(jobs.grid)
    missing = [g for g in grids or [] if g not in have]
    if missing:
        raise SystemExit(f"{prog}: error: no jobs of grid {', '.join(map(repr, missing))} in the database")


def label(row: pd.Series | dict, cols: list[str]) -> str:
    return ", ".join(f"{c}={row[c]}" for c in cols) if cols else "all"


def curves(metrics: pd.DataFrame, key: str, by: list[str]) -> pd.DataFrame:
    """Mean, std and count over seeds of metric ``key`` per setting and step."""
    df = metrics[metrics.key == key]
    if df.empty:
        return pd.DataFrame(columns=[*by, "step", "mean", "std", "n"])
    g = df.groupby([*by, "step"], dropna=False).value
    out = g.agg(["mean", "std", "count"]).reset_index().rename(columns={"count": "n"})
    return out


def _summary_groups(jobs: pd.DataFrame, by: list[str], keys: list[str] | None):
    """Finished jobs' numeric summary columns grouped per setting: (groupby, columns, by), or None."""
    done = jobs[jobs.status == "done"]
    cols = [c for c in done.columns if c.startswith("summary.")]
    numeric = [c for c in cols if pd.api.types.is_numeric_dtype(done[c]) and done[c].notna().any()]
    if keys is not None:
        numeric = [c for c in numeric if c.removeprefix("summary.") in keys]
    if not numeric or done.empty:
        return None
    if not by:
        done, by = done.assign(setting="all"), ["setting"]
    return done.groupby(by, dropna=False)[numeric], numeric, by


def summary_table(jobs: pd.DataFrame, by: list[str], keys: list[str] | None = None) -> pd.DataFrame:
    """Mean ± std (and n) of each finished job's summary metrics, per setting."""
    groups = _summary_groups(jobs, by, keys)
    if groups is None:
        return pd.DataFrame()
    g, numeric, by = groups
    mean, std, n = g.mean(), g.std(), g.count()
    table = pd.DataFrame(index=mean.index)
    for c in numeric:
        name = c.removeprefix("summary.")
        name = c if name in by or name == "n" else name
        table[name] = [_pm(m, s) for m, s in zip(mean[c], std[c])]
    table["n"] = n[numeric[0]].values
    return table.reset_index()


def summary_numbers(jobs: pd.DataFrame, by: list[str], keys: list[str] | None = None) -> pd.DataFrame:
    """:func:`summary_table` as numbers (for CSV): ``KEY_mean``, ``KEY_std`` (empty for one seed), ``n``."""
    groups = _summary_groups(jobs, by, keys)
    if groups is None:
        return pd.DataFrame()
    g, numeric, _ = groups
    mean, std = g.mean(), g.std()
    out = pd.DataFrame(index=mean.index)
    for c in numeric:
        name = c.removeprefix("summary.")
        out[f"{name}_mean"], out[f"{name}_std"] = mean[c], std[c]
    out["n"] = g.count()[numeric[0]].astype(int)
    return out.reset_index()


def _pm(mean: float, std: float) -> str:
    if pd.isna(std):
        return f"{mean:.4g}"
    return f"{mean:.4g} ± {std:.2g}"


def spread(values, digits: int = 3, bounds: bool = True) -> str:
    """'mean ± std [min, max]' of ``values`` (one value: just it; none: '-'), ``digits`` significant digits."""
    v = pd.Series(values, dtype=float).dropna()
    if v.empty:
        return "-"
    if len(v) == 1:
        return f"{v.iloc[0]:.{digits}g}"
    text = f"{v.mean():.{digits}g} ± {v.std():.{max(1, digits - 1)}g}"
    if bounds:
        text += f" [{v.min():.{digits}g}, {v.max():.{digits}g}]"
    return text


def markdown(df: pd.DataFrame) -> str:
    """``df`` as a Markdown table (header, rule, one line per row), ending in a newline."""
    lines = ["| " + " | ".join(map(str, df.columns)) + " |", "|" + "---|" * len(df.columns)]
    lines += ["| " + " | ".join(map(str, r)) + " |" for r in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def sweep_grid(frame: pd.DataFrame, rows: str, cols: str, corner: str) -> pd.DataFrame:
    """A two-parameter sweep as a Markdown-ready grid: ``rows`` x ``cols`` values, each cell the mean ±
    std over seeds (the lowest mean in bold), and the seeds per row ("1-2" where its cells differ). ``frame``:
    the two columns and ``mean``, ``std``, ``n`` (one row per cell)."""
    if frame.empty:
        return frame
    best = frame["mean"].idxmin()
    cells = {}
    for i, r in frame.iterrows():
        v = f"{r['mean']:.3g} ± {r['std']:.2g}" if r.n > 1 else f"{r['mean']:.3g}"
        cells[(r[rows], r[cols])] = f"**{v}**" if i == best else v
    cs = sorted(frame[cols].unique())

    def seeds(rv) -> str:
        n = frame[frame[rows] == rv].n
        return f"{int(n.min())}-{int(n.max())}" if n.min() != n.max() else str(int(n.max()))

    return pd.DataFrame([{corner: f"{rv:g}", **{f"{cv:g}": cells.get((rv, cv), "-") for cv in cs},
                          "seeds": seeds(rv)} for rv in sorted(frame[rows].unique())])

