"""Every results table of the README, computed from a results database (by default the reference one).

Each table in README.md sits between ``<!-- report:NAME -->`` and ``<!-- /report -->``; this command
prints the tables, writes them as Markdown files, checks the README against the database, or rewrites
the README's tables in place. A test runs ``--check`` on the shipped reference database, so a README
number cannot drift from the runs behind it.

Examples:
  python -m analysis.report                          # every table, from results/reference.db
  python -m analysis.report --table inertia --db sqlite:///paper.db
  python -m analysis.report --check                  # README.md agrees with the reference database?
  python -m analysis.report --write                  # rewrite README.md's tables from the database
  python -m analysis.report --out figures/tables     # one NAME.md per table
"""
from __future__ import annotations

import argparse
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pandas as pd

from jobs import results
from jobs.cli import run

from .frames import markdown, spread

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "results" / "reference.db"
README = ROOT / "README.md"
_BLOCK = re.compile(r"(<!-- report:([\w-]+) -->\n)(.*?)(<!-- /report -->)", re.S)


@dataclass(frozen=True)
class Table:
    """A README table: the grids it reads and the function that builds it from their jobs."""

    grids: tuple[str, ...]
    build: Callable[[dict[str, pd.DataFrame]], pd.DataFrame]
    doc: str
    metric_keys: tuple[str, ...] = ()  # also pass each grid's metrics of these keys, as frames["GRID.metrics"]


def _inertia(grid: str):
    def build(j):
        from .inertia import table

        return table(j[grid])

    return build


def _ablation(j):
    from .inertia import ablation_table

    return ablation_table(j["inertia_prior_ablation"])


def _by_model(grid: str, key: str = "test_mse", digits: int = 3):
    """One row: 'mean ± std [min, max]' of summary ``key`` per model, and the seeds."""
    from .inertia import LABELS, MODELS

    def build(j):
        done = j[grid][j[grid].status == "done"]
        row = {LABELS[m]: spread(done.loc[done.model == m, f"summary.{key}"], digits) for m in MODELS}
        row["seeds"] = str(done.seed.nunique())
        return pd.DataFrame([row])

    return build


def _rl(name):
    def build(j):
        from . import rl

        return getattr(rl, name)(j)

    return build


TABLES: dict[str, Table] = {
    "inertia": Table(("inertia",), _inertia("inertia"), "inertia and modified inertia: test MSE per model"),
    "inertia_objax_adam": Table(("inertia_objax_adam",), _inertia("inertia_objax_adam"),
                                "inertia and modified inertia trained with objax's Adam: test MSE per model"),
    "inertia_prior_ablation": Table(("inertia_prior_ablation",), _ablation,
                                    "modified inertia, RPP: test MSE against the free path's prior variance"),
    "quickstart": Table(("quickstart",), _by_model("quickstart"), "make demo's grid: modified inertia, ch 128"),
    "windy_pendulum_smoke": Table(("windy_pendulum_smoke",), _by_model("windy_pendulum_smoke"),
                                  "windy pendulum smoke grid: 100 epochs"),
}


def register(name: str, grids: tuple[str, ...], build, doc: str, metric_keys: tuple[str, ...] = ()) -> None:
    """Add a README table (experiment analysis modules call this); ``metric_keys``: the logged series
    ``build`` reads, as ``frames["GRID.metrics"]`` (long form, ``jobs.results.metrics``)."""
    TABLES[name] = Table(grids, build, doc, tuple(metric_keys))


def _load_rl_tables() -> None:
    """Import the analysis modules that register tables of their own."""
    from . import images_uci, rl, synthetic, transition  # noqa: F401 - they register their tables (into analysis.report)
    from . import report as canonical  # under `python -m`, this module is __main__, not analysis.report

    if canonical.TABLES is not TABLES:
        TABLES.update(canonical.TABLES)


def compute(name: str, db: str | None) -> str:
    """Table ``name`` as Markdown, from ``db``; SystemExit naming the grid when the database lacks it."""
    t = TABLES[name]
    frames = {}
    for g in t.grids:
        df = results.jobs(db, g)
        if df.empty or not (df.status == "done").any():
            raise SystemExit(f"analysis.report: error: table {name!r} needs finished jobs of grid {g!r}, "
                             f"which {db or 'the database'} lacks")
        frames[g] = df
        if t.metric_keys:
            frames[f"{g}.metrics"] = results.metrics(db, g, keys=list(t.metric_keys))
    return markdown(t.build(frames))


def readme_tables(text: str) -> dict[str, str]:
    """NAME -> the table text between the README's report markers."""
    return {m.group(2): m.group(3) for m in _BLOCK.finditer(text)}


def check(readme: Path, db: str | None) -> list[str]:
    """One line per README table that differs from what ``db`` gives (empty: all agree)."""
    problems = []
    found = readme_tables(readme.read_text())
    for name in found:
        if name not in TABLES:
            problems.append(f"{readme.name}: unknown table {name!r}")
            continue
        want = compute(name, db)
        if found[name] != want:
            problems.append(f"{readme.name}: table {name!r} differs from the database:\n"
                            f"--- README\n{found[name]}--- database\n{want}")
    return problems


def rewrite(readme: Path, db: str | None) -> list[str]:
    """Replace every README table with what ``db`` gives; returns the names rewritten."""
    text = readme.read_text()
    names = []

    def sub(m):
        names.append(m.group(2))
        return m.group(1) + compute(m.group(2), db) + m.group(4)

    new = _BLOCK.sub(sub, text)
    if new != text:
        tmp = readme.with_name(f".{readme.name}.tmp")
        tmp.write_text(new)
        tmp.replace(readme)
    return names


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.report", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", metavar="URL", default=None,
                    help=f"database URL or path (default: the reference database {REFERENCE.relative_to(ROOT)})")
    ap.add_argument("--table", action="append", metavar="NAME", help="only these tables (repeatable)")
    ap.add_argument("--readme", type=Path, default=README, help="the README to check or rewrite")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="exit 1 if a README table differs from the database")
    mode.add_argument("--write", action="store_true", help="rewrite the README's tables from the database")
    mode.add_argument("--out", type=Path, metavar="DIR", help="write NAME.md per table into DIR")
    mode.add_argument("--list", action="store_true", help="list the tables and the grids they read")
    args = ap.parse_args()
    _load_rl_tables()
    db = args.db or f"sqlite:///{REFERENCE}"
    if args.list:
        for name, t in TABLES.items():
            print(f"{name:28s} {', '.join(t.grids):40s} {t.doc}")
        return 0
    for name in args.table or []:
        if name not in TABLES:
            ap.error(f"unknown table {name!r}; known: {', '.join(TABLES)}")
    if (args.check or args.write) and not args.readme.is_file():
        ap.error(f"--readme {args.readme}: no such file")
    if args.check:
        problems = check(args.readme, db)
        for p in problems:
            print(p, file=sys.stderr)
        n = len(readme_tables(args.readme.read_text()))
        print(f"{args.readme}: {n - len(problems)} of {n} tables agree with {db}")
        return 1 if problems else 0
    if args.write:
        names = rewrite(args.readme, db)
        print(f"{args.readme}: rewrote {len(names)} tables ({', '.join(names)}) from {db}")
        return 0
    names = args.table or list(TABLES)
    texts = {}  # every table computed before anything is written
    for name in names:
        try:
            texts[name] = compute(name, db)
        except SystemExit as e:
            if args.table:  # asked for by name: its grids must be there
                raise
            print(f"skipped {name}: {str(e).removeprefix('analysis.report: error: ')}", file=sys.stderr)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        for name, text in texts.items():
            (args.out / f"{name}.md").write_text(text)
        print(f"{len(texts)} tables -> {args.out}/")
    else:
        for name, text in texts.items():
            print(f"## {name} ({', '.join(TABLES[name].grids)})\n\n{text}")
    return 0


if __name__ == "__main__":
    run("analysis.report", main)
